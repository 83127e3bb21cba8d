"""One round-trip flight: the state machine, the 50 Hz loop on the vehicle's clock, the run directory.

``fly(mission, options) -> FlightResult`` is the whole of ``gcs fly`` as a function (``gcs
experiment`` calls it once per flight). It validates nothing itself (the mission is already a
checked ``Mission``) and raises only for "cannot fly at all": ``NoLinkError`` (no heartbeat,
exit 3), ``LinkError``/``SitlError`` (no transport, no SITL). Everything that goes wrong once the
vehicle is there ends as an aborted flight (``FlightResult.aborted``, exit 4) with the run
directory written.

The state machine, one setpoint per tick in every stage (a lockstep vehicle advances 20 ms per
setpoint, so the vehicle's clock keeps moving whatever we wait for)::

    connect -> stream (idle setpoints, stream_before_offboard_s) -> offboard (DO_SET_MODE, ACK)
      -> arm (ARM, ACK) -> fly: takeoff -> outbound -> hold -> return -> land (the reference)
      -> touchdown (thrust ramped down until landed) -> disarm (ACK) -> done
    any safety trip -> abort_land (land command + descending setpoints until disarmed) -> done

Per tick in ``fly`` (docs/control.md for the method):

1. state at tick k: LOCAL_POSITION_NED (position, velocity), the latest ATTITUDE_QUATERNION,
   the mean HIGHRES_IMU specific force over the samples since tick k-1 (the period during which
   the previous setpoint was applied; two samples at 100 Hz, which halves the noise variance),
   the latest DEBUG_VECT TAU_D and TRUE_FD;
2. eq. (7) force estimate with the collective thrust of the previous commands through the motor
   lag (``MotorThrustModel``, the method's recommendation: the commanded thrust is what the
   vehicle was told; it is exact for the SITL's first-order motors and needs no actuator stream);
3. the force the controller cancels: outbound and hold ``baseline``; return by mode (``pd`` none,
   ``baseline`` live, ``map`` eq. (10) with the map queried at the position plus
   ``reference.predict_offset(t, lookahead_s)``, ``oracle`` TRUE_FD); within
   ``GROUND_CLEARANCE_M`` of the ground none (the estimate reads the ground's normal force);
4. PD control -> attitude + thrust -> SET_ATTITUDE_TARGET;
5. record (outbound: one map sample per tick), log, safety checks, status for the display.
"""

from __future__ import annotations

import datetime as _dt
import math
import os
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import all as mavlink2

from groundstation.app import runlog
from groundstation.app.exitcodes import EXIT_ABORTED, EXIT_OK
from groundstation.app.mission import ROTOR_DRAG_MAX_1_S, Mission, controller_gains
from groundstation.app.sitl_process import SitlConfig, SitlError, SitlProcess, free_udp_port
from groundstation.app.status import FlightStatus, LinkHealth
from groundstation.link.connection import Connection, LinkError, PymavlinkTransport, load_signing_key
from groundstation.link.profiles import (AttitudeSetpointSender, AutopilotProfile, SetpointError, get_profile,
                                         hover_thrust_warning, prepare_params)
from groundstation.link.session import CommandError, NoLinkError, ParamError, Session, command_name, result_name
from groundstation.link.telemetry import LinkLostError, MessageRates, Telemetry, TickSample, VehicleClock
from groundstation.method import estimation
from groundstation.method.control import PositionController
from groundstation.method.dmap import DisturbanceMap, MapFeedForward
from groundstation.method.frames import tilt_from_quat, yaw_from_quat
from groundstation.method.reference import ReferenceSample, RoundTripReference

HEARTBEAT_TIMEOUT_S = 10.0
"""Wall seconds to wait for the vehicle's first HEARTBEAT before giving up (exit 3)."""
SITL_HEARTBEAT_TIMEOUT_S = 30.0
"""The same with ``--sitl``: the child needs a few seconds to import numpy/scipy and start."""
TICK_S = 0.02
"""Control period, s (50 Hz)."""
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
"""Vehicle seconds after the landing reference within which the vehicle must report landed."""
DISARM_TIMEOUT_S = 3.0
"""Vehicle seconds for the disarm to be acknowledged."""
PREFLIGHT_TIMEOUT_S = 3.0
"""Vehicle seconds of streaming within which attitude and IMU data must have arrived."""
ABORT_DESCENT_M_S = 0.5
"""Descent speed of our own landing setpoints after an abort (the vehicle's failsafe rate)."""
ABORT_MARGIN_S = 10.0
"""Vehicle seconds allowed for an abort landing beyond height / ABORT_DESCENT_M_S."""
ABORT_WALL_TIMEOUT_S = 60.0
"""Wall seconds an abort landing may take at most, whatever the vehicle's clock does."""
MAP_SAVE_PERIOD_S = 1.0
"""map.npz is rewritten at least this often while recording, on both clocks: once a wall second
(a crash of the ground station loses at most a second of it) and once a vehicle second (a
lockstep run at 15x writes 15 a wall second; each save compresses and fsyncs, about 2 ms for a
25 s record, some 2 % of a lockstep flight). Also saved when the outbound ends and when the
flight ends."""
LINK_STATUS_EVERY_TICKS = 10
"""The link part of the status snapshot is rebuilt every this many ticks (5 Hz)."""
AIRFRAME_PARAMS = ("VEH_MOT_TAU_S", "VEH_MASS_KG", "VEH_THR_MAX_N")
"""Airframe constants a vehicle may publish as parameters (windback's SITL does; PX4 and ArduPilot do
not): the motor time constant fills in a mission that leaves it out, mass and thrust are checked."""
AIRFRAME_PARAMS_TIMEOUT_S = 0.5
AIRFRAME_MISMATCH = 0.05
"""A mission mass or maximum thrust more than 5 % from the vehicle's own figure is warned about."""
FORCE_DISARM_MAGIC = 21196.0
"""MAV_CMD_COMPONENT_ARM_DISARM param2 that forces a disarm (PX4, ArduPilot)."""
WARN_TRACKING_FRACTION = 0.75
"""A tracking error above this fraction of the limit is shown as a warning."""
PRE_FLIGHT_STAGES = ("stream", "offboard", "arm")
MIN_TICK_RATE_FRACTION = 0.9
"""Warn before take-off when the vehicle's positions come at less than this fraction of 50 Hz."""


@dataclass(frozen=True)
class FlyOptions:
    """How to fly a mission (the command line's options, for ``fly``)."""

    sitl: bool = False  # start the SITL as a child process with the mission's sitl block
    lockstep: bool = False  # with sitl: ``sitl --lockstep``
    connect: str | None = None  # override the mission's connection URL
    return_mode: str | None = None  # override return.mode
    out_dir: str | os.PathLike | None = None  # default runs/<UTC time>-<mission>/
    runs_root: str | os.PathLike = "runs"
    dashboard: bool = True  # live dashboard when stdout is a TTY
    heartbeat_timeout_s: float | None = None  # default HEARTBEAT_TIMEOUT_S (SITL_HEARTBEAT_TIMEOUT_S with sitl)
    sitl_world: str | None = None  # override sitl.world
    sitl_seed: int | None = None  # override sitl.seed
    sitl_command: tuple[str, ...] | None = None  # how to run sitl (default: the installed script)
    signing_key_file: str | None = None  # override the mission's signing_key_file
    write_plots: bool = True
    console: Any = None  # a rich Console for messages and the display
    display: Any = None  # a Display (dashboard.Display protocol); default dashboard.make_display
    quiet: bool = False  # no messages (the display still runs unless display is given)
    transport: Any = None  # an open connection.Transport to use instead of the URL (tests, embedding)


@dataclass(frozen=True)
class FlightResult:
    """What a flight produced."""

    run_dir: Path
    report: dict
    aborted: bool
    abort_reason: str | None
    vehicle_time_s: float  # vehicle seconds from the first tick to the last
    wall_time_s: float  # wall seconds over the same ticks
    ticks: int

    @property
    def exit_code(self) -> int:
        return EXIT_ABORTED if self.aborted else EXIT_OK


class Abort(Exception):
    """Stop the flight. ``land``: command a landing (False when the vehicle already handles it)."""

    def __init__(self, reason: str, land: bool = True, link_lost: bool = False):
        super().__init__(reason)
        self.reason = reason
        self.land = land
        self.link_lost = link_lost


def utc_stamp(now: _dt.datetime | None = None) -> str:
    now = now or _dt.datetime.now(_dt.timezone.utc)
    return now.strftime("%Y%m%dT%H%M%SZ")


def make_run_dir(mission: Mission, options: FlyOptions) -> Path:
    """``--out DIR`` (created if needed) or a new ``runs/<UTC time>-<mission>/``."""
    if options.out_dir is not None:
        run_dir = Path(options.out_dir)
        run_dir.mkdir(parents=True, exist_ok=True)
        return run_dir
    return new_run_dir(options.runs_root, mission.name)


def new_run_dir(root: str | os.PathLike, name: str) -> Path:
    """A new, empty ``root/<UTC time>-<name>/`` (``-2``, ``-3``... appended when taken)."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    base = f"{utc_stamp()}-{name}"
    for i in range(1, 1000):
        run_dir = root / (base if i == 1 else f"{base}-{i}")
        try:
            run_dir.mkdir()
            return run_dir
        except FileExistsError:
            continue
    raise OSError(f"{root}: cannot create a run directory for {base}")


def _fallback_display():
    class _Null:
        def start(self) -> None: ...
        def update(self, status) -> None: ...
        def stop(self, final=None) -> None: ...
    return _Null()


def _make_display(options: FlyOptions, console):
    if options.display is not None:
        return options.display
    try:
        from groundstation.app import dashboard
    except ImportError:  # pragma: no cover - part of the distribution
        return _fallback_display()
    return dashboard.make_display(options.dashboard, console)


def _v3(a) -> tuple[float, float, float]:
    return (float(a[0]), float(a[1]), float(a[2]))


class _Leg:
    __slots__ = ("n", "sum_sq", "max")

    def __init__(self):
        self.n = 0
        self.sum_sq = 0.0
        self.max = 0.0


class FlightRunner:
    """The state machine of one flight over an open session (module docstring)."""

    def __init__(self, mission: Mission, session: Session, telemetry: Telemetry, profile: AutopilotProfile,
                 run_dir: Path, display, say, *, world: str | None = None):
        self.mission = mission
        self.session = session
        self.telemetry = telemetry
        self.profile = profile
        self.run_dir = run_dir
        self.display = display
        self.say = say
        self.world = world
        self.mode = mission.return_leg.mode
        v = mission.vehicle
        self.mass_kg = v.mass_kg
        self.sender = AttitudeSetpointSender(session, profile, v.max_thrust_n)
        self.controller = PositionController(controller_gains(mission), v.mass_kg, estimation.GRAVITY_M_S2)
        est = mission.estimator
        self.force_est = estimation.ForceEstimator(v.mass_kg, est.force_cutoff_hz, TICK_S,
                                                   bias_cutoff_hz=est.bias_cutoff_hz)
        self.torque_filter = estimation.TorqueFilter(est.torque_cutoff_hz, TICK_S)
        self.motor_time_constant_s = (v.motor_time_constant_s if v.motor_time_constant_s is not None
                                      else estimation.DEFAULT_MOTOR_TIME_CONSTANT_S)
        self.motor = estimation.MotorThrustModel(self.motor_time_constant_s, TICK_S, 0.0)
        self.return_est: estimation.ReturnForceEstimator | None = None
        self.feed_forward: MapFeedForward | None = None
        self.dmap = DisturbanceMap()
        self.clock = VehicleClock(session, telemetry, link_timeout_s=mission.safety.link_timeout_s,
                                  kick=self._kick)
        self.rates = MessageRates(session)
        self.csv = runlog.FlightCsvWriter(run_dir / "flight.csv")
        self.stage = "stream"
        self.pending = None
        self.warnings: list[str] = []
        self.aborted = False
        self.abort_reason: str | None = None
        self.reference: RoundTripReference | None = None
        self.t0_ms: int | None = None
        self.stage_start_ms: int | None = None
        self.start_ned_m: tuple[float, float, float] | None = None
        self.yaw_rad = 0.0
        self.airborne = False
        self.hb_mark = 0
        self.ticks = 0
        self.first_tick_ms: int | None = None
        self.last_tick_ms: int | None = None
        self.first_tick_wall_s: float | None = None
        self.last_tick_wall_s: float | None = None
        self.first_tick_cpu_s = 0.0
        self.last_tick_cpu_s = 0.0
        self.last_t_s = 0.0
        self._legs = {"outbound": _Leg(), "return": _Leg()}
        self._map_saved_wall_s = -math.inf
        self._map_saved_t_s = -math.inf
        self._map_meta: dict = {}
        self._link_health = LinkHealth()
        self._statustexts: tuple[str, ...] = ()
        self._statustext_seen = -1
        self._abort_ref_pos: tuple[float, float, float] | None = None
        self._abort_t_s = 0.0
        self._abort_deadline_s = 0.0
        self._abort_wall_deadline = 0.0
        self._touchdown_thrust_n = 0.0
        self._ramp_start_ms: int | None = None
        self._disarm_forced = False
        self._phase_times: dict = {}
        self._final_ref: ReferenceSample | None = None
        self._now_s = 0.0
        self.status: FlightStatus | None = None
        self._true_fd_seen = False

    # -- driving -------------------------------------------------------------------------------
    def run(self) -> None:
        """Fly until done or aborted. KeyboardInterrupt lands like a safety abort (a second one stops)."""
        try:
            try:
                self._send_idle(0)
                self._loop()
            except Abort as exc:
                self._abort(exc)
            except KeyboardInterrupt:
                self._abort(Abort("interrupted by the user (Ctrl-C)"))
        finally:
            self._finish_files()

    def _loop(self) -> None:
        handlers = {"stream": self._tick_stream, "offboard": self._tick_offboard, "arm": self._tick_arm,
                    "fly": self._tick_fly, "touchdown": self._tick_touchdown, "disarm": self._tick_disarm}
        while self.stage != "done":
            try:
                sample = self.clock.wait_tick()
            except LinkLostError as exc:
                raise Abort(str(exc), land=True, link_lost=True) from None
            self._count_tick(sample)
            self._check_vehicle()
            stage = self.stage
            handlers[stage](sample)
            if stage in PRE_FLIGHT_STAGES:
                # after the stage's command (if any): the vehicle handles the command before the
                # setpoint, so its ACK arrives before the next tick's LOCAL_POSITION_NED and the
                # next stage starts on a tick that does not depend on process scheduling
                self._send_idle(sample.time_ms)
                self._publish_pre(sample)

    def _count_tick(self, sample: TickSample) -> None:
        now_wall = time.perf_counter()
        now_cpu = time.process_time()
        if self.first_tick_ms is None:
            self.first_tick_ms = sample.time_ms
            self.first_tick_wall_s = now_wall
            self.first_tick_cpu_s = now_cpu
        self.last_tick_ms = sample.time_ms
        self.last_tick_wall_s = now_wall
        self.last_tick_cpu_s = now_cpu
        self._now_s = sample.time_ms / 1000.0
        self.ticks += 1

    def _kick(self) -> None:
        self.sender.resend()

    def _send(self, q_wxyz, thrust_n: float, time_ms: int) -> None:
        try:
            self.sender.send(q_wxyz, thrust_n, time_ms)
        except SetpointError as exc:
            raise Abort(f"controller produced an invalid setpoint: {exc}") from None
        self.clock.mark_sent()

    def _send_idle(self, time_ms: int) -> None:
        """Level attitude at the held yaw, zero thrust (before take-off, after touchdown)."""
        cy, sy = math.cos(self.yaw_rad / 2.0), math.sin(self.yaw_rad / 2.0)
        self._send((cy, 0.0, 0.0, sy), 0.0, time_ms)
        self.motor.advance(self.sender.applied_thrust_n)

    def _start_command(self, command: int, *params: float):
        self.pending = self.session.start_command(command, *params)
        return self.pending

    # -- vehicle checks ------------------------------------------------------------------------
    def _check_vehicle(self) -> None:
        if self.stage not in ("fly", "touchdown"):
            return
        hb = self.session.vehicle
        if hb.heartbeats <= self.hb_mark:
            return
        if not self.profile.is_offboard(hb.custom_mode):
            if self.stage == "touchdown" and not hb.armed:
                return  # landed and disarmed by itself (PX4 auto-disarm): fine
            raise Abort(f"vehicle left {self.profile.offboard_mode_name} "
                        f"(now {self.profile.mode_name(hb.custom_mode)})", land=False)
        if not hb.armed and self.stage == "fly":
            raise Abort("vehicle disarmed in flight", land=False)

    # -- stages before take-off ----------------------------------------------------------------
    def _tick_stream(self, s: TickSample) -> None:
        if self.stage_start_ms is None:
            self.stage_start_ms = s.time_ms
            if s.q_wxyz is not None:
                self.yaw_rad = yaw_from_quat(s.q_wxyz)
        elapsed_s = (s.time_ms - self.stage_start_ms) / 1000.0
        if s.true_fd_ned_n is not None:
            self._true_fd_seen = True
        if elapsed_s < self.profile.stream_before_offboard_s:
            return
        missing = [name for name, ok in (("ATTITUDE_QUATERNION", s.q_wxyz is not None),
                                         ("HIGHRES_IMU", s.accel_frd_m_s2 is not None)) if not ok]
        if self.mode == "oracle" and not self._true_fd_seen:
            missing.append("DEBUG_VECT TRUE_FD (return mode oracle needs the simulator's truth)")
        if missing:
            if elapsed_s > PREFLIGHT_TIMEOUT_S:
                raise Abort(f"no {', '.join(missing)} from the vehicle after {elapsed_s:.1f} s of streaming",
                            land=False)
            return
        if not self.mission.safety.inside(s.pos_ned_m):
            raise Abort(f"vehicle at {list(np.round(s.pos_ned_m, 3))} is outside the geofence", land=False)
        rate_hz = (self.ticks - 1) / elapsed_s if elapsed_s > 0 else 0.0
        if rate_hz < MIN_TICK_RATE_FRACTION / TICK_S:
            self.warnings.append(f"LOCAL_POSITION_NED arrives at {rate_hz:.0f} Hz of vehicle time, not "
                                 f"{1 / TICK_S:.0f} Hz: the loop runs that slowly (the filters assume {TICK_S} s)")
        self.yaw_rad = yaw_from_quat(s.q_wxyz)
        self._start_command(mavlink2.MAV_CMD_DO_SET_MODE, *self.profile.offboard_set_mode)
        self.stage = "offboard"

    def _tick_offboard(self, s: TickSample) -> None:
        if not self.pending.done:
            return
        if not self.pending.accepted:
            raise Abort(f"{self.profile.offboard_mode_name} refused: {command_name(self.pending.command)} "
                        f"{result_name(self.pending.result)}", land=False)
        self.hb_mark = self.session.vehicle.heartbeats
        self._start_command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        self.stage = "arm"

    def _tick_arm(self, s: TickSample) -> None:
        if not self.pending.done:
            return
        if not self.pending.accepted:
            raise Abort(f"arming refused: {result_name(self.pending.result)}", land=False)
        self.hb_mark = self.session.vehicle.heartbeats
        m = self.mission
        self.start_ned_m = _v3(s.pos_ned_m)
        self.yaw_rad = yaw_from_quat(s.q_wxyz)
        self.reference = RoundTripReference(
            self.start_ned_m, m.takeoff_altitude_m, m.route.points_ned_m, m.outbound.speed_m_s,
            m.return_leg.speed_m_s, m.hold_at_b_s, yaw_rad=self.yaw_rad, land_depth_m=LAND_DEPTH_M)
        self.t0_ms = s.time_ms
        self._phase_times = self.reference.phase_times
        self._final_ref = self.reference.sample(self.reference.duration_s)
        self._map_meta = {"mission": m.name, "world": self.world, "seed": m.sitl.seed if self.world else None,
                          "recorded_leg": "outbound", "outbound_speed_m_s": m.outbound.speed_m_s,
                          "start_ned_m": list(self.start_ned_m), "started_utc": utc_stamp(), "complete": False}
        self.stage = "fly"

    # -- flying --------------------------------------------------------------------------------
    def _tick_fly(self, s: TickSample) -> None:
        t = (s.time_ms - self.t0_ms) / 1000.0
        c = self.mission.controller
        ref = self.reference.sample(t, c.acc_lead_s, c.vertical_acc_lead_s)
        if t >= self.reference.duration_s:
            self.stage = "touchdown"
            self.stage_start_ms = s.time_ms
            self._tick_touchdown(s)
            return
        self._control(s, t, ref, ref.phase)

    def _estimate(self, s: TickSample) -> tuple[np.ndarray, np.ndarray]:
        """Update the eq. (7) estimate and the torque filter; returns (filtered, raw) force, NED, N."""
        height = self.start_ned_m[2] - s.pos_ned_m[2]
        airborne = height > GROUND_CLEARANCE_M
        if airborne and not self.airborne:
            self.force_est.reset((0.0, 0.0, 0.0))  # lift-off: forget the ground's normal force
        self.airborne = airborne
        accel = s.accel_frd_m_s2
        fd = self.force_est.update(accel, s.q_wxyz, self.motor.thrust_n, s.vel_ned_m_s)
        return fd, self.force_est.raw

    def _control(self, s: TickSample, t: float, ref: ReferenceSample, phase: str) -> None:
        fd_est, fd_raw = self._estimate(s)
        tau = s.tau_d_frd_nm
        tau_filt = self.torque_filter.update(tau)
        fd_ff = None
        if not self.airborne:
            fd_used = None
        elif phase == "return" and self.stage == "fly":
            mode = self.mode
            if mode == "pd":
                fd_used = None
            elif mode == "baseline":
                fd_used = fd_est
            elif mode == "map":
                if self.return_est is None:
                    self.return_est = estimation.ReturnForceEstimator(
                        self.mission.estimator.residual_cutoff_hz, TICK_S, initial_estimate_ned_n=fd_est)
                if self.feed_forward is None:
                    mp = self.mission.map
                    self.feed_forward = MapFeedForward(self.dmap, mp.lookup, mp.k, mp.max_distance_m,
                                                       mp.lookahead_s, mp.vertical_lookahead_s,
                                                       rotor_drag_1_s=self.mission.vehicle.rotor_drag_1_s or 0.0,
                                                       mass_kg=self.mission.vehicle.mass_kg)
                # the record moved to the velocity the vehicle will have there, and has here
                hit = self.feed_forward.lookup_at(t, s.pos_ned_m, self.reference, s.vel_ned_m_s)
                fd_ff = None if hit is None else hit.force_ned_n
                here = self.feed_forward.lookup_here(s.pos_ned_m, s.vel_ned_m_s)  # the residual's reference
                fd_used = self.return_est.update(fd_raw, fd_ff, None if here is None else here.force_ned_n)
            else:  # oracle
                if s.true_fd_ned_n is None:
                    raise Abort("return mode oracle: the vehicle stopped sending TRUE_FD")
                fd_used = s.true_fd_ned_n
        else:
            fd_used = fd_est
        cmd = self.controller.update(s.pos_ned_m, s.vel_ned_m_s, ref, self.yaw_rad, fd_used)
        self._send(cmd.q_wxyz, cmd.thrust_n, s.time_ms)
        self.motor.advance(self.sender.applied_thrust_n)

        if phase == "outbound" and self.stage == "fly":
            self.dmap.append(t, s.pos_ned_m, s.vel_ned_m_s, fd_est, tau_filt)
            self._maybe_save_map(t)
        elif phase == "hold" and self._map_meta.get("complete") is False and len(self.dmap):
            self._map_meta["complete"] = True
            self._save_map()
            self.dmap.build_index()  # now, not in the return's first tick

        err = math.dist(s.pos_ned_m, ref.pos_ned_m)
        self._log(s, t, ref, phase, fd_est, fd_ff, tau)
        leg = self._legs.get(phase)
        if leg is not None and self.stage == "fly":
            leg.n += 1
            leg.sum_sq += err * err
            if err > leg.max:
                leg.max = err
        self._publish(s, t, ref, phase, err, fd_est, fd_ff, cmd.thrust_n)
        if self.stage == "fly":
            self._check_safety(s, err)

    def _check_safety(self, s: TickSample, err: float) -> None:
        sf = self.mission.safety
        if not sf.inside(s.pos_ned_m):
            raise Abort(f"geofence breach at {[round(x, 3) for x in s.pos_ned_m]} "
                        f"(fence {list(sf.geofence_min_ned_m)} .. {list(sf.geofence_max_ned_m)})")
        if err > sf.max_tracking_error_m:
            raise Abort(f"tracking error {err:.3f} m exceeds max_tracking_error_m {sf.max_tracking_error_m:g}")

    # -- landing -------------------------------------------------------------------------------
    def _landing_ref(self, t: float) -> ReferenceSample:
        end = self._final_ref
        return ReferenceSample(t, "land", end.pos_ned_m, end.vel_ned_m_s, end.acc_ned_m_s2, end.yaw_rad)

    def _tick_touchdown(self, s: TickSample) -> None:
        """After the landing reference: keep flying to the landing point until low, then ramp the
        thrust to zero and wait for the vehicle to report landed; then disarm."""
        t = (s.time_ms - self.t0_ms) / 1000.0
        elapsed = (s.time_ms - self.stage_start_ms) / 1000.0
        height = self.start_ned_m[2] - s.pos_ned_m[2]
        ref = self._landing_ref(t)
        if self._ramp_start_ms is None:
            if height > 3 * GROUND_CLEARANCE_M and elapsed < TOUCHDOWN_TIMEOUT_S:
                self._control(s, t, ref, "land")  # not down yet
                return
            self._ramp_start_ms = s.time_ms
            self._touchdown_thrust_n = self.sender.applied_thrust_n
        fd_est, _ = self._estimate(s)
        self.torque_filter.update(s.tau_d_frd_nm)
        ramp = max(0.0, 1.0 - (s.time_ms - self._ramp_start_ms) / 1000.0 / TOUCHDOWN_RAMP_S)
        vehicle = self.session.vehicle
        if vehicle.heartbeats > self.hb_mark and not vehicle.armed:
            self.stage = "done"  # the autopilot disarmed by itself after touchdown
        elif ramp == 0.0 and (self.telemetry.landed or elapsed > TOUCHDOWN_TIMEOUT_S + TOUCHDOWN_RAMP_S):
            force = not self.telemetry.landed and height < GROUND_CLEARANCE_M
            if not self.telemetry.landed and not force:
                raise Abort(f"no landing detected {elapsed:.1f} s after the landing reference ended "
                            f"(height {height:.2f} m)")
            self._disarm_forced = force
            self._start_command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, FORCE_DISARM_MAGIC if force else 0.0)
            self.stage = "disarm"
            self.stage_start_ms = s.time_ms
        cy, sy = math.cos(self.yaw_rad / 2.0), math.sin(self.yaw_rad / 2.0)
        self._send((cy, 0.0, 0.0, sy), self._touchdown_thrust_n * ramp, s.time_ms)
        self.motor.advance(self.sender.applied_thrust_n)
        self._log(s, t, ref, "land", fd_est, None, s.tau_d_frd_nm)
        self._publish(s, t, ref, "land", math.dist(s.pos_ned_m, ref.pos_ned_m), fd_est, None,
                      self.sender.applied_thrust_n)

    def _tick_disarm(self, s: TickSample) -> None:
        t = (s.time_ms - self.t0_ms) / 1000.0
        fd_est, _ = self._estimate(s)
        ref = self._landing_ref(t)
        if self.pending.done:
            if self.pending.accepted:
                self.stage = "done"
            else:
                height = self.start_ned_m[2] - s.pos_ned_m[2]
                if self._disarm_forced or height >= GROUND_CLEARANCE_M:
                    raise Abort(f"disarm refused after landing: {result_name(self.pending.result)}", land=False)
                self._disarm_forced = True
                self._start_command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, FORCE_DISARM_MAGIC)
        elif (s.time_ms - self.stage_start_ms) / 1000.0 > DISARM_TIMEOUT_S:
            raise Abort("disarm not acknowledged after landing", land=False)
        self._send_idle(s.time_ms)
        self._log(s, t, ref, "land", fd_est, None, s.tau_d_frd_nm)
        self._publish(s, t, ref, "land", math.dist(s.pos_ned_m, ref.pos_ned_m), fd_est, None, 0.0)

    # -- abort ---------------------------------------------------------------------------------
    def _abort(self, exc: Abort) -> None:
        """Record the reason; if the vehicle may be flying, land it (module docstring)."""
        first = not self.aborted
        self.aborted = True
        if first:
            self.abort_reason = exc.reason
            self.say(f"ABORT: {exc.reason}")
        if self.t0_ms is None:
            return  # never armed: nothing to land
        vehicle = self.session.vehicle
        if exc.land:
            if self.profile.land_set_mode is None:
                self._start_command(mavlink2.MAV_CMD_NAV_LAND, 0, 0, 0, float("nan"), float("nan"), float("nan"),
                                    float("nan"))
            else:
                self._start_command(mavlink2.MAV_CMD_DO_SET_MODE, *self.profile.land_set_mode)
        if exc.link_lost:
            return  # the vehicle's own failsafe lands it; nothing more reaches it
        self.stage = "abort_land"
        self.pending = None if not exc.land else self.pending
        disarm_pending = None
        try:
            while True:
                try:
                    s = self.clock.wait_tick()
                except LinkLostError as lost:
                    self.warnings.append(f"abort landing: {lost}")
                    return
                self._count_tick(s)
                t = (s.time_ms - self.t0_ms) / 1000.0
                if self._abort_ref_pos is None:
                    self._abort_ref_pos = _v3(s.pos_ned_m)
                    self._abort_t_s = t
                    height = self.start_ned_m[2] - s.pos_ned_m[2]
                    self._abort_deadline_s = t + max(0.0, height) / ABORT_DESCENT_M_S + ABORT_MARGIN_S
                    self._abort_wall_deadline = time.monotonic() + ABORT_WALL_TIMEOUT_S
                if vehicle.heartbeats > self.hb_mark and not vehicle.armed:
                    return
                if disarm_pending is not None and disarm_pending.done:
                    if disarm_pending.accepted:
                        return
                    disarm_pending = None
                if self.telemetry.landed and disarm_pending is None:
                    disarm_pending = self.session.start_command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0.0)
                if t > self._abort_deadline_s or time.monotonic() > self._abort_wall_deadline:
                    self.warnings.append("abort landing: vehicle not disarmed within the time allowed")
                    return
                self._control(s, t, self._abort_reference(t), "land")
        except KeyboardInterrupt:
            self.warnings.append("abort landing interrupted by the user")
        except Abort as again:
            self.warnings.append(f"abort landing: {again.reason}")

    def _abort_reference(self, t: float) -> ReferenceSample:
        """Descend at ABORT_DESCENT_M_S straight down from where the abort happened."""
        x, y, z0 = self._abort_ref_pos
        z_ground = self.start_ned_m[2] + LAND_DEPTH_M
        z = min(z_ground, z0 + ABORT_DESCENT_M_S * (t - self._abort_t_s))
        vz = ABORT_DESCENT_M_S if z < z_ground else 0.0
        return ReferenceSample(t, "land", (x, y, z), (0.0, 0.0, vz), (0.0, 0.0, 0.0), self.yaw_rad)

    # -- logging, map, status ------------------------------------------------------------------
    def _log(self, s: TickSample, t: float, ref: ReferenceSample, phase: str, fd_est, fd_ff, tau) -> None:
        self.last_t_s = t
        self.csv.write(runlog.FlightRow(
            t, phase, ref.pos_ned_m, s.pos_ned_m, s.vel_ned_m_s, s.q_wxyz, self.sender.applied_thrust_n,
            fd_est, fd_ff if fd_ff is not None else (0.0, 0.0, 0.0),
            tau if tau is not None else (0.0, 0.0, 0.0), s.true_fd_ned_n))

    def _maybe_save_map(self, t_s: float) -> None:
        """Refresh map.npz when a second has passed on the wall clock or the vehicle's (``t_s``)."""
        now = time.monotonic()
        if now - self._map_saved_wall_s >= MAP_SAVE_PERIOD_S or t_s - self._map_saved_t_s >= MAP_SAVE_PERIOD_S:
            self._save_map()
            self._map_saved_wall_s = now
            self._map_saved_t_s = t_s

    def _save_map(self) -> None:
        self.dmap.save_npz(self.run_dir / "map.npz", dict(self._map_meta, samples=len(self.dmap)))

    def _link(self) -> LinkHealth:
        if self.ticks % LINK_STATUS_EVERY_TICKS == 1 or not self._link_health.connected:
            session = self.session
            stats = session.connection.stats
            hb = session.vehicle
            self._link_health = LinkHealth(
                connected=True, heartbeat_age_s=session.heartbeat_age_s(),
                msg_rates_hz=dict(self.rates.update(self._now_s)),
                packets_received=stats.packets_received, packets_lost=stats.packets_lost, armed=hb.armed,
                mode=self.profile.mode_name(hb.custom_mode))
            tel = self.telemetry
            if tel.statustext_count != self._statustext_seen:
                self._statustext_seen = tel.statustext_count
                self._statustexts = tuple(text for _, text in list(tel.statustexts)[-5:])
        return self._link_health

    def _publish_pre(self, s: TickSample) -> None:
        self.status = FlightStatus(
            mission=self.mission.name, return_mode=self.mode, phase="connect", t_s=0.0,
            pos_ned_m=s.pos_ned_m, link=self._link(), warnings=tuple(self.warnings), statustexts=self._statustexts,
            max_tracking_error_m=self.mission.safety.max_tracking_error_m, run_dir=str(self.run_dir))
        self.display.update(self.status)

    def _publish(self, s: TickSample, t: float, ref: ReferenceSample, phase: str, err: float, fd_est, fd_ff,
                 thrust_n: float) -> None:
        legs = self._legs
        rmse = {k: math.sqrt(v.sum_sq / v.n) for k, v in legs.items() if v.n}
        mx = {k: v.max for k, v in legs.items() if v.n}
        warnings = self.warnings
        limit = self.mission.safety.max_tracking_error_m
        if err > WARN_TRACKING_FRACTION * limit and self.stage == "fly":
            warnings = warnings + [f"tracking error {err:.2f} m (limit {limit:g} m)"]
        ref_obj = self.reference
        self.status = FlightStatus(
            mission=self.mission.name, return_mode=self.mode,
            phase="aborted" if self.stage == "abort_land" else phase, t_s=t,
            mission_duration_s=ref_obj.duration_s, phase_times_s=self._phase_times,
            pos_ned_m=s.pos_ned_m, ref_ned_m=ref.pos_ned_m, error_m=err, leg_rmse_m=rmse, leg_max_error_m=mx,
            fd_est_ned_n=_v3(fd_est), fd_ff_ned_n=None if fd_ff is None else _v3(fd_ff),
            fd_true_ned_n=s.true_fd_ned_n, thrust_n=thrust_n, thrust_norm=self.sender.last_thrust_norm,
            tilt_deg=math.degrees(tilt_from_quat(s.q_wxyz)), map_samples=len(self.dmap), link=self._link(),
            warnings=tuple(warnings), statustexts=self._statustexts, abort_reason=self.abort_reason,
            max_tracking_error_m=limit, run_dir=str(self.run_dir))
        self.display.update(self.status)

    def final_status(self) -> FlightStatus:
        base = self.status or FlightStatus(mission=self.mission.name, return_mode=self.mode)
        legs = self._legs
        return replace(base, phase="aborted" if self.aborted else "done", abort_reason=self.abort_reason,
                       leg_rmse_m={k: math.sqrt(v.sum_sq / v.n) for k, v in legs.items() if v.n},
                       leg_max_error_m={k: v.max for k, v in legs.items() if v.n}, warnings=tuple(self.warnings))

    def _finish_files(self) -> None:
        self.csv.close()
        if len(self.dmap):
            try:
                self._save_map()
            except Exception as exc:  # never lose the rest of the run over the map
                self.warnings.append(f"map.npz not written: {exc}")

    # -- figures -------------------------------------------------------------------------------
    @property
    def vehicle_time_s(self) -> float:
        if self.first_tick_ms is None:
            return 0.0
        return (self.last_tick_ms - self.first_tick_ms) / 1000.0

    @property
    def cpu_time_s(self) -> float:
        """CPU seconds of this process (all threads) over the same ticks."""
        return self.last_tick_cpu_s - self.first_tick_cpu_s

    @property
    def wall_time_s(self) -> float:
        if self.first_tick_wall_s is None:
            return 0.0
        return self.last_tick_wall_s - self.first_tick_wall_s


def _connect_and_prepare(session: Session, telemetry: Telemetry, mission: Mission, profile: AutopilotProfile,
                         url: str, timeout_s: float, sitl: SitlProcess | None,
                         say) -> tuple[list[str], dict[str, float]]:
    """Wait for the vehicle, ask for the streams, set the profile's parameters.

    Returns the warnings and the airframe parameters the vehicle published (name -> value)."""
    warnings: list[str] = []
    deadline = time.monotonic() + timeout_s
    while session.vehicle.heartbeats == 0:
        if sitl is not None:
            sitl.check()
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise session.no_link_error(url, timeout_s)
        session.poll(min(0.1, max(0.0, remaining)))
    hb = session.vehicle
    say(f"vehicle {hb.system_id}/{hb.component_id} on {url}: {profile.mode_name(hb.custom_mode)}, "
        f"{'armed' if hb.armed else 'disarmed'}")
    if hb.autopilot != profile.mav_autopilot:
        warnings.append(f"HEARTBEAT autopilot {hb.autopilot} is not what the {profile.name} profile expects "
                        f"({profile.mav_autopilot})")
    if hb.armed:
        raise CommandError(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, None,
                           "the vehicle is already armed: windback only starts from a disarmed vehicle")
    for pending in telemetry.request_streams():
        while not pending.done:
            session.poll(0.02)
        if not pending.accepted:
            warnings.append(f"stream request for message {int(pending.params[0])} answered "
                            f"{result_name(pending.result)}")
    for change in prepare_params(session, profile):
        say(f"parameter {change}")
    names = AIRFRAME_PARAMS + ((profile.rotor_drag_param,) if profile.rotor_drag_param else ())
    airframe = session.read_params(names, AIRFRAME_PARAMS_TIMEOUT_S)
    v = mission.vehicle
    for name, ours, what in (("VEH_MASS_KG", v.mass_kg, "vehicle.mass_kg"),
                             ("VEH_THR_MAX_N", v.max_thrust_n, "vehicle.max_thrust_n")):
        if name in airframe and abs(airframe[name] - ours) > AIRFRAME_MISMATCH * ours:
            warnings.append(f"the mission's {what} is {ours:g} but the vehicle reports {name} = {airframe[name]:g}")
    w = hover_thrust_warning(session, profile, mission.vehicle.mass_kg, mission.vehicle.max_thrust_n)
    if w:
        warnings.append(w)
    return warnings, airframe


def fly(mission: Mission, options: FlyOptions = FlyOptions()) -> FlightResult:
    """Fly ``mission`` once and write its run directory (module docstring).

    Raises NoLinkError (no heartbeat in time), LinkError (the connection cannot be opened),
    SitlError (the SITL child failed), CommandError/ParamError (the vehicle refused the set-up).
    """
    from rich.console import Console

    console = options.console if options.console is not None else Console()

    def say(text: str) -> None:
        if not options.quiet:
            console.print(text, markup=False, highlight=False)

    if options.return_mode is not None:
        mission = mission.with_return_mode(options.return_mode)
    if options.connect is not None:
        mission = mission.with_connection(options.connect)
    if options.sitl_world is not None or options.sitl_seed is not None:
        mission = mission.with_sitl(options.sitl_world, options.sitl_seed)
    profile = get_profile(mission.autopilot)
    key_file = options.signing_key_file or mission.signing_key_file
    signing_key = load_signing_key(key_file) if key_file else None

    run_dir = make_run_dir(mission, options)
    say(f"run directory: {run_dir}")
    sitl: SitlProcess | None = None
    connection: Connection | None = None
    runner: FlightRunner | None = None
    display = None
    drag_source = None
    wall_start = time.monotonic()
    try:
        if options.sitl:
            transport = PymavlinkTransport("udpin:127.0.0.1:0")
            port = transport.local_port
            url = f"udpin:127.0.0.1:{port}"
            a = mission.route.a_ned_m
            cfg = SitlConfig(world=mission.sitl.world, seed=mission.sitl.seed, api_url=f"udpout:127.0.0.1:{port}",
                             gcs_url=f"udpout:127.0.0.1:{free_udp_port()}", spawn_ned_m=(a[0], a[1]),
                             lockstep=options.lockstep, signing_key_file=key_file)
            sitl = SitlProcess(cfg, list(options.sitl_command) if options.sitl_command else None)
            say(f"starting sitl: world {cfg.world}, seed {cfg.seed}{', lockstep' if cfg.lockstep else ''}")
            sitl.start()
        elif options.transport is not None:
            url = "the given transport"
            transport = options.transport
        else:
            url = mission.connection
            transport = PymavlinkTransport(url)
        connection = Connection(transport, tlog_path=run_dir / "telemetry.tlog", signing_key=signing_key)
        session = Session(connection)
        telemetry = Telemetry(session)
        session.decode_only_handled()
        timeout_s = options.heartbeat_timeout_s or (SITL_HEARTBEAT_TIMEOUT_S if options.sitl else HEARTBEAT_TIMEOUT_S)
        say(f"waiting for a vehicle on {url} ...")
        try:
            warnings, airframe = _connect_and_prepare(session, telemetry, mission, profile, url, timeout_s, sitl, say)
            if mission.vehicle.motor_time_constant_s is None and "VEH_MOT_TAU_S" in airframe:
                mission = replace(mission, vehicle=replace(mission.vehicle,
                                                           motor_time_constant_s=airframe["VEH_MOT_TAU_S"]))
            mission, drag_source, drag_warning = _rotor_drag(mission, profile, airframe)
            if drag_warning:
                warnings.append(drag_warning)
            elif mission.return_leg.mode == "map":
                say(f"map: the record is moved to the return's speed with rotor drag "
                    f"{mission.vehicle.rotor_drag_1_s:.3g} 1/s ({drag_source})")
        except (CommandError, ParamError) as exc:
            raise _SetupRefused(str(exc)) from None
        runner = FlightRunner(mission, session, telemetry, profile, run_dir, _fallback_display(), say,
                              world=mission.sitl.world if options.sitl else None)
        runner.warnings.extend(warnings)
        for w in warnings:
            say(f"warning: {w}")
        display = _make_display(options, console)
        runner.display = display
        display.start()
        runner.run()
    except _SetupRefused as exc:
        report = _write_report(run_dir, mission, None, options, True, str(exc), connection, sitl, wall_start,
                               drag_source)
        _finish(connection, sitl)
        return FlightResult(run_dir, report, True, str(exc), 0.0, 0.0, 0)
    except BaseException as exc:
        if display is not None:
            display.stop(runner.final_status() if runner is not None else None)
            display = None
        _finish(connection, sitl)
        if runner is not None:  # a bug mid-flight: keep what was flown
            try:
                _write_report(run_dir, mission, runner, options, True, f"internal error: {type(exc).__name__}: {exc}",
                              connection, sitl, wall_start, drag_source)
            except Exception:
                pass
        raise
    if display is not None:
        display.stop(runner.final_status())
    _finish(connection, sitl)
    report = _write_report(run_dir, mission, runner, options, runner.aborted, runner.abort_reason, connection,
                           sitl, wall_start, drag_source)
    if options.write_plots:
        _write_plots(run_dir, say)
    return FlightResult(run_dir, report, runner.aborted, runner.abort_reason, runner.vehicle_time_s,
                        runner.wall_time_s, runner.ticks)


def _rotor_drag(mission: Mission, profile: AutopilotProfile, airframe: dict[str, float]):
    """The rotor momentum-drag coefficient the return's map lookup uses (1/s): the mission's
    ``vehicle.rotor_drag_1_s``, else the autopilot's own parameter (PX4 ``EKF2_MCOEF``, ArduPilot
    ``EK3_DRAG_MCOEF``), else 0 (the record fed forward at the speed it was taken at).
    Returns ``(mission with it set, where it came from, a warning or None)``."""
    v = mission.vehicle
    if v.rotor_drag_1_s is not None:
        return mission, "mission vehicle.rotor_drag_1_s", None
    name = profile.rotor_drag_param
    value = airframe.get(name) if name else None
    warning = None
    if value is None or not (math.isfinite(value) and 0.0 <= value <= ROTOR_DRAG_MAX_1_S):
        if mission.return_leg.mode == "map":
            what = f"no usable {name}" if name else "no rotor-drag parameter"
            warning = (f"the vehicle reports {what}: the map is fed forward as recorded, not moved to the "
                       "return's speed (set vehicle.rotor_drag_1_s in the mission)")
        value, source = 0.0, "none"
    else:
        source = f"vehicle {name}"
    return replace(mission, vehicle=replace(v, rotor_drag_1_s=float(value))), source, warning


class _SetupRefused(Exception):
    """The vehicle refused the set-up (a command or a parameter): the flight is aborted before take-off."""


def _finish(connection: Connection | None, sitl: SitlProcess | None) -> None:
    if connection is not None:
        connection.close()
    if sitl is not None:
        sitl.stop()
        sitl.cleanup_log()


def _write_report(run_dir: Path, mission: Mission, runner: FlightRunner | None, options: FlyOptions, aborted: bool,
                  reason: str | None, connection: Connection | None, sitl: SitlProcess | None,
                  wall_start: float, rotor_drag_source: str | None = None) -> dict:
    legs: dict = {}
    csv_path = run_dir / "flight.csv"
    if csv_path.exists():
        try:
            legs = runlog.leg_metrics(runlog.read_flight_csv(csv_path), mission.leg_speeds(), TICK_S)
        except runlog.RunFileError:
            legs = {}
    stats = connection.stats if connection is not None else None
    extra = {
        "autopilot": mission.autopilot,
        "connection": "sitl" if options.sitl else mission.connection,
        "world": mission.sitl.world if options.sitl else None,
        "seed": mission.sitl.seed if options.sitl else None,
        "lockstep": bool(options.sitl and options.lockstep),
        "route_ned_m": [list(p) for p in mission.route.points_ned_m],
        "map": {"lookup": mission.map.lookup, "k": mission.map.k, "max_distance_m": mission.map.max_distance_m,
                "lookahead_s": mission.map.lookahead_s, "vertical_lookahead_s": mission.map.vertical_lookahead_s,
                "samples": len(runner.dmap) if runner is not None else 0},
        "estimator": {"force_cutoff_hz": mission.estimator.force_cutoff_hz,
                      "residual_cutoff_hz": mission.estimator.residual_cutoff_hz,
                      "bias_cutoff_hz": mission.estimator.bias_cutoff_hz},
        "vehicle": {"mass_kg": mission.vehicle.mass_kg, "max_thrust_n": mission.vehicle.max_thrust_n,
                    "motor_time_constant_s": runner.motor_time_constant_s if runner is not None else None,
                    "rotor_drag_1_s": mission.vehicle.rotor_drag_1_s, "rotor_drag_source": rotor_drag_source},
        "ticks": runner.ticks if runner is not None else 0,
        "vehicle_time_s": runner.vehicle_time_s if runner is not None else 0.0,
        "wall_time_s": runner.wall_time_s if runner is not None else time.monotonic() - wall_start,
        "gcs_cpu_time_s": runner.cpu_time_s if runner is not None else None,
        "link": {"packets_received": stats.packets_received if stats else 0,
                 "packets_lost": stats.packets_lost if stats else 0,
                 "bad_data": stats.bad_data if stats else 0,
                 "unsigned_received": stats.unsigned_received if stats else 0,
                 "setpoint_resends": runner.clock.kicks if runner is not None else 0,
                 "signed": bool(connection.signing) if connection is not None else False},
        "warnings": list(runner.warnings) if runner is not None else [],
        "mission_file": mission.path,
        "finished_utc": utc_stamp(),
    }
    if sitl is not None:
        extra["sitl"] = {"command": sitl.command, "pid": sitl.proc.pid if sitl.proc else None,
                         "exit_code": sitl.returncode}
    report = runlog.build_report(mission.name, mission.return_leg.mode, legs, aborted, reason, **extra)
    runlog.write_json_atomic(run_dir / "report.json", report)
    return report


def _write_plots(run_dir: Path, say) -> None:
    """Draw plots/ after the flight's files are safe (what a figure cannot show is noted in it)."""
    from groundstation.app import plots

    try:
        plots.write_plots(run_dir)
    except KeyboardInterrupt:
        say("plots skipped (interrupted); `gcs report RUN_DIR` draws them")
    except Exception as exc:  # a plot must never cost the flight's files
        say(f"warning: plots not drawn: {exc}")


__all__ = ["FlyOptions", "FlightResult", "FlightRunner", "fly", "make_run_dir", "Abort", "NoLinkError", "LinkError",
           "SitlError", "HEARTBEAT_TIMEOUT_S"]
