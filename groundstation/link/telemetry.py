"""Telemetry cache and the vehicle clock that paces the control loop.

``Telemetry`` keeps the latest value of every stream the flight needs, as plain floats and
tuples (decoded once, read many times). ``VehicleClock`` turns the vehicle's
LOCAL_POSITION_NED time stamps into control ticks: the loop runs on the vehicle's time, not
ours, which is what makes the same code work against a real-time vehicle, a lockstep SITL
(which advances 20 ms per setpoint and sends LOCAL_POSITION_NED last in each 20 ms bundle) and
real hardware.

Streams and units (MAVLink common.xml):

- LOCAL_POSITION_NED: x, y, z (m, NED), vx, vy, vz (m/s, NED), time_boot_ms
- ATTITUDE_QUATERNION: q1..q4 = w, x, y, z (FRD -> NED), rollspeed.. (rad/s, FRD)
- HIGHRES_IMU: xacc.. (m/s^2, FRD specific force), xgyro.. (rad/s), time_usec
- DEBUG_VECT ``TAU_D``: onboard disturbance-torque estimate, x, y, z N m FRD;
  ``TRUE_FD``: simulator truth, disturbance force N NED (SITL only); ``TRUE_POS``: simulator
  truth, position m NED in the world's frame (a firmware's physics only: docs/wire.md "Truth link")
- EXTENDED_SYS_STATE: landed_state (MAV_LANDED_STATE)

ACTUATOR_OUTPUT_STATUS is not read: the force estimate uses the commanded thrust through the motor
model (docs/control.md, "Which thrust"), so it is neither requested nor decoded.
"""

from __future__ import annotations

import collections
import math
import re
from typing import Callable

from pymavlink.dialects.v20 import all as mavlink2

from groundstation.link.session import Session

TICK_TOLERANCE_MS = 5
"""A position sample counts as the next tick once it is at least period - tolerance after the last
tick, so a real autopilot's scheduling jitter (19/21 ms) does not halve the loop rate."""

STATUSTEXT_KEEP = 20

# MAVLink ids of the streams the loop asks for, with the rate it needs (Hz of vehicle time).
STREAM_RATES_HZ = {
    mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 50.0,
    mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
    mavlink2.MAVLINK_MSG_ID_HIGHRES_IMU: 100.0,
    mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
    mavlink2.MAVLINK_MSG_ID_ATTITUDE_TARGET: 50.0,
}
"""What ``request_streams`` asks for with MAV_CMD_SET_MESSAGE_INTERVAL. DEBUG_VECT is left at the
vehicle's default (50 Hz per name in windback's SITL): one message id carries both TAU_D and
TRUE_FD, so one interval cannot name a rate per vector."""


class LinkLostError(Exception):
    """No LOCAL_POSITION_NED for longer than the link timeout (wall clock)."""

    def __init__(self, silent_s: float, timeout_s: float):
        super().__init__(f"link lost: no LOCAL_POSITION_NED for {silent_s:.2f} s (link_timeout_s {timeout_s:g})")
        self.silent_s = silent_s
        self.timeout_s = timeout_s


_REFUSED_SENDER = re.compile(r"from system (\d+) refused")
"""windback's SITL STATUSTEXT when it refuses a second system's setpoint or command."""


class VehicleDataError(Exception):
    """The vehicle sent a state no flight can be controlled on: a position, velocity, attitude or
    IMU sample that is not finite, a quaternion that is not of unit length, a value beyond any
    airframe's range. ``stream`` names the message, ``problem`` what is wrong with it."""

    def __init__(self, stream: str, problem: str):
        super().__init__(f"vehicle data invalid: {stream} {problem}")
        self.stream = stream
        self.problem = problem


MAX_POSITION_M = 1.0e5
"""Largest |position component| (m, local NED) taken as a state: 100 km from home, beyond any
multirotor mission; larger values are corrupt data (a float's 3.4e38 would only abort later, as
a geofence breach with a meaningless position)."""
MAX_SPEED_M_S = 1.0e3
"""Largest |velocity component| (m/s): three times the speed of sound."""
MAX_ACCEL_M_S2 = 1.0e3
"""Largest |specific force component| (m/s^2): six times the 16 g range of PX4's IMUs."""
MAX_RATE_RAD_S = 1.0e2
"""Largest |body rate component| (rad/s): three times the 2000 deg/s range of PX4's gyros."""
UNIT_QUATERNION_TOLERANCE = 0.1
"""How far from 1 the norm of a reported attitude quaternion may be: float32 round-off is 1e-7, an
estimator's unnormalised output a few 1e-3; a zero-length or scaled quaternion is not an attitude."""


def _bad_vector(values, limit: float) -> str | None:
    """What is wrong with a vector of finite values bounded by ``limit`` (None: nothing)."""
    for v in values:
        if not math.isfinite(v):
            return f"is not finite: {list(values)}"
    for v in values:
        if abs(v) > limit:
            return f"has a component beyond {limit:g}: {list(values)}"
    return None


REORDER_WINDOW_MS = 10_000
"""A sample older than the latest of its kind by less than this (vehicle ms) was overtaken on the
link (a radio's jitter reorders datagrams) and is dropped: it would pair a stale position,
attitude or IMU sample with newer ones. Older by more, the vehicle has rebooted and its clock
restarted: the sample is taken."""


def _older(t: int, latest: int, window: int) -> bool:
    """Whether time stamp ``t`` is behind ``latest`` by less than ``window`` (same unit)."""
    return latest >= 0 and latest - window < t < latest


class TickSample:
    """The vehicle state at one control tick (captured when its LOCAL_POSITION_NED arrived).

    ``accel_frd_m_s2`` is the mean HIGHRES_IMU specific force over the samples received since
    the previous tick (the period during which the previous tick's command was applied), or
    the latest sample if none arrived; None before any IMU data.
    """

    __slots__ = ("time_ms", "pos_ned_m", "vel_ned_m_s", "q_wxyz", "rate_frd_rad_s", "accel_frd_m_s2",
                 "imu_samples", "tau_d_frd_nm", "true_fd_ned_n", "landed_state")

    def __init__(self, time_ms, pos_ned_m, vel_ned_m_s, q_wxyz, rate_frd_rad_s, accel_frd_m_s2, imu_samples,
                 tau_d_frd_nm, true_fd_ned_n, landed_state):
        self.time_ms = time_ms
        self.pos_ned_m = pos_ned_m
        self.vel_ned_m_s = vel_ned_m_s
        self.q_wxyz = q_wxyz
        self.rate_frd_rad_s = rate_frd_rad_s
        self.accel_frd_m_s2 = accel_frd_m_s2
        self.imu_samples = imu_samples
        self.tau_d_frd_nm = tau_d_frd_nm
        self.true_fd_ned_n = true_fd_ned_n
        self.landed_state = landed_state


class Telemetry:
    """Latest values of the vehicle's streams, fed by the session's handlers."""

    def __init__(self, session: Session, clock: Callable[[], float] | None = None):
        self.session = session
        self.clock = clock or session.clock
        self.position_time_ms = -1
        self.position_count = 0
        self.position_wall_s: float | None = None
        self.pos_ned_m: tuple[float, float, float] | None = None
        self.vel_ned_m_s: tuple[float, float, float] | None = None
        self.attitude_time_ms = -1
        self.q_wxyz: tuple[float, float, float, float] | None = None
        self.rate_frd_rad_s: tuple[float, float, float] | None = None
        self.imu_time_us = -1
        self.accel_frd_m_s2: tuple[float, float, float] | None = None
        self.gyro_frd_rad_s: tuple[float, float, float] | None = None
        self._acc_sum = [0.0, 0.0, 0.0]
        self._acc_n = 0
        self.tau_d_frd_nm: tuple[float, float, float] | None = None
        self.true_fd_ned_n: tuple[float, float, float] | None = None
        self.true_pos_ned_m: tuple[float, float, float] | None = None  # TRUE_POS, not in TickSample
        self.landed_state = mavlink2.MAV_LANDED_STATE_UNDEFINED
        self.battery_voltage_v: float | None = None
        self.sys_status_count = 0  # SYS_STATUS received; its MAV_SYS_STATUS_SENSOR bitmasks below
        self.sensors_present = 0
        self.sensors_enabled = 0
        self.sensors_health = 0
        self.statustexts: collections.deque[tuple[int, str]] = collections.deque(maxlen=STATUSTEXT_KEEP)
        self.statustext_count = 0
        # tick capture (see VehicleClock)
        self.tick_after_ms = -1  # a LOCAL_POSITION_NED at or after this time is the next tick
        self.tick: TickSample | None = None
        self.ticks_merged = 0  # positions that replaced an untaken tick: the loop was too slow (real time)
        self.reordered = 0  # samples dropped because a newer one of their kind had arrived first
        self.fault: VehicleDataError | None = None  # the first invalid state sample (the flight aborts on it)
        self.rejected = 0  # invalid samples (state and DEBUG_VECT) not taken
        session.on("LOCAL_POSITION_NED", self._on_position)
        session.on("ATTITUDE_QUATERNION", self._on_attitude)
        session.on("HIGHRES_IMU", self._on_imu)
        session.on("DEBUG_VECT", self._on_debug_vect)
        session.on("EXTENDED_SYS_STATE", self._on_ext_state)
        session.on("STATUSTEXT", self._on_statustext)
        session.on("SYS_STATUS", self._on_sys_status)
        session.on("ATTITUDE_TARGET", self._on_attitude_target)
        self.on_setpoint_echo: Callable[[int, float], None] | None = None  # (time_boot_ms, thrust 0..1)

    # -- handlers ------------------------------------------------------------------------------
    def _invalid(self, stream: str, problem: str | None) -> bool:
        """Count an invalid sample (``problem`` not None) and keep the first as the fault."""
        if problem is None:
            return False
        self.rejected += 1
        if self.fault is None:
            self.fault = VehicleDataError(stream, problem)
        return True

    def _on_position(self, m) -> None:
        if self._invalid("LOCAL_POSITION_NED", _bad_vector((m.x, m.y, m.z), MAX_POSITION_M)
                         or _bad_vector((m.vx, m.vy, m.vz), MAX_SPEED_M_S)):
            return
        t = m.time_boot_ms
        if _older(t, self.position_time_ms, REORDER_WINDOW_MS):
            self.reordered += 1
            return  # overtaken on the link by a newer one
        self.position_time_ms = t
        self.pos_ned_m = (m.x, m.y, m.z)
        self.vel_ned_m_s = (m.vx, m.vy, m.vz)
        self.position_count += 1
        self.position_wall_s = self.clock()
        if t >= self.tick_after_ms:
            if self.tick is not None:
                self.ticks_merged += 1
            self.tick = self._capture(t)

    def _capture(self, t_ms: int) -> TickSample:
        n = self._acc_n
        if n:
            s = self._acc_sum
            inv = 1.0 / n
            accel = (s[0] * inv, s[1] * inv, s[2] * inv)
            s[0] = s[1] = s[2] = 0.0
            self._acc_n = 0
        else:
            accel = self.accel_frd_m_s2
        return TickSample(t_ms, self.pos_ned_m, self.vel_ned_m_s, self.q_wxyz, self.rate_frd_rad_s, accel, n,
                          self.tau_d_frd_nm, self.true_fd_ned_n, self.landed_state)

    def _on_attitude(self, m) -> None:
        q = (m.q1, m.q2, m.q3, m.q4)
        problem = _bad_vector(q, 2.0) or _bad_vector((m.rollspeed, m.pitchspeed, m.yawspeed), MAX_RATE_RAD_S)
        if problem is None:
            norm = math.sqrt(sum(c * c for c in q))
            if abs(norm - 1.0) > UNIT_QUATERNION_TOLERANCE:
                problem = f"q is not a unit quaternion (norm {norm:.4g}): {list(q)}"
        if self._invalid("ATTITUDE_QUATERNION", problem):
            return
        if _older(m.time_boot_ms, self.attitude_time_ms, REORDER_WINDOW_MS):
            self.reordered += 1
            return
        self.attitude_time_ms = m.time_boot_ms
        self.q_wxyz = (m.q1, m.q2, m.q3, m.q4)
        self.rate_frd_rad_s = (m.rollspeed, m.pitchspeed, m.yawspeed)

    def _on_imu(self, m) -> None:
        if m.time_usec == self.imu_time_us:
            return  # the same sample sent twice
        if _older(m.time_usec, self.imu_time_us, REORDER_WINDOW_MS * 1000):
            self.reordered += 1
            return
        ax, ay, az = m.xacc, m.yacc, m.zacc
        if self._invalid("HIGHRES_IMU", _bad_vector((ax, ay, az), MAX_ACCEL_M_S2)
                         or _bad_vector((m.xgyro, m.ygyro, m.zgyro), MAX_RATE_RAD_S)):
            return
        self.imu_time_us = m.time_usec
        self.accel_frd_m_s2 = (ax, ay, az)
        self.gyro_frd_rad_s = (m.xgyro, m.ygyro, m.zgyro)
        s = self._acc_sum
        s[0] += ax
        s[1] += ay
        s[2] += az
        self._acc_n += 1

    def _on_debug_vect(self, m) -> None:
        name = m.name
        if isinstance(name, bytes):
            name = name.decode("ascii", "replace")
        if name not in ("TAU_D", "TRUE_FD", "TRUE_POS"):
            return
        v = (m.x, m.y, m.z)
        if not all(math.isfinite(c) for c in v):
            self.rejected += 1  # an auxiliary estimate: the last valid one is kept, the flight goes on
            return
        if name == "TAU_D":
            self.tau_d_frd_nm = v
        elif name == "TRUE_FD":
            self.true_fd_ned_n = v
        else:
            self.true_pos_ned_m = v

    def _on_attitude_target(self, m) -> None:
        """The setpoint the vehicle is applying (its thrust, its time): handed to ``on_setpoint_echo``."""
        if self.on_setpoint_echo is not None:
            self.on_setpoint_echo(m.time_boot_ms, m.thrust)

    def _on_ext_state(self, m) -> None:
        self.landed_state = m.landed_state

    def _on_statustext(self, m) -> None:
        text = m.text
        if isinstance(text, bytes):
            text = text.decode("utf-8", "replace")
        text = text.rstrip("\x00")
        self.statustexts.append((m.severity, text))
        self.statustext_count += 1
        refused = _REFUSED_SENDER.search(text)
        if refused:   # windback's SITL refused another system's setpoint or command (docs/wire.md)
            self.session.note_commander(int(refused.group(1)), "the vehicle refused it")

    def _on_sys_status(self, m) -> None:
        self.sensors_present = m.onboard_control_sensors_present
        self.sensors_enabled = m.onboard_control_sensors_enabled
        self.sensors_health = m.onboard_control_sensors_health
        self.sys_status_count += 1
        if m.voltage_battery != 0xFFFF:
            self.battery_voltage_v = m.voltage_battery / 1000.0

    # -- helpers -------------------------------------------------------------------------------
    def sensor_failing(self, bit: int) -> bool | None:
        """Whether the vehicle reports the MAV_SYS_STATUS_SENSOR ``bit`` present and enabled but
        unhealthy (True), healthy (False), or does not report it at all (None)."""
        if not (self.sensors_present & bit) or not (self.sensors_enabled & bit):
            return None
        return not (self.sensors_health & bit)

    @property
    def landed(self) -> bool:
        return self.landed_state == mavlink2.MAV_LANDED_STATE_ON_GROUND

    def request_streams(self, rates_hz: dict[int, float] | None = None) -> list:
        """Ask the vehicle for every stream the loop needs (pending commands; check them later)."""
        rates = STREAM_RATES_HZ if rates_hz is None else rates_hz
        return [self.session.set_message_interval(msg_id, hz) for msg_id, hz in rates.items()]


class MessageRates:
    """Received message rates by type, per second of vehicle time.

    Vehicle time (not wall time) so a lockstep run at 20x reads the same rates as real time:
    the figure shows whether the requested intervals took effect.
    """

    def __init__(self, session: Session, window_s: float = 1.0):
        self.session = session
        self.window_s = window_s
        self._last_counts: dict[str, int] = {}
        self._last_t_s: float | None = None
        self.rates_hz: dict[str, float] = {}

    def update(self, vehicle_t_s: float) -> dict[str, float]:
        """Recompute once a window of vehicle time has passed; returns the current figures."""
        if self._last_t_s is None:
            self._last_t_s = vehicle_t_s
            self._last_counts = self.session.counts_by_type()
            return self.rates_hz
        dt = vehicle_t_s - self._last_t_s
        if dt >= self.window_s:
            counts = self.session.counts_by_type()
            last = self._last_counts
            self.rates_hz = {k: (v - last.get(k, 0)) / dt for k, v in counts.items()}
            self._last_counts = counts
            self._last_t_s = vehicle_t_s
        return self.rates_hz


class VehicleClock:
    """Control ticks from the vehicle's clock.

    ``wait_tick`` blocks (polling the session) until a LOCAL_POSITION_NED whose time_boot_ms
    is at least one period after the previous tick, and returns the state captured with it.
    An invalid state sample (``Telemetry.fault``) raises VehicleDataError instead of a tick.
    If no position arrives for ``kick_after_s`` of wall time after our last setpoint, ``kick``
    is called (the flight resends its last setpoint): a lockstep vehicle that lost a datagram
    would otherwise wait for us forever, and a real-time vehicle does not mind a repeated
    setpoint. After ``link_timeout_s`` without a position, LinkLostError.
    """

    def __init__(self, session: Session, telemetry: Telemetry, *, link_timeout_s: float,
                 kick: Callable[[], None] | None = None, kick_after_s: float | None = None,
                 period_ms: int, tolerance_ms: int = TICK_TOLERANCE_MS):
        self.session = session
        self.telemetry = telemetry
        self.link_timeout_s = link_timeout_s
        self.kick = kick
        self.kick_after_s = kick_after_s if kick_after_s is not None else max(0.05, link_timeout_s / 2.0)
        self.period_ms = period_ms
        self.tolerance_ms = tolerance_ms
        self.last_tick_ms: int | None = None
        self.kicks = 0
        self._last_activity_s = session.clock()

    def mark_sent(self) -> None:
        """Call after sending a setpoint: restarts the kick timer."""
        self._last_activity_s = self.session.clock()

    def wait_tick(self) -> TickSample:
        tel = self.telemetry
        session = self.session
        clock = session.clock
        tel.tick_after_ms = -1 if self.last_tick_ms is None else self.last_tick_ms + self.period_ms - self.tolerance_ms
        if tel.tick is not None and tel.tick.time_ms < tel.tick_after_ms:
            tel.tick = None
        start_s = clock()
        while tel.tick is None:
            if tel.fault is not None:
                raise tel.fault
            session.poll(0.01)
            if tel.tick is not None:
                break
            now = clock()
            last_pos = tel.position_wall_s
            silent_since = max(start_s, last_pos) if last_pos is not None else start_s
            if now - silent_since > self.link_timeout_s:
                raise LinkLostError(now - silent_since, self.link_timeout_s)
            if self.kick is not None and now - self._last_activity_s > self.kick_after_s:
                self.kicks += 1
                self._last_activity_s = now
                self.kick()
        if tel.fault is not None:
            raise tel.fault
        sample = tel.tick
        tel.tick = None
        self.last_tick_ms = sample.time_ms
        return sample
