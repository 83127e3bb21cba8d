"""The end of a flight: touchdown, disarm, and the landing after an abort.

Functions of the running ``runner.FlightRunner`` (``r``), called by its state machine:
:func:`tick_touchdown` and :func:`tick_disarm` are the stages after the landing reference,
:func:`abort_landing` flies the vehicle down after a safety trip until it disarms.
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import all as mavlink2

from groundstation.app.safety import Abort
from groundstation.link.session import result_name
from groundstation.link.telemetry import TickSample
from groundstation.method.reference import ReferenceSample

if TYPE_CHECKING:
    from groundstation.app.runner import FlightRunner

GROUND_CLEARANCE_M = 0.05
"""Height above the start below which the vehicle counts as on the ground: no disturbance
feedback there (the estimate reads the ground's normal force), and the estimate is restarted
from zero when the vehicle climbs through it (lift-off)."""
LAND_DEPTH_M = 0.05
"""The landing reference aims this far below the start, so the vehicle presses on the ground and
its land detector triggers (RoundTripReference ``land_depth_m``)."""
TOUCHDOWN_RAMP_S = 0.5
"""After the landing reference ends, the thrust is ramped from the last command to zero over this time."""
TOUCHDOWN_TIMEOUT_S = 5.0
"""Vehicle seconds after the landing reference within which the thrust ramp starts, whatever the
height reads."""
RESTING_SPEED_M_S = 0.25
"""Vertical speed below which the vehicle counts as not descending, m/s (PX4's land detector
threshold LNDMC_Z_VEL_MAX, 0.25 m/s by default)."""
RESTING_S = 1.0
"""Vehicle seconds of not descending that count as resting: after the landing reference, while
it asks for the ground below, the vehicle is on the ground however high its estimate puts it
(PX4 SIH's height drifts by 0.3-0.5 m over a flight); at zero thrust, a vehicle that does not fall
is carried by the ground (in the air it would fall 0.2 m/s every 20 ms)."""
LAND_DETECT_WAIT_S = 3.0
"""Vehicle seconds after the thrust ramp within which the autopilot must report landed: three
times the land detectors' own time (PX4: three stages of LNDMC_TRIG_TIME / 3, 1 s in all;
ArduCopter: LAND_DETECTOR_TRIGGER_SEC, 1 s). A vehicle resting at zero thrust that is not seen
as landed by then is disarmed with force."""
DISARM_TIMEOUT_S = 3.0
"""Seconds, of vehicle time and of wall time both, for the disarm to be acknowledged (or the
heartbeat to say disarmed)."""
DISARM_RETRY_S = 0.5
"""Vehicle seconds without an answer after which the disarm is sent again."""
ABORT_DESCENT_M_S = 0.5
"""Descent speed of our own landing setpoints after an abort (the vehicle's failsafe rate)."""
ABORT_MARGIN_S = 10.0
"""Vehicle seconds allowed for an abort landing beyond height / ABORT_DESCENT_M_S."""
ABORT_WALL_TIMEOUT_S = 60.0
"""Wall seconds an abort landing may take at most, whatever the vehicle's clock does."""
FORCE_DISARM_MAGIC = 21196.0
"""MAV_CMD_COMPONENT_ARM_DISARM param2 that forces a disarm (PX4, ArduPilot)."""


class Touchdown:
    """State of the touchdown stage: when the thrust ramp began, from which thrust, since when
    the vehicle has not descended, forced disarm."""

    def __init__(self):
        self.ramp_start_ms: int | None = None
        self.resting_since_ms: int | None = None  # vehicle time from which |v_down| < RESTING_SPEED_M_S
        self.thrust_n = 0.0
        self.disarm_forced = False
        self.disarm_sent_ms = 0  # vehicle time of the last disarm command
        self.disarm_wall_s = 0.0  # wall time of the first


def landing_ref(r: "FlightRunner", t: float) -> ReferenceSample:
    """Hold the landing reference's last point (on the ground, LAND_DEPTH_M below the start)."""
    end = r.reference.sample(r.reference.duration_s)
    return ReferenceSample(t, "land", end.pos_ned_m, end.vel_ned_m_s, end.acc_ned_m_s2, end.yaw_rad)


def _resting_s(td: Touchdown, s: TickSample, vel_ned_m_s, at_zero_thrust: bool = False) -> float:
    """Vehicle seconds the vehicle has gone without descending (|v_down| < RESTING_SPEED_M_S).
    ``at_zero_thrust``: without descending (v_down < RESTING_SPEED_M_S), a climb included: a
    vehicle whose motors give no thrust cannot climb, so an estimate that says it does is wrong
    (ArduPilot's EKF3 on windback's physics climbs by 1-2 m after touchdown) and the ground holds it."""
    v_down = float(vel_ned_m_s[2])
    if (v_down if at_zero_thrust else abs(v_down)) >= RESTING_SPEED_M_S:
        td.resting_since_ms = None
        return 0.0
    if td.resting_since_ms is None:
        td.resting_since_ms = s.time_ms
    return (s.time_ms - td.resting_since_ms) / 1000.0


def tick_touchdown(r: "FlightRunner", s: TickSample) -> None:
    """After the landing reference: keep flying to the landing point until low or resting (not
    descending for RESTING_S: on the ground, whatever the height estimate says), then ramp the
    thrust to zero and wait for the vehicle to report landed; then disarm. A vehicle that rests
    at zero thrust but is not reported landed within LAND_DETECT_WAIT_S is disarmed with force."""
    t = r.ref_time_s(s)
    elapsed = (s.time_ms - r.stage_start_ms) / 1000.0
    height = r.height_m(s)
    ref = landing_ref(r, t)
    td = r.touchdown
    if td.ramp_start_ms is None:
        resting = _resting_s(td, s, r.velocity(s)) >= RESTING_S
        if height > 3 * GROUND_CLEARANCE_M and not resting and elapsed < TOUCHDOWN_TIMEOUT_S:
            r.control(s, t, ref, "land")  # not down yet
            return
        td.ramp_start_ms = s.time_ms
        td.thrust_n = r.sender.applied_thrust_n
        td.resting_since_ms = None  # from now on: resting at the ramp's thrust
    vel = r.velocity(s)
    fd_est, _ = r.estimate.update(s, height, vel)
    r.estimate.torque.update(s.tau_d_frd_nm)
    since_ramp_s = (s.time_ms - td.ramp_start_ms) / 1000.0
    ramp = max(0.0, 1.0 - since_ramp_s / TOUCHDOWN_RAMP_S)
    # resting counts from the ramp's end: a vehicle at zero thrust that does not fall
    resting_s = _resting_s(td, s, vel, at_zero_thrust=True) if ramp == 0.0 else 0.0
    if ramp > 0.0:
        td.resting_since_ms = None
    vehicle = r.session.vehicle
    if vehicle.heartbeats > r.hb_mark and not vehicle.armed:
        r.stage = "done"  # the autopilot disarmed by itself after touchdown
    elif ramp == 0.0 and (r.telemetry.landed or since_ramp_s > TOUCHDOWN_RAMP_S + LAND_DETECT_WAIT_S):
        on_ground = height < GROUND_CLEARANCE_M or resting_s >= RESTING_S
        force = not r.telemetry.landed and on_ground
        if not r.telemetry.landed and not force:
            raise Abort(f"no landing detected {elapsed:.1f} s after the landing reference ended "
                        f"(height {height:.2f} m, vertical speed {float(vel[2]):.2f} m/s)")
        td.disarm_forced = force
        if force:
            r._warn(f"disarmed with force: the vehicle was not reported landed {since_ramp_s:.1f} s after its thrust "
                    f"was ramped to zero (height {height:.2f} m, not descending for {resting_s:.1f} s)")
        r.start_command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, FORCE_DISARM_MAGIC if force else 0.0)
        td.disarm_sent_ms = s.time_ms
        td.disarm_wall_s = time.monotonic()
        r.stage = "disarm"
        r.stage_start_ms = s.time_ms
    r.send(r.level_q(), td.thrust_n * ramp, s.time_ms)
    r.log(s, t, ref, "land", fd_est, None, s.tau_d_frd_nm)
    r.publish(s, t, ref, "land", math.dist(s.pos_ned_m, ref.pos_ned_m), fd_est, None,
                  r.sender.applied_thrust_n)


def tick_disarm(r: "FlightRunner", s: TickSample) -> None:
    t = r.ref_time_s(s)
    height = r.height_m(s)
    fd_est, _ = r.estimate.update(s, height, r.velocity(s))
    ref = landing_ref(r, t)
    vehicle = r.session.vehicle
    elapsed_s = (s.time_ms - r.stage_start_ms) / 1000.0
    if r.pending.done and r.pending.accepted or (vehicle.heartbeats > r.hb_mark and not vehicle.armed):
        r.stage = "done"  # acknowledged, or the heartbeat says so (the ACK may be lost on a radio)
    elif r.pending.done and r.pending.result is not None:
        if r.touchdown.disarm_forced or height >= GROUND_CLEARANCE_M:
            raise Abort(f"disarm refused after landing: {result_name(r.pending.result)}", land=False)
        r.touchdown.disarm_forced = True
        r.start_command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, FORCE_DISARM_MAGIC)
        r.touchdown.disarm_sent_ms = s.time_ms
    elif elapsed_s > DISARM_TIMEOUT_S and time.monotonic() - r.touchdown.disarm_wall_s > DISARM_TIMEOUT_S:
        # both clocks: a lockstep vehicle's seconds pass faster than its heartbeats (wall-clock) come
        raise Abort("disarm not acknowledged after landing", land=False)
    elif r.pending.done or (s.time_ms - r.touchdown.disarm_sent_ms) / 1000.0 >= DISARM_RETRY_S:
        # no answer (the command or its ACK lost): ask again, on the vehicle's clock, so that a
        # lockstep vehicle, whose seconds pass faster than the session's wall-clock retries, is asked too
        r.start_command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0.0,
                        FORCE_DISARM_MAGIC if r.touchdown.disarm_forced else 0.0)
        r.touchdown.disarm_sent_ms = s.time_ms
    r.send_idle(s.time_ms)
    r.log(s, t, ref, "land", fd_est, None, s.tau_d_frd_nm)
    r.publish(s, t, ref, "land", math.dist(s.pos_ned_m, ref.pos_ned_m), fd_est, None, 0.0)


# -- abort ---------------------------------------------------------------------------------
def abort_landing(r: "FlightRunner") -> None:
    """Descend at ABORT_DESCENT_M_S straight down from where the abort happened, until the
    vehicle disarms (by itself, or on our disarm once it reports landed) or the time allowed
    (height / ABORT_DESCENT_M_S + ABORT_MARGIN_S, at most ABORT_WALL_TIMEOUT_S wall) is over."""
    vehicle = r.session.vehicle
    disarm_pending = None
    try:
        s = r.wait_tick()
    except Abort as lost:
        r.warnings.append(f"abort landing: {lost.reason}")
        return
    t_abort = r.ref_time_s(s)
    x, y, z0 = (float(s.pos_ned_m[0]), float(s.pos_ned_m[1]), float(s.pos_ned_m[2]))
    z_ground = r.start_ned_m[2] + LAND_DEPTH_M
    deadline_s = t_abort + max(0.0, r.height_m(s)) / ABORT_DESCENT_M_S + ABORT_MARGIN_S
    wall_deadline = time.monotonic() + ABORT_WALL_TIMEOUT_S
    while True:
        t = r.ref_time_s(s)
        if vehicle.heartbeats > r.hb_mark and not vehicle.armed:
            r.stage = "done"
            return
        if disarm_pending is not None and disarm_pending.done:
            if disarm_pending.accepted:
                r.stage = "done"  # disarmed: the final status says so before a HEARTBEAT does
                return
            disarm_pending = None
        if r.telemetry.landed and disarm_pending is None:
            disarm_pending = r.session.start_command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0.0)
        if t > deadline_s or time.monotonic() > wall_deadline:
            r.warnings.append("abort landing: vehicle not disarmed within the time allowed")
            return
        z = min(z_ground, z0 + ABORT_DESCENT_M_S * (t - t_abort))
        vz = ABORT_DESCENT_M_S if z < z_ground else 0.0
        r.control(s, t, ReferenceSample(t, "land", (x, y, z), (0.0, 0.0, vz), (0.0, 0.0, 0.0), r.yaw_rad),
                      "land")
        try:
            s = r.wait_tick()
        except Abort as lost:
            r.warnings.append(f"abort landing: {lost.reason}")
            return
