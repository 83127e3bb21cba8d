"""The state machine of one flight and its 50 Hz loop on the vehicle's clock.

``FlightRunner(...).run()`` flies a mission over an open session that ``preflight`` has set up
(``flight.fly`` does both). Touchdown, disarm and the abort landing are ``landing``; the files
``rundir``; the dashboard's snapshot ``status_publisher``; the return's force by mode
``method.return_modes``. Anything that stops the flight is a ``safety.Abort``.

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
3. the force the controller cancels: outbound and hold ``baseline``; return: the mission's
   return mode (``method.return_modes``, chosen at the return's first tick); within
   ``GROUND_CLEARANCE_M`` of the ground none (the estimate reads the ground's normal force);
4. PD control -> attitude + thrust -> SET_ATTITUDE_TARGET;
5. record (outbound: one map sample per tick), log, safety checks, status for the display.
"""

from __future__ import annotations

import collections
import functools
import math
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import all as mavlink2

from groundstation.app import landing, preflight, rundir, runlog, takeoff
from groundstation.app.mission import Mission, controller_gains
from groundstation.app.safety import Abort, check_in_flight
from groundstation.app.status_publisher import StatusPublisher
from groundstation.app.stop_signals import interrupt_reason
from groundstation.app.wording import counted
from groundstation.link.profiles import AttitudeSetpointSender, AutopilotProfile, SetpointError
from groundstation.link.session import Session
from groundstation.link.telemetry import LinkLostError, Telemetry, TickSample, VehicleClock, VehicleDataError
from groundstation.method import estimation
from groundstation.method.control import DEFAULT_ACC_LEAD_S, DEFAULT_INNER_LOOP, TICK_S, PositionController
from groundstation.method.dmap import response_smoothing_sigma_m
from groundstation.method.frames import euler_to_quat
from groundstation.method.hover import WINDOW_S as HOVER_WINDOW_S, HoverThrustScale
from groundstation.method.learning import ReturnLearner, learning_design
from groundstation.method.observer import DisturbanceObserver, ObserverInput
from groundstation.method.reference import ReferenceSample, RoundTripReference
from groundstation.method.response import VehicleTiming
from groundstation.method.velocity import HORIZONTAL, VERTICAL, PositionVelocity, VelocityCheck
from groundstation.method.return_modes import MapOptions, ReturnContext, ReturnModeError, ReturnTick, start_return_mode

PRE_FLIGHT_STAGES = ("stream", "offboard", "arm")
PLOTS_SKIPPED_LINK_LOST = "plots/ not drawn: the link to the vehicle was lost, so gcs exits at once (gcs report RUN_DIR draws them)"
"""After a lost link the flight's files are written and gcs exits within link_timeout_s + 1 s (the
user must learn at once that the vehicle is on its own); drawing the plots would take about 1.2 s more."""
NO_FORCE = (0.0, 0.0, 0.0)


def _v3(a) -> tuple[float, float, float]:
    return (float(a[0]), float(a[1]), float(a[2]))


class DisturbanceEstimate:
    """The live estimates one tick needs: eq. (7)'s force with the commanded thrust through the
    motor lag, fused with the position by the disturbance observer (unless the mission asks for
    the paper's low-pass), the filtered onboard torque estimate, and whether the vehicle is off
    the ground."""

    def __init__(self, mission: Mission, motor_time_constant_s: float):
        v, est = mission.vehicle, mission.estimator
        self.mass_kg = v.mass_kg
        self.force = estimation.ForceEstimator(v.mass_kg, est.force_cutoff_hz, TICK_S, bias_cutoff_hz=est.bias_cutoff_hz)
        self.observer = (DisturbanceObserver(est.force_cutoff_hz, est.disturbance_walk_m_s2, est.position_noise_m, TICK_S)
                         if est.observer else None)
        self.observer_input: ObserverInput | None = None  # this tick's, for the return mode
        self._u_prev: np.ndarray | None = None  # thrust and gravity acceleration at the previous tick
        self.torque = estimation.TorqueFilter(est.torque_cutoff_hz, TICK_S)
        self.motor = estimation.MotorThrustModel(motor_time_constant_s, TICK_S, 0.0)
        self.motor_time_constant_s = motor_time_constant_s
        self.airborne = False
        self._in_flight: collections.deque[float] = collections.deque()  # thrusts not yet at the vehicle
        self._prev_ms: int | None = None  # vehicle time of the previous update

    def advance_motor(self, thrust_n: float, delay_ticks: int) -> None:
        """The motor model one tick on with the thrust commanded ``delay_ticks`` ticks ago (the
        uplink's extra delay, method.response.UplinkDelay; 0: the one just sent)."""
        self._in_flight.append(thrust_n)
        while len(self._in_flight) > delay_ticks + 1:
            self._in_flight.popleft()
        self.motor.advance(self._in_flight[0])

    def update(self, s: TickSample, height_m: float, vel_ned_m_s) -> tuple[np.ndarray, np.ndarray]:
        """Update eq. (7) and the observer with the velocity the controller uses (the vehicle's, or
        its position's derivative where the two disagree); returns (estimate, eq. 7 raw) force,
        NED, N. Restarts from zero at lift-off (forget the ground's normal force)."""
        airborne = height_m > landing.GROUND_CLEARANCE_M
        lift_off = airborne and not self.airborne
        if lift_off:
            self.force.reset(NO_FORCE)
        self.airborne = airborne
        since_s = None if self._prev_ms is None else (s.time_ms - self._prev_ms) / 1000.0
        self._prev_ms = s.time_ms
        fd = self.force.update(s.accel_frd_m_s2, s.q_wxyz, self.motor.thrust_n, vel_ned_m_s, since_s)
        raw = self.force.raw
        if self.observer is None or not airborne:
            self.observer_input = None
            return fd, raw
        u_now = -self.motor.thrust_n / self.mass_kg * self.force.R_ned_frd[:, 2]
        u_now[2] += estimation.GRAVITY_M_S2
        # the thrust over the period just ended: the mean of its ends (trapezoid)
        u = u_now if self._u_prev is None else 0.5 * (u_now + self._u_prev)
        self._u_prev = u_now
        if lift_off:
            self.observer.start(s.pos_ned_m, vel_ned_m_s)
            self.observer_input = None
            return np.zeros(3), raw
        self.observer_input = ObserverInput(s.pos_ned_m, raw / self.mass_kg if s.imu_samples > 0 else None, u, since_s)
        d = self.observer.update(s.pos_ned_m, self.observer_input.z_ned_m_s2, u, since_s)
        return self.mass_kg * d, raw


class FlightRunner:
    """The state machine of one flight over an open session (module docstring)."""

    def __init__(self, mission: Mission, session: Session, telemetry: Telemetry, profile: AutopilotProfile,
                 run_dir: Path, display, say, *, world: str | None = None,
                 ready_timeout_s: float | None = None, spin_up_s: tuple[float, float] = (0.0, 0.0),
                 prior_map=None):
        self.mission = mission
        self.session = session
        self.telemetry = telemetry
        self.profile = profile
        self.say = say
        v = mission.vehicle
        self.sender = AttitudeSetpointSender(session, profile, v.max_thrust_n)
        self.controller = PositionController(controller_gains(mission), v.mass_kg, estimation.GRAVITY_M_S2)
        self.estimate = DisturbanceEstimate(mission, v.motor_time_constant_s if v.motor_time_constant_s is not None
                                            else estimation.DEFAULT_MOTOR_TIME_CONSTANT_S)
        self.return_mode = None  # the return mode's object, from the return's first tick
        # before arming, silence is a vehicle not yet ready, not a lost link (ready_timeout_s);
        # from arming on, the mission's link timeout
        self.ready_timeout_s = mission.ready_timeout_s if ready_timeout_s is None else ready_timeout_s
        # vehicle s after the arming ACK: (motors still, motors following: take off); preflight.Preflight
        self.spin_up_s = spin_up_s
        self.clock = VehicleClock(session, telemetry, period_ms=int(round(TICK_S * 1000.0)),
                                  link_timeout_s=self.ready_timeout_s,
                                  kick=self._kick, kick_after_s=max(0.05, mission.safety.link_timeout_s / 2))
        self.files = rundir.RunRecorder(run_dir, world)
        self.publisher = StatusPublisher(mission, session, telemetry, profile, run_dir, display)
        self.times = rundir.TickTimes()
        self.stage = "stream"
        self.stage_start_ms: int | None = None
        self.pending = None
        self.warnings: list[str] = []
        self._above_floor = False   # the geofence's floor holds from the first tick above it to the landing
        self.abort_reason: str | None = None
        self.reference: RoundTripReference | None = None
        self.t0_ms: int | None = None
        self.start_ned_m: tuple[float, float, float] | None = None
        self.yaw_rad = 0.0
        self.hb_mark = 0
        self.arm_retry_at_ms: int | None = None  # vehicle ms of the next arming attempt (takeoff.tick_arm)
        self.arm_first_refused_ms: int | None = None
        self.touchdown = landing.Touchdown()
        self.timing = VehicleTiming(TICK_S, DEFAULT_ACC_LEAD_S, mission.controller.acc_lead_s, mission.map.lookahead_s,
                                    mission.controller.feedback_lead)
        telemetry.on_setpoint_echo = self.timing.uplink.echo
        self._phase = ""  # the reference's phase at the last tick flown
        self.hover = HoverThrustScale(v.mass_kg, estimation.GRAVITY_M_S2) if v.thrust_scale else None
        self.prior_map = prior_map  # earlier trips' map (--map), merged with this trip's record at the return
        self.trips: dict | None = None  # method.trips.merge_trips's figures
        self._record_var = np.zeros(3)  # the observer's posterior variance summed over the outbound, N^2
        self._record_var_n = 0
        self.velocity_check = VelocityCheck(HORIZONTAL)
        self.vertical_velocity_check = VelocityCheck(VERTICAL)
        self.position_velocity = PositionVelocity()
        self._velocity_tick: tuple[TickSample, tuple] | None = None  # this tick's sample and velocity
        self.accel_noise: tuple[tuple[float, float, float], float] | None = None  # at the return's start
        self.record_delay_s: float | None = None  # the record's delay compensated on the return, s
        self.record_smoothing_m: float | None = None  # the record's smoothing sigma on the return, m
        self._return_records = None  # the records the return may feed forward, once prepared
        self.learner: ReturnLearner | None = None  # the return learnt over trips (method.learning), once prepared
        self.truth_frame_offset_m: tuple[float, float, float] | None = None  # local minus TRUE_POS at take-off
        session.on_warning = self._warn
        self.link_lost = False  # the flight ended because nothing reached the vehicle any more

    def _warn(self, text: str) -> None:
        """A warning from the link layer (another system commanding the vehicle): said and reported."""
        self.warnings.append(text)
        self.say(f"warning: {text}")

    @property
    def aborted(self) -> bool:
        return self.abort_reason is not None

    @property
    def display(self):
        return self.publisher.display

    @display.setter
    def display(self, display) -> None:
        self.publisher.display = display

    # -- driving -------------------------------------------------------------------------------
    def run(self) -> None:
        """Fly until done or aborted. KeyboardInterrupt (Ctrl-C, or SIGTERM/SIGHUP through
        ``stop_signals``) lands like a safety abort (a second one stops)."""
        try:
            try:
                self.send_idle(0)
                waited_s = preflight.wait_ready(self.session, self.telemetry, self.ready_timeout_s,
                                                self.sender.resend, self.say)
                if waited_s > preflight.READY_SAY_EVERY_S:
                    self.say(f"vehicle ready after {waited_s:.1f} s")
                self._loop()
            except Abort as exc:
                self._abort(exc)
            except KeyboardInterrupt as exc:
                self._abort(Abort(interrupt_reason(exc)))
        finally:
            self.warnings.extend(self.files.close())

    def _loop(self) -> None:
        handlers = {"stream": self._tick_stream, "offboard": self._tick_offboard, "arm": self._tick_arm,
                    "spin_up": self._tick_spin_up, "fly": self.tick_fly, "touchdown": self._tick_touchdown,
                    "disarm": self._tick_disarm}
        while self.stage != "done":
            sample = self.wait_tick()
            self._check_vehicle()
            stage = self.stage
            handlers[stage](sample)
            if stage in PRE_FLIGHT_STAGES:
                # after the stage's command (if any): the vehicle handles the command before the
                # setpoint, so its ACK arrives before the next tick's LOCAL_POSITION_NED and the
                # next stage starts on a tick that does not depend on process scheduling
                self.send_idle(sample.time_ms)
                self.publisher.before_takeoff(sample, self.warnings)

    def wait_tick(self) -> TickSample:
        try:
            sample = self.clock.wait_tick()
        except LinkLostError as exc:
            raise Abort(str(exc), land=True, link_lost=True) from None
        except VehicleDataError as exc:
            raise Abort(str(exc), land=True) from None
        self.times.count(sample.time_ms)
        return sample

    def send(self, q_wxyz, thrust_n: float, time_ms: int) -> None:
        try:
            self.sender.send(q_wxyz, thrust_n, time_ms)
        except SetpointError as exc:
            raise Abort(f"controller produced an invalid setpoint: {exc}") from None
        self.clock.mark_sent()
        self.files.timing.sent()
        self.timing.uplink.sent(time_ms, self.sender.last_thrust_norm)
        self.estimate.advance_motor(self.sender.applied_thrust_n, self.timing.uplink.extra_ticks)

    def _kick(self) -> None:
        """Telemetry is late: resend the last setpoint, stamped with the newest tick we hold. If that
        tick's setpoint was never sent (the loop was interrupted between the tick and its setpoint),
        the new stamp lets a lockstep vehicle run on; if it was, the stamp repeats and the vehicle,
        merely slow, is not run a tick ahead of us (docs/wire.md "Clock and lockstep"). The stamp is
        the newest position received, if that is newer than the newest tick. A stop signal that
        lands while a position is being received can lose that position altogether: the vehicle
        then waits for a setpoint the loop never sends. So in the abort landing, where a tick more
        or less does not matter and landing does, a kick after the newest tick's setpoint went out
        is stamped one tick past it."""
        newest = self.telemetry.position_time_ms  # -1 before the first
        last = self.clock.last_tick_ms
        if last is None:
            self.sender.resend(newest if newest >= 0 else None)
        elif self.stage == "abort_land" and self.sender.last_time_ms >= last:
            # the newest tick's setpoint went out, and no position since: after a stop signal that
            # may be a position lost on its way in; a tick more or less does not matter here
            self.sender.resend(max(newest, last + self.clock.period_ms))
        else:
            self.sender.resend(max(newest, last))

    def level_q(self) -> np.ndarray:
        """Level attitude at the held yaw."""
        return euler_to_quat(0.0, 0.0, self.yaw_rad)

    def send_idle(self, time_ms: int) -> None:
        """Level attitude at the held yaw, zero thrust (before take-off, after touchdown)."""
        self.send(self.level_q(), 0.0, time_ms)

    def start_command(self, command: int, *params: float):
        self.pending = self.session.start_command(command, *params)
        return self.pending

    def ref_time_s(self, s: TickSample) -> float:
        """Reference time of ``s``, s since arming."""
        return (s.time_ms - self.t0_ms) / 1000.0

    def height_m(self, s: TickSample) -> float:
        return self.start_ned_m[2] - s.pos_ned_m[2]

    def _tick_touchdown(self, s: TickSample) -> None:
        landing.tick_touchdown(self, s)

    def _tick_disarm(self, s: TickSample) -> None:
        landing.tick_disarm(self, s)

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

    # -- stages before take-off (takeoff.py) and after the mission (landing.py) -----------------
    def _tick_stream(self, s: TickSample) -> None:
        takeoff.tick_stream(self, s)

    def _set_feedback_lead(self) -> None:
        """The position loop's lead for the vehicle's identified time constant (control.FeedbackLead),
        and the dashboard's line on the vehicle's response."""
        leads = self.timing.leads
        lead = leads.feedback_lead
        self.publisher.response = (
            f"lag {leads.lag_s:.3f} s ({'identified' if leads.adopted else 'the design value'})",
            f"leads: acc {leads.acc_lead_s:.3f} s, look-ahead {leads.lookahead_s:.3f} s, feedback "
            + (f"{lead[0]:.3f}→{lead[1]:.3f} s" if lead is not None else "none"))
        was = self.controller.feedback_lead
        if lead == ((was.tau_s, was.tau0_s) if was is not None else None):
            return
        self.controller.set_feedback_lead(lead)
        if lead is not None:
            self.say(f"feedback lead: the vehicle's {lead[0]:.3f} s first-order response led to {lead[1]:.3f} s "
                     "(the design's lag after its dead time)")

    def _tick_offboard(self, s: TickSample) -> None:
        takeoff.tick_offboard(self, s)

    def _tick_arm(self, s: TickSample) -> None:
        takeoff.tick_arm(self, s)

    def _tick_spin_up(self, s: TickSample) -> None:
        takeoff.tick_spin_up(self, s)

    # -- flying --------------------------------------------------------------------------------
    def tick_fly(self, s: TickSample) -> None:
        t = self.ref_time_s(s)
        c = self.mission.controller
        ref = self.reference.sample(t, self.timing.leads.acc_lead_s, c.vertical_acc_lead_s)
        if ref.phase != self._phase:
            self._phase = ref.phase
            if ref.phase == "outbound" and self.hover is not None:
                # the hover that ended the take-off: the vehicle's thrust against the model's (method.hover)
                self.sender.thrust_scale = self.hover.finish()
                self.say(f"thrust scale: {self.hover.reason}")
            if ref.phase == "outbound" and self.timing.start_outbound():
                # the vehicle's own lag, from the take-off, for the outbound (method.response)
                self.say(f"response lag {self.timing.leads.lag_s:.3f} s, {self.timing.leads.source}: acceleration lead "
                         f"{self.timing.leads.acc_lead_s:.3f} s")
                ref = self.reference.sample(t, self.timing.leads.acc_lead_s, c.vertical_acc_lead_s)
            if ref.phase == "return" and self.timing.start_return():
                # the vehicle's own lag, from the take-off, the outbound and the hold, for the
                # return (method.response); the reference again with it
                self.say(f"response lag {self.timing.leads.lag_s:.3f} s, {self.timing.leads.source}: acceleration lead "
                         f"{self.timing.leads.acc_lead_s:.3f} s, map look-ahead {self.timing.leads.lookahead_s:.3f} s")
                ref = self.reference.sample(t, self.timing.leads.acc_lead_s, c.vertical_acc_lead_s)
            if ref.phase in ("outbound", "return"):
                self._set_feedback_lead()
            if ref.phase == "land":
                self._end_return()
            if ref.phase == "return" and self.estimate.observer is not None:
                obs = self.estimate.observer
                self.accel_noise = (tuple(float(x) for x in obs.measured_noise_m_s2), obs.noise_floor_m_s2)
                self.say("accelerometer noise " + "/".join(f"{x:.3f}" for x in self.accel_noise[0])
                         + f" m/s^2 per sample (N/E/D; the observer's floor {obs.noise_floor_m_s2:.3f})")
        if t >= self.reference.duration_s:
            self.stage = "touchdown"
            self.stage_start_ms = s.time_ms
            landing.tick_touchdown(self, s)
            return
        self.control(s, t, ref, ref.phase)

    def _return_force(self, s: TickSample, t: float, fd_est: np.ndarray, fd_raw: np.ndarray, vel):
        """The return mode's force for this tick (the mode starts at the return's first tick), at
        the velocity the tick flies on (the map's speed correction needs the vehicle's true speed)."""
        if self.return_mode is None:
            m = self.mission
            mp = m.map
            self.return_mode = start_return_mode(m.return_leg.mode, ReturnContext(
                dmap=self._record_for_return(), reference=self.reference,
                map=MapOptions(mp.lookup, mp.k, mp.max_distance_m, self.timing.leads.lookahead_s, mp.vertical_lookahead_s,
                               self.timing.leads.lag_compensation(mp.lag_compensation)),
                residual_cutoff_hz=m.estimator.residual_cutoff_hz, tick_s=TICK_S, mass_kg=m.vehicle.mass_kg,
                rotor_drag_1_s=m.vehicle.rotor_drag_1_s or 0.0, fd_est_ned_n=fd_est, observer=self.estimate.observer))
        try:
            return self.return_mode.force(ReturnTick(t, s.pos_ned_m, vel, fd_est, fd_raw, s.true_fd_ned_n,
                                                     self.estimate.observer_input))
        except ReturnModeError as exc:
            raise Abort(str(exc)) from None

    def _record_for_return(self):
        """The record the return feeds forward (prepared at the hold, or now with no hold), for
        the return's lag compensation as decided now that the return refitted the lag: smoothed
        to the vehicle's own response where the record is shifted, to the design vehicle's where
        it is inverted (the feedback lead and the inverse make the vehicle answer as the design
        does, so no finer detail is of use to it), as moved back where it is not smoothed."""
        if self._return_records is None:
            self._return_records = self._prepare_return_records()
        moved, smoothed = self._return_records
        mode = self.timing.leads.lag_compensation(self.mission.map.lag_compensation)
        if mode not in smoothed:
            return moved
        record, sigma, lag_s, whose = smoothed[mode]
        self.record_smoothing_m = sigma
        self.say(f"record smoothed along the path over {100 * sigma:.1f} cm (sigma: {whose} {lag_s:.3f} s "
                 f"response at the {self.reference.return_reached_speed_m_s:.3g} m/s the return reaches)")
        return record

    def _prepare_return_records(self):
        """With ``map.delay_compensation``, the record moved back along the path by the delay of
        the estimate that recorded it (the observer's ramp lag with the noise it measured, or the
        paper's low-pass's), since the force recorded at a place is the one met that long before
        (docs/control.md "Where the record was taken"); with ``map.response_smoothing``, also
        copies low-passed along the path (``dmap.response_smoothing_sigma_m`` at the speed the
        return reaches): for a shifted record with the look-ahead's lag as identified by now, for
        an inverted one with the design's lag (docs/control.md "Smoothing the record to the
        vehicle's response"). Returns (moved, {lag compensation: (smoothed, sigma, lag, whose)}).
        Some 20 ms of CPU per copy for a 25 s record: done at the hold, where a late setpoint does no harm."""
        dmap = self.files.dmap
        mp = self.mission.map
        if self.mission.return_leg.mode != "map":
            return dmap, {}
        if mp.delay_compensation:
            if self.record_delay_s is None:  # no hold at B: taken now
                self._take_record_delay()
            self.say(f"record moved back {self.record_delay_s:.3f} s along the path (the outbound estimate's delay)")
            dmap = dmap.lag_compensated(self.record_delay_s)
        dmap.build_index()
        smoothed = {}
        if mp.response_smoothing:
            leads = self.timing.leads
            # at the speed the return's reference reaches, which a short route caps below the mission's
            speed = self.reference.return_reached_speed_m_s
            by_sigma = {}  # one copy where both lags are the design's (windback's own vehicle)
            for mode, lag_s, whose in (("shift", leads.lookahead_s, "the vehicle's"),
                                       ("invert", leads.default_s, "the design vehicle's")):
                sigma = response_smoothing_sigma_m(speed, lag_s)
                if sigma > 0.0:
                    if sigma not in by_sigma:
                        by_sigma[sigma] = dmap.smoothed_along_path(sigma)
                        by_sigma[sigma].build_index()
                    smoothed[mode] = (by_sigma[sigma], sigma, lag_s, whose)
        return dmap, smoothed

    def _learning_wanted(self) -> bool:
        return self.mission.return_leg.mode == "map" and self.mission.map.return_learning

    @functools.cached_property
    def _return_start_s(self) -> float:
        return self.reference.phase_times["return"][0]

    def _learner(self) -> ReturnLearner:
        """The return's learner (method.learning), made at the hold (a few ms: the earlier trips'
        reference compared with this one's) or at the return's first tick without a hold. The
        lead and the Q filter follow from the position gains on the design's inner loop, which
        the feedback lead restores on a slower vehicle (docs/control.md)."""
        if self.learner is None:
            g = self.controller.gains
            h = learning_design(g.kp_1_s2[0], g.kd_1_s[0], DEFAULT_INNER_LOOP.horizontal)
            v = learning_design(g.kp_1_s2[2], g.kd_1_s[2], DEFAULT_INNER_LOOP.vertical)
            prior = self.prior_map.learning if self.prior_map is not None else None
            t0, t1 = self.reference.phase_times["return"]
            self.learner = ReturnLearner(prior, (h, h, v), lambda t: self.reference.sample(t0 + t).pos_ned_m,
                                         t1 - t0, TICK_S)
            f = self.learner.facts
            if self.learner.used:
                self.say(f"return learnt over {f['prior_trips']} earlier trips fed forward (weights N/E/D "
                         + "/".join(f"{w:.2f}" for w in f["weights"]) + f", up to {f['max_correction_n']:.3f} N)")
            elif prior is not None:
                self.say(f"return learning: nothing fed this trip: {f['reason']}")
        return self.learner

    def _learn(self, t: float, ref: ReferenceSample, cmd, learnt) -> None:
        """The position loop's feedback force this tick, for the learning; at the end of what it
        needs, this trip folded in, carried by map.npz from now on."""
        tr = t - self._return_start_s
        lr = self.learner
        if not lr.wants(tr):
            return
        if tr > lr.end_s:
            result = lr.finish()
            if result is not None:
                self.files.dmap.learning = result
                self.say(f"return learnt into the map: {counted(lr.facts['trips'], 'trip')} measured without a "
                         f"learnt force, {counted(lr.facts['steps'], 'learning step')}")
            return
        m = self.controller.mass_kg
        self.learner.add(tr, [m * (cmd.accel_cmd_ned_m_s2[i] - ref.acc_ned_m_s2[i]) for i in range(3)], learnt)

    def _take_record_delay(self) -> None:
        """The delay of the estimate that recorded the outbound (a few ms of CPU: taken at the
        hold, where a late setpoint does no harm, rather than at the return's first tick)."""
        obs = self.estimate.observer
        self.record_delay_s = (obs.ramp_lag_s() if obs is not None
                               else estimation.lowpass_ramp_lag_s(self.mission.estimator.force_cutoff_hz, TICK_S))

    def control(self, s: TickSample, t: float, ref: ReferenceSample, phase: str) -> None:
        vel = self.velocity(s)
        fd_est, fd_raw = self.estimate.update(s, self.height_m(s), vel)
        tau = s.tau_d_frd_nm
        tau_filt = self.estimate.torque.update(tau)
        flying = self.stage == "fly"
        fd_ff = None
        if not self.estimate.airborne:
            fd_used = None
        elif phase == "return" and flying:
            answer = self._return_force(s, t, fd_est, fd_raw, vel)
            fd_used, fd_ff = answer.subtract_ned_n, answer.fed_forward_ned_n
        else:
            fd_used = fd_est
        learnt = None
        if phase == "return" and flying and fd_used is not None and self._learning_wanted():
            learnt = self._learner().correction_at(t - self._return_start_s)
            if learnt is not None:
                fd_used = np.asarray(fd_used, dtype=float) - learnt   # a force added to the command
        cmd = self.controller.update(s.pos_ned_m, vel, ref, self.yaw_rad, fd_used)
        if self.learner is not None and flying and phase in ("return", "land"):
            self._learn(t, ref, cmd, learnt)
        self.send(cmd.q_wxyz, cmd.thrust_n, s.time_ms)
        if flying and self.estimate.airborne:
            self.timing.leads.add(cmd.q_wxyz, s.q_wxyz)
            if phase == "takeoff" and self.hover is not None and t >= self._takeoff_end_s - HOVER_WINDOW_S:
                self.hover.add(t, self.sender.applied_thrust_n, s.q_wxyz, vel)

        if phase == "outbound" and flying:
            self.files.record(t, s.pos_ned_m, vel, fd_est, tau_filt)
            obs = self.estimate.observer
            if obs is not None and obs.started:
                self._record_var += (self.estimate.mass_kg * obs.value_std_m_s2) ** 2
                self._record_var_n += 1
        elif phase == "hold":
            if self._record_var_n and not self.files.map_complete:
                # the record's own error (method.trips), in the map's meta before it is completed
                self.files.map_meta["estimate_std_n"] = [float(x) for x in
                                                         np.sqrt(self._record_var / self._record_var_n)]
            self.files.complete_map()
            if self.prior_map is not None and self.trips is None and self.files.map_complete:
                self._merge_prior()
            if (self.record_delay_s is None and self.mission.map.delay_compensation
                    and self.mission.return_leg.mode == "map"):
                self._take_record_delay()
            elif self._return_records is None and self.files.map_complete and self.mission.return_leg.mode == "map":
                self._return_records = self._prepare_return_records()   # a tick after the delay's
            elif self.learner is None and self._return_records is not None and self._learning_wanted():
                self._learner()   # a tick after the records'

        err = math.dist(s.pos_ned_m, ref.pos_ned_m)
        self.log(s, t, ref, phase, fd_est, fd_ff, tau)
        if flying:
            self.publisher.legs.add(phase, err)
        self.publish(s, t, ref, phase, err, fd_est, fd_ff, cmd.thrust_n)
        if flying:
            if not self._above_floor and s.pos_ned_m[2] <= self.mission.safety.geofence_max_ned_m[2]:
                self._above_floor = True
            check_in_flight(self.mission.safety, s.pos_ned_m, err, floor=self._above_floor and phase != "land")

    def velocity(self, s: TickSample):
        """The velocity this tick flies on: per axis group (horizontal, vertical), the vehicle's, or
        its position's derivative where the two disagree in scale, the vehicle's with its wander
        against the position removed where only that disagrees (method.velocity). The controller damps
        on it, and the estimate differentiates it (the accelerometer bias) and starts its observer
        from it. Once per tick: a second call for the same tick returns the first answer."""
        if self._velocity_tick is not None and self._velocity_tick[0] is s:
            return self._velocity_tick[1]
        vel = self._trusted_velocity(s)
        self._velocity_tick = (s, vel)
        return vel

    def _trusted_velocity(self, s: TickSample):
        self.velocity_check.add(s.time_ms, s.pos_ned_m, s.vel_ned_m_s)
        self.vertical_velocity_check.add(s.time_ms, s.pos_ned_m, s.vel_ned_m_s)
        derived = self.position_velocity.update(s.time_ms, s.pos_ned_m, s.vel_ned_m_s)
        h = self.velocity_check.agrees()
        v = self.vertical_velocity_check.agrees()
        if h and v:
            return s.vel_ned_m_s
        reported = s.vel_ned_m_s
        # a velocity wrong in scale: the position's derivative; one right in scale that wanders
        # against the position: the reported one with the wander removed (the derivative alone
        # lags by 60 ms, method.velocity)
        corrected = self.position_velocity.corrected
        hv = reported if h else (corrected if self.velocity_check.scale_agrees() else derived)
        vv = reported if v else (corrected if self.vertical_velocity_check.scale_agrees() else derived)
        return (hv[0], hv[1], vv[2])

    # -- abort ---------------------------------------------------------------------------------
    def _abort(self, exc: Abort) -> None:
        """Record the reason; if the vehicle may be flying, land it (module docstring)."""
        if not self.aborted:
            self.abort_reason = exc.reason
            self.say(f"ABORT: {exc.reason}")
        if self.t0_ms is None:
            return  # never armed: nothing to land
        if exc.land:
            if self.profile.land_set_mode is None:
                self.start_command(mavlink2.MAV_CMD_NAV_LAND, 0, 0, 0, float("nan"), float("nan"), float("nan"),
                                    float("nan"))
            else:
                self.start_command(mavlink2.MAV_CMD_DO_SET_MODE, *self.profile.land_set_mode)
        if exc.link_lost:
            self.link_lost = True
            self.warnings.append(PLOTS_SKIPPED_LINK_LOST)
            return  # the vehicle's own failsafe lands it; nothing more reaches it
        self.stage = "abort_land"
        try:
            landing.abort_landing(self)
        except KeyboardInterrupt:
            self.warnings.append("abort landing interrupted by the user")
        except Abort as again:
            self.warnings.append(f"abort landing: {again.reason}")


    # -- logging, status -----------------------------------------------------------------------
    def log(self, s: TickSample, t: float, ref: ReferenceSample, phase: str, fd_est, fd_ff, tau) -> None:
        self.files.log(runlog.FlightRow(
            t, phase, ref.pos_ned_m, s.pos_ned_m, s.vel_ned_m_s, s.q_wxyz, self.sender.applied_thrust_n,
            fd_est, fd_ff if fd_ff is not None else NO_FORCE, tau if tau is not None else NO_FORCE, s.true_fd_ned_n))

    def publish(self, s: TickSample, t: float, ref: ReferenceSample, phase: str, err: float, fd_est, fd_ff,
                 thrust_n: float) -> None:
        self.publisher.tick(s, t, ref.pos_ned_m, phase, err, fd_est, fd_ff, thrust_n, self.sender.last_thrust_norm,
                            len(self.files.dmap), self.warnings, self.abort_reason, flying=self.stage == "fly",
                            aborting=self.stage == "abort_land")

    def final_status(self):
        # "done": the landing's disarm was acknowledged (or the heartbeat said so); landing.py
        return self.publisher.final(self.aborted, self.abort_reason, self.warnings, disarmed=self.stage == "done")

    def _merge_prior(self) -> None:
        """This trip's record merged with the earlier trips' map (--map; method.trips), at the
        hold's first tick: the return flies on the merged map."""
        m = self.mission
        self.trips = self.files.merge_prior(self.prior_map, m.map.k, m.map.max_distance_m,
                                            m.vehicle.rotor_drag_1_s or 0.0, m.vehicle.mass_kg)
        # the earlier returns' learning stays with the map until this return, flown to its end, adds to it
        self.files.dmap.learning = self.prior_map.learning
        self.say(f"map: this trip merged with {self.trips['prior_samples']} samples of earlier trips: "
                 f"{self.trips['mean_trips']:.1f} trips per location on average; {self.trips['forgotten']} "
                 "locations where the flow changed start again")

    @functools.cached_property
    def _takeoff_end_s(self) -> float:
        """When the take-off (its hover at A) ends, s: read once, the reference is fixed at arming."""
        return self.reference.phase_times["takeoff"][1]

    def _velocity_facts(self) -> dict:
        """report.json's verdicts of the velocity checks: horizontal (``velocity_*``, as before the
        vertical one existed) and vertical (``vertical_velocity_*``)."""
        out = {}
        for prefix, check in (("velocity", self.velocity_check), ("vertical_velocity", self.vertical_velocity_check)):
            out[f"{prefix}_slope"] = check.slope()
            out[f"{prefix}_disagreement_m_s"] = check.disagreement()
            out[f"{prefix}_source"] = check.source()
        return out

    def _end_return(self) -> None:
        """The return has flown its last tick: how closely the vehicle's thrust direction
        followed the lag fitted for it (method.response.ResponseResidual)."""
        self.timing.end_return()
        res = self.timing.return_residual()
        if res is not None:
            w = self._weight_n
            self.say(f"return: the thrust direction followed the fitted response with R^2 {res.r2[0]:.2f}/{res.r2[1]:.2f}, "
                     f"departing by {w * res.rms[0]:.3f}/{w * res.rms[1]:.3f} N rms (N/E, at hover thrust)")

    @property
    def _weight_n(self) -> float:
        """The vehicle's weight, N: the hover thrust a tilt's share of turns into a force."""
        return self.mission.vehicle.mass_kg * estimation.GRAVITY_M_S2

    def facts(self) -> rundir.FlightFacts:
        """The figures report.json takes from the flight."""
        t = self.times
        return rundir.FlightFacts(map_samples=len(self.files.dmap),
                                  motor_time_constant_s=self.estimate.motor_time_constant_s, ticks=t.ticks,
                                  vehicle_time_s=t.vehicle_time_s, wall_time_s=t.wall_time_s,
                                  cpu_time_s=t.cpu_time_s, setpoint_resends=self.clock.kicks,
                                  accel_noise_m_s2=self.accel_noise,
                                  response_lag=dict(self.timing.as_dict(self._weight_n), **self._velocity_facts(),
                                                    lag_compensation=self.timing.leads.lag_compensation(
                                                        self.mission.map.lag_compensation)),
                                  setpoint_timing=self.files.timing.as_dict(), warnings=tuple(self.warnings),
                                  thrust_scale=self.hover.as_dict() if self.hover is not None else None,
                                  trips=self.trips, truth_frame_offset_m=self.truth_frame_offset_m,
                                  record_delay_s=self.record_delay_s, record_smoothing_m=self.record_smoothing_m,
                                  return_learning=self.learner.facts if self.learner is not None else None)
