"""The start of a flight: streaming setpoints, entering offboard, arming, the motors' spin-up, the take-off.

Functions of the running ``runner.FlightRunner`` (``r``), called by its state machine once a
tick (as ``landing`` is for the end of it): :func:`tick_stream` waits out the profile's stream
before offboard and checks the streams the flight needs, :func:`tick_offboard` and
:func:`tick_arm` wait for their ACKs, :func:`tick_spin_up` holds the take-off while an armed
vehicle's motors do not yet follow (ArduPilot), :func:`take_off` starts the mission's reference.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import all as mavlink2

from groundstation.app import landing, rundir
from groundstation.app.safety import Abort
from groundstation.link.session import command_name, result_name
from groundstation.link.telemetry import TickSample
from groundstation.method.control import TICK_S
from groundstation.method.frames import yaw_from_quat
from groundstation.method.reference import RoundTripReference
from groundstation.method.return_modes import MODES as RETURN_MODES

if TYPE_CHECKING:
    from groundstation.app.runner import FlightRunner

PREFLIGHT_TIMEOUT_S = 3.0
"""Vehicle seconds of streaming within which attitude and IMU data must have arrived."""
MIN_TICK_RATE_FRACTION = 0.9
"""Warn before take-off when the vehicle's positions come at less than this fraction of 50 Hz."""
TRUTH_FRAME_TOLERANCE_M = 0.25
"""Warn when the autopilot's local position on the ground lies further than this, m, from the
simulator's true position (TRUE_POS): its local frame is then not the world's, and the route flies
away from the flow it was drawn across. A GNSS- or vision-fused estimate at rest is within a few
centimetres of the truth; 0.25 m is under the radius of the firmware worlds' jet nozzle (0.33 m,
jet_iris: docs/physics.md)."""


def tick_stream(r: "FlightRunner", s: TickSample) -> None:
    if r.stage_start_ms is None:
        r.stage_start_ms = s.time_ms
        if s.q_wxyz is not None:
            r.yaw_rad = yaw_from_quat(s.q_wxyz)
    elapsed_s = (s.time_ms - r.stage_start_ms) / 1000.0
    if elapsed_s < r.profile.stream_before_offboard_s:
        return
    missing = [name for name, ok in (("ATTITUDE_QUATERNION", s.q_wxyz is not None),
                                     ("HIGHRES_IMU", s.accel_frd_m_s2 is not None)) if not ok]
    mode = r.mission.return_leg.mode
    if RETURN_MODES[mode].needs_truth and r.telemetry.true_fd_ned_n is None:
        missing.append(f"DEBUG_VECT TRUE_FD (return mode {mode} needs the simulator's truth)")
    if missing:
        if elapsed_s > PREFLIGHT_TIMEOUT_S:
            raise Abort(f"no {', '.join(missing)} from the vehicle after {elapsed_s:.1f} s of streaming",
                        land=False)
        return
    check_fence_before_takeoff(r, s.pos_ned_m)
    rate_hz = (r.times.ticks - 1) / elapsed_s if elapsed_s > 0 else 0.0
    if rate_hz < MIN_TICK_RATE_FRACTION / TICK_S:
        r.warnings.append(f"LOCAL_POSITION_NED arrives at {rate_hz:.0f} Hz of vehicle time, not "
                             f"{1 / TICK_S:.0f} Hz: the loop runs that slowly (the filters assume {TICK_S} s)")
    r.yaw_rad = yaw_from_quat(s.q_wxyz)
    r.start_command(mavlink2.MAV_CMD_DO_SET_MODE, *r.profile.offboard_set_mode)
    r.stage = "offboard"


def check_fence_before_takeoff(r: "FlightRunner", pos_ned_m) -> None:
    """Refuse to take off from outside the geofence's sides or above its ceiling; a vehicle below
    its floor only gets a warning. The floor keeps a flying vehicle off the ground, and a vehicle
    that stands on the ground is wherever its estimator puts the ground: a real autopilot's local
    origin is set by its barometer or GNSS height and drifts (PX4 SIH came up with the ground
    0.52 m below its origin, docs/autopilot.md). ArduPilot's arming checks leave its minimum-
    altitude fence out for the same reason (``AC_FENCE_ARMING_FENCES`` in AC_Fence.h omits
    ``AC_FENCE_TYPE_ALT_MIN``). In flight the sides and the ceiling hold all along and the floor
    from the vehicle's first tick above it until the landing begins, where the ground it goes
    down to may lie below the floor again (ArduPilot's ``FENCE_AUTOENABLE`` drops its floor for
    the landing likewise; ``safety.check_in_flight``)."""
    sf = r.mission.safety
    lo, hi = sf.geofence_min_ned_m, sf.geofence_max_ned_m
    where = [round(float(x), 3) for x in pos_ned_m]
    if not sf.inside(pos_ned_m, floor=False):
        raise Abort(f"vehicle at {where} is outside the geofence {list(lo)} .. {list(hi)}", land=False)
    if not sf.inside(pos_ned_m):
        r.warnings.append(f"vehicle at {where} stands {pos_ned_m[2] - hi[2]:.2f} m below the geofence floor "
                          f"(down {hi[2]:g} m): its estimator puts the ground there; the floor holds once the "
                          f"vehicle has climbed above it, until the landing")


def tick_offboard(r: "FlightRunner", s: TickSample) -> None:
    if not r.pending.done:
        return
    if not r.pending.accepted:
        raise Abort(f"{r.profile.offboard_mode_name} refused: {command_name(r.pending.command)} "
                    f"{result_name(r.pending.result)}", land=False)
    r.hb_mark = r.session.vehicle.heartbeats
    r.start_command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    r.stage = "arm"


ARM_RETRY_PERIOD_S = 1.0
"""Vehicle seconds between arming attempts while the vehicle says "not yet"."""
# Refusals that mean "not ready yet" are the profile's ``arm_retry_results`` (PX4 refuses arming
# for a few seconds after its estimator has a position, until its health checks pass; ArduPilot
# refuses it for 10 s after its accelerometers first agree). The arming is tried again every
# ARM_RETRY_PERIOD_S until the ready timeout (``ready_timeout_s``) has passed since the first
# refusal, saying the vehicle's reason; other refusals end the flight.


def tick_arm(r: "FlightRunner", s: TickSample) -> None:
    if r.arm_retry_at_ms is not None:
        if s.time_ms >= r.arm_retry_at_ms:
            r.arm_retry_at_ms = None
            r.start_command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        return
    if not r.pending.done:
        return
    if not r.pending.accepted:
        result = r.pending.result
        if r.arm_first_refused_ms is None:
            r.arm_first_refused_ms = s.time_ms
        waited_s = (s.time_ms - r.arm_first_refused_ms) / 1000.0
        last_text = r.telemetry.statustexts[-1][1] if r.telemetry.statustexts else None
        why = f"{result_name(result)}" + (f" ({last_text!r})" if last_text else "")
        if result in r.profile.arm_retry_results and waited_s < r.ready_timeout_s:
            if waited_s == 0.0:
                r.say(f"arming refused: {why}; trying again every {ARM_RETRY_PERIOD_S:g} s for up to "
                      f"{r.ready_timeout_s:g} s")
            r.arm_retry_at_ms = s.time_ms + int(ARM_RETRY_PERIOD_S * 1000)
            return
        raise Abort(f"arming refused: {why}" + (f" for {waited_s:.0f} s" if waited_s > 0 else ""), land=False)
    r.hb_mark = r.session.vehicle.heartbeats
    r.clock.link_timeout_s = r.mission.safety.link_timeout_s  # armed: the link-loss rule
    if r.spin_up_s[1] > 0.0:
        r.stage = "spin_up"
        r.stage_start_ms = s.time_ms
        return
    take_off(r, s)


def tick_spin_up(r: "FlightRunner", s: TickSample) -> None:
    """Armed, motors not yet following (ArduPilot's arming delay, then its spool-up): zero
    thrust through the arming delay, the controller's minimum thrust while the motors spool
    up (the positive thrust that starts the spool, far below the weight), then take off."""
    elapsed_s = (s.time_ms - r.stage_start_ms) / 1000.0
    if elapsed_s >= r.spin_up_s[1]:
        take_off(r, s)
        r.stage = "fly"
        r.tick_fly(s)
        return
    thrust_n = r.mission.controller.min_thrust_n if elapsed_s >= r.spin_up_s[0] else 0.0
    r.send(r.level_q(), thrust_n, s.time_ms)


def check_truth_frame(r: "FlightRunner", pos_ned_m: tuple[float, float, float]) -> None:
    """Where the simulator sends its true position (a firmware's physics), compare it with the
    autopilot's local position: report.json ``truth_frame_offset_m``, and a warning when they
    disagree by more than TRUTH_FRAME_TOLERANCE_M horizontally."""
    true = r.telemetry.true_pos_ned_m
    if true is None:
        return
    off = tuple(float(p - t) for p, t in zip(pos_ned_m, true))
    r.truth_frame_offset_m = off
    if math.hypot(off[0], off[1]) > TRUTH_FRAME_TOLERANCE_M:
        r.warnings.append(f"the autopilot's local position is {off[0]:+.2f} m north, {off[1]:+.2f} m east of the "
                          "simulator's true position: its local frame is not the world's, and the route flies "
                          "that far from where the mission drew it")
        r.say(f"warning: {r.warnings[-1]}")


def take_off(r: "FlightRunner", s: TickSample) -> None:
    """Start the mission's reference here and now."""
    m = r.mission
    r.start_ned_m = (float(s.pos_ned_m[0]), float(s.pos_ned_m[1]), float(s.pos_ned_m[2]))
    check_truth_frame(r, r.start_ned_m)
    r.yaw_rad = yaw_from_quat(s.q_wxyz)
    r.reference = RoundTripReference(
        r.start_ned_m, m.takeoff_altitude_m, m.route.points_ned_m, m.outbound.speed_m_s,
        m.return_leg.speed_m_s, m.hold_at_b_s, yaw_rad=r.yaw_rad, land_depth_m=landing.LAND_DEPTH_M)
    r.t0_ms = s.time_ms
    r.publisher.phase_times_s = r.reference.phase_times
    r.publisher.mission_duration_s = r.reference.duration_s
    r.files.start_map({"mission": m.name, "seed": m.sitl.seed if r.files.world else None,
                          "recorded_leg": "outbound", "outbound_speed_m_s": m.outbound.speed_m_s,
                          "start_ned_m": list(r.start_ned_m), "started_utc": rundir.utc_stamp(),
                          "t0_time_boot_ms": s.time_ms})  # the vehicle's clock at t_s = 0
    r.stage = "fly"
