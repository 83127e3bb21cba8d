"""Cascaded PD position control with the disturbance force subtracted, producing an attitude
quaternion and a collective thrust (what SET_ATTITUDE_TARGET carries).

Thrust vector, NED, N (the thrust acts along body -z)::

    a_cmd = a_ref + Kp (p_ref - p) + Kd (v_ref - v)
    T     = m (a_cmd - g e_z) - f_d_hat

then limited (vertical first: ``min_thrust_n <= -T_z <= max_thrust_n``; then the horizontal
part so that the tilt stays within ``max_tilt_deg`` and ``|T| <= max_thrust_n``), turned into an
attitude with the thrust along ``T / |T|`` and the held yaw, and a collective thrust ``|T|``.
``f_d_hat`` is zero for the ``pd`` mode, the live eq. (7) estimate for ``baseline``, the eq. (10)
combination for ``map``. The gains and their derivation from the vehicle's inner-loop lag are
in docs/control.md ("Position controller"); :func:`loop_margins` reproduces it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from groundstation.method.frames import quat_from_thrust_dir_yaw
from groundstation.method.reference import ReferenceSample

__all__ = [
    "ControlError",
    "TICK_S",
    "GRAVITY_M_S2",
    "DEFAULT_MOTOR_TIME_CONSTANT_S",
    "DEFAULT_KP_1_S2",
    "DEFAULT_KD_1_S",
    "DEFAULT_MAX_TILT_DEG",
    "DEFAULT_MIN_THRUST_FRACTION",
    "DEFAULT_MAX_THRUST_FRACTION",
    "DEFAULT_MAX_THRUST_TOTAL_N",
    "DEFAULT_MASS_KG",
    "DEFAULT_ACC_LEAD_S",
    "DEFAULT_VERTICAL_ACC_LEAD_S",
    "FeedbackLead",
    "InnerLoopModel",
    "DEFAULT_INNER_LOOP",
    "loop_margins",
    "ControllerGains",
    "AttitudeCommand",
    "PositionController",
]

#: Offboard control period, s (50 Hz, the paper's loop rate: "the frequency of the radio command
#: signal is 50 Hz", section IV.A). The estimators' filters and the disturbance map assume it.
TICK_S = 0.02

#: Gravity, m/s^2, along +z NED (DESIGN "Frames and units").
GRAVITY_M_S2 = 9.81

#: The paper's vehicle (Table I), used when a mission does not give its own: mass, kg, and
#: maximum total thrust, N.
DEFAULT_MASS_KG = 0.154
DEFAULT_MAX_THRUST_TOTAL_N = 4.6

#: First-order motor time constant, s, assumed when the vehicle does not report one
#: (VEH_MOT_TAU_S). The mean of RotorS's Crazyflie model (crazyflie2.xacro: 12.5 ms rising,
#: 25 ms falling), the value the simulated vehicle flies with (docs/physics.md "Motors").
DEFAULT_MOTOR_TIME_CONSTANT_S = 0.02

#: Natural frequency and damping the default gains are built from (docs/control.md):
#: horizontal omega_n 2.0 rad/s, vertical 4.0 rad/s, both critically damped.
_OMEGA_XY_RAD_S = 2.0
_OMEGA_Z_RAD_S = 4.0
_ZETA = 1.0

#: Position gains, 1/s^2 (N, E, D): omega_n^2. Horizontal 2.0 rad/s keeps a 50 deg phase margin
#: over the vehicle's thrust-direction loop (tau_tilt 0.1 s with its rate loop and motors) and
#: the half-period hold of the 50 Hz setpoints; vertical 4.0 rad/s over the motor lag alone.
DEFAULT_KP_1_S2 = (_OMEGA_XY_RAD_S ** 2, _OMEGA_XY_RAD_S ** 2, _OMEGA_Z_RAD_S ** 2)

#: Velocity gains, 1/s (N, E, D): 2 zeta omega_n with zeta = 1.
DEFAULT_KD_1_S = (2.0 * _ZETA * _OMEGA_XY_RAD_S, 2.0 * _ZETA * _OMEGA_XY_RAD_S, 2.0 * _ZETA * _OMEGA_Z_RAD_S)

#: Tilt limit of the commanded thrust direction, deg (DESIGN's mission example). Horizontal
#: authority at hover thrust: g tan(35 deg) = 6.9 m/s^2, i.e. 1.06 N for the 154 g vehicle.
DEFAULT_MAX_TILT_DEG = 35.0

#: Collective thrust limits as fractions of the vehicle's maximum total thrust: the floor
#: keeps the motors spinning so the onboard attitude loop keeps authority (PX4 MPC_THR_MIN
#: 0.12), the ceiling leaves 10 % for the mixer's differential thrust (PX4 MPC_THR_MAX 1.0
#: minus the attitude headroom PX4's mixer reserves).
DEFAULT_MIN_THRUST_FRACTION = 0.10
DEFAULT_MAX_THRUST_FRACTION = 0.90

_E_Z = np.array([0.0, 0.0, 1.0])


class ControlError(ValueError):
    """An invalid gain, limit or input; the message names it and the value."""


@dataclass(frozen=True)
class InnerLoopModel:
    """Linear model of what lies between the commanded thrust vector and the achieved force.

    Horizontal (thrust direction): the onboard tilt loop ``theta_dot = (theta_cmd - theta) /
    tau_tilt`` around a rate loop ``tau_rate tau_motor s^2 + tau_rate s + 1`` (docs/autopilot.md,
    Mueller 2018 tilt-prioritized control), so
    ``G_xy(s) = 1 / (tau_tilt s (tau_rate tau_motor s^2 + tau_rate s + 1) + 1)``.
    Vertical (collective thrust): the motors, ``G_z(s) = 1 / (tau_motor s + 1)``.
    Both behind ``delay_s`` (the half period of the 50 Hz zero-order hold, plus any transport).
    """

    motor_time_constant_s: float = DEFAULT_MOTOR_TIME_CONSTANT_S
    rate_time_constant_s: float = 0.04
    tilt_time_constant_s: float = 0.10
    delay_s: float = 0.5 * TICK_S

    def horizontal(self, s: np.ndarray) -> np.ndarray:
        rate = self.rate_time_constant_s * self.motor_time_constant_s * s * s + self.rate_time_constant_s * s + 1.0
        return np.exp(-s * self.delay_s) / (self.tilt_time_constant_s * s * rate + 1.0)

    def vertical(self, s: np.ndarray) -> np.ndarray:
        return np.exp(-s * self.delay_s) / (self.motor_time_constant_s * s + 1.0)

    @property
    def horizontal_lag_s(self) -> float:
        """Low-frequency group delay of the horizontal channel, s: ``delay + tau_tilt`` (the
        first moment of G_xy's impulse response)."""
        return self.delay_s + self.tilt_time_constant_s

    @property
    def vertical_lag_s(self) -> float:
        """Low-frequency group delay of the vertical channel, s: ``delay + tau_motor``."""
        return self.delay_s + self.motor_time_constant_s


#: The vehicle windback flies: motor 20 ms, rate loop 2 tau_motor, tilt loop 2.5 tau_rate
#: (docs/autopilot.md "Time constants"), half a tick (10 ms) for the hold of a 50 Hz setpoint.
DEFAULT_INNER_LOOP = InnerLoopModel()


#: Lead of the reference-acceleration feed-forward, s (RoundTripReference.sample's
#: ``acc_lead_s``): the horizontal inner-loop lag, so the commanded acceleration is realised
#: when the reference asks for it. Measured in the SITL (docs/control.md): the return leg's
#: error at 1 m/s in still air drops from 25 mm to 7 mm.
DEFAULT_ACC_LEAD_S = DEFAULT_INNER_LOOP.horizontal_lag_s

#: Lead of the vertical feed-forward, s: the vertical (motor) lag.
DEFAULT_VERTICAL_ACC_LEAD_S = DEFAULT_INNER_LOOP.vertical_lag_s


class FeedbackLead:
    """Lead ``(tau s + 1) / (tau0 s + 1)`` on the horizontal feedback acceleration: for a vehicle
    whose thrust direction follows its command with a first-order time constant ``tau`` slower
    than the design's ``tau0``, it cancels that pole and puts the design's back, so the position
    loop meets the lag its gains were designed for (docs/control.md "Feedback lead").

    Written as ``y = x + (tau - tau0) D`` with ``D`` the derivative of ``x`` through a first-order
    low-pass of ``tau0`` (backward Euler at the tick): a constant input passes unchanged, and the
    filter starts from its first input without a jump."""

    def __init__(self, tau_s: float, tau0_s: float, tick_s: float = TICK_S):
        if not (math.isfinite(tick_s) and tick_s > 0.0):
            raise ControlError(f"FeedbackLead(): tick_s must be > 0, got {tick_s}")
        self.tick_s = float(tick_s)
        self.retune(tau_s, tau0_s)
        self._x: tuple[float, float] | None = None
        self._d = [0.0, 0.0]

    def retune(self, tau_s: float, tau0_s: float) -> None:
        """New time constants; the filter's state is kept (its derivative is renormalised to
        the new low-pass only from the next tick on)."""
        for name, value in (("tau_s", tau_s), ("tau0_s", tau0_s)):
            if not (math.isfinite(value) and value > 0.0):
                raise ControlError(f"FeedbackLead: {name} must be > 0, got {value}")
        self.tau_s = float(tau_s)
        self.tau0_s = float(tau0_s)

    def apply(self, x: Sequence[float]) -> tuple[float, float]:
        """One tick's north and east feedback acceleration, m/s^2, led."""
        x0, x1 = float(x[0]), float(x[1])
        if self._x is None:
            self._x = (x0, x1)
        k = 1.0 / (self.tau0_s + self.tick_s)
        d = self._d
        d[0] = (self.tau0_s * d[0] + x0 - self._x[0]) * k
        d[1] = (self.tau0_s * d[1] + x1 - self._x[1]) * k
        self._x = (x0, x1)
        g = self.tau_s - self.tau0_s
        return x0 + g * d[0], x1 + g * d[1]


def loop_margins(kp_1_s2: float, kd_1_s: float, inner, omega_min_rad_s: float = 0.05,
                 omega_max_rad_s: float = 500.0) -> tuple[float, float, float]:
    """Crossover (rad/s), phase margin (deg) and peak of the complementary sensitivity of the
    open position loop ``L(s) = (Kd s + Kp) / s^2 * inner(s)`` (one axis).

    ``inner`` is a callable of the complex frequency, e.g. ``DEFAULT_INNER_LOOP.horizontal``.
    The design rule of the default gains: phase margin >= 45 deg and peak <= 1.3 (about 20 %
    step overshoot at most).
    """
    w = np.logspace(math.log10(omega_min_rad_s), math.log10(omega_max_rad_s), 20000)
    s = 1j * w
    L = (kd_1_s * s + kp_1_s2) / (s * s) * inner(s)
    below = np.nonzero(np.abs(L) < 1.0)[0]
    if len(below) == 0:
        raise ControlError("loop_margins(): no gain crossover in the frequency range")
    i = below[0]
    phase_margin_deg = 180.0 + math.degrees(float(np.unwrap(np.angle(L))[i]))
    peak = float(np.max(np.abs(L / (1.0 + L))))
    return float(w[i]), phase_margin_deg, peak


def _triple(value: Sequence[float] | float, name: str) -> tuple[float, float, float]:
    if isinstance(value, (int, float)):
        value = (value, value, value)
    v = tuple(float(x) for x in value)
    if len(v) != 3 or not all(math.isfinite(x) and x >= 0.0 for x in v):
        raise ControlError(f"ControllerGains: {name} must be 3 finite numbers >= 0 (N, E, D), got {value!r}")
    return v  # type: ignore[return-value]


@dataclass(frozen=True)
class ControllerGains:
    """Position-controller gains and limits (mission key ``controller``).

    Parameters
    ----------
    kp_1_s2 : 3 floats
        Position gains per NED axis, 1/s^2 (``kp`` in the mission).
    kd_1_s : 3 floats
        Velocity gains per NED axis, 1/s (``kd`` in the mission).
    max_tilt_deg : float
        Largest angle between the commanded thrust and straight up, deg (0 < . < 90).
    min_thrust_n, max_thrust_n : float
        Limits of the collective thrust, N (``0 < min < max``; a positive floor keeps the
        thrust direction, hence the attitude, defined).
    """

    kp_1_s2: tuple[float, float, float] = DEFAULT_KP_1_S2
    kd_1_s: tuple[float, float, float] = DEFAULT_KD_1_S
    max_tilt_deg: float = DEFAULT_MAX_TILT_DEG
    min_thrust_n: float = DEFAULT_MIN_THRUST_FRACTION * DEFAULT_MAX_THRUST_TOTAL_N
    max_thrust_n: float = DEFAULT_MAX_THRUST_FRACTION * DEFAULT_MAX_THRUST_TOTAL_N

    def __post_init__(self):
        object.__setattr__(self, "kp_1_s2", _triple(self.kp_1_s2, "kp_1_s2"))
        object.__setattr__(self, "kd_1_s", _triple(self.kd_1_s, "kd_1_s"))
        if not (0.0 < self.max_tilt_deg < 90.0):
            raise ControlError(f"ControllerGains: max_tilt_deg must be in (0, 90), got {self.max_tilt_deg}")
        if not (math.isfinite(self.min_thrust_n) and math.isfinite(self.max_thrust_n)
                and 0.0 < self.min_thrust_n < self.max_thrust_n):
            raise ControlError("ControllerGains: need 0 < min_thrust_n < max_thrust_n, got "
                               f"{self.min_thrust_n}, {self.max_thrust_n}")

    @classmethod
    def for_vehicle(cls, max_thrust_total_n: float, *, kp_1_s2=DEFAULT_KP_1_S2, kd_1_s=DEFAULT_KD_1_S,
                    max_tilt_deg: float = DEFAULT_MAX_TILT_DEG) -> "ControllerGains":
        """Gains with the thrust limits at the default fractions of ``max_thrust_total_n``."""
        if not (math.isfinite(max_thrust_total_n) and max_thrust_total_n > 0.0):
            raise ControlError(f"ControllerGains.for_vehicle(): max_thrust_total_n must be > 0, got {max_thrust_total_n}")
        return cls(kp_1_s2=kp_1_s2, kd_1_s=kd_1_s, max_tilt_deg=max_tilt_deg,
                   min_thrust_n=DEFAULT_MIN_THRUST_FRACTION * max_thrust_total_n,
                   max_thrust_n=DEFAULT_MAX_THRUST_FRACTION * max_thrust_total_n)


@dataclass(frozen=True)
class AttitudeCommand:
    """One controller output.

    q_wxyz : attitude setpoint, FRD -> NED, unit, ``w >= 0``.
    thrust_n : collective thrust, N (divide by the maximum total thrust for MAVLink's 0..1).
    thrust_dir_ned : unit vector the thrust points along (body -z of ``q_wxyz``).
    accel_cmd_ned_m_s2 : the PD + feed-forward acceleration demand before the limits, m/s^2.
    thrust_vector_ned_n : the limited thrust vector, N (``thrust_n * thrust_dir_ned``).
    tilt_limited, thrust_limited : whether the tilt or a thrust limit changed the demand.
    """

    q_wxyz: tuple[float, float, float, float]
    thrust_n: float
    thrust_dir_ned: tuple[float, float, float]
    accel_cmd_ned_m_s2: tuple[float, float, float]
    thrust_vector_ned_n: tuple[float, float, float] = field(default=(0.0, 0.0, 0.0))
    tilt_limited: bool = False
    thrust_limited: bool = False


class PositionController:
    """Cascaded PD position/velocity control with reference acceleration feed-forward and the
    disturbance force subtracted (module docstring). Stateless apart from its constants and
    the optional feedback lead (``set_feedback_lead``), so switching ``fd_ned_n`` between modes
    needs no reset.

    Parameters
    ----------
    gains : ControllerGains
    mass_kg : float
        Vehicle mass, kg (mission ``vehicle.mass_kg``).
    gravity_m_s2 : float
        Gravity along +z NED, m/s^2.
    """

    def __init__(self, gains: ControllerGains, mass_kg: float = DEFAULT_MASS_KG,
                 gravity_m_s2: float = GRAVITY_M_S2):
        if not (math.isfinite(mass_kg) and mass_kg > 0.0):
            raise ControlError(f"PositionController(): mass_kg must be > 0, got {mass_kg}")
        if not (math.isfinite(gravity_m_s2) and gravity_m_s2 > 0.0):
            raise ControlError(f"PositionController(): gravity_m_s2 must be > 0, got {gravity_m_s2}")
        self.gains = gains
        self.mass_kg = float(mass_kg)
        self.gravity_m_s2 = float(gravity_m_s2)
        self._kp = np.array(gains.kp_1_s2)
        self._kd = np.array(gains.kd_1_s)
        self._tan_tilt = math.tan(math.radians(gains.max_tilt_deg))
        self.feedback_lead: FeedbackLead | None = None

    def set_feedback_lead(self, lead: tuple[float, float] | None) -> None:
        """Lead the horizontal feedback from the vehicle's time constant to the design's,
        ``(tau, tau0)`` s (None: no lead). A lead already running is retuned, not restarted, so
        the command does not jump."""
        if lead is None:
            self.feedback_lead = None
        elif self.feedback_lead is None:
            self.feedback_lead = FeedbackLead(*lead)
        else:
            self.feedback_lead.retune(*lead)

    @property
    def hover_thrust_n(self) -> float:
        return self.mass_kg * self.gravity_m_s2

    def update(self, pos_ned_m: Sequence[float], vel_ned_m_s: Sequence[float], ref: ReferenceSample,
               yaw_rad: float, fd_ned_n: Sequence[float] | None = None) -> AttitudeCommand:
        """One 50 Hz tick.

        Parameters
        ----------
        pos_ned_m, vel_ned_m_s : vehicle position (m) and velocity (m/s), NED.
        ref : the reference at this tick (position, velocity, acceleration feed-forward).
        yaw_rad : heading to hold, rad (ZYX yaw).
        fd_ned_n : disturbance-force estimate to cancel, NED, N (``None``: zero, the ``pd`` mode).
        """
        p = np.asarray(pos_ned_m, dtype=float)
        v = np.asarray(vel_ned_m_s, dtype=float)
        if p.shape != (3,) or v.shape != (3,) or not (np.isfinite(p).all() and np.isfinite(v).all()):
            raise ControlError(f"PositionController.update(): pos/vel must be 3 finite numbers, got {p}, {v}")
        pos_fb = self._kp * (np.asarray(ref.pos_ned_m, dtype=float) - p)
        vel_fb = self._kd * (np.asarray(ref.vel_ned_m_s, dtype=float) - v)
        if self.feedback_lead is None:
            a_cmd = np.asarray(ref.acc_ned_m_s2, dtype=float) + pos_fb + vel_fb
        else:
            fb = pos_fb + vel_fb
            fb[0], fb[1] = self.feedback_lead.apply(fb)
            a_cmd = np.asarray(ref.acc_ned_m_s2, dtype=float) + fb
        T = self.mass_kg * (a_cmd - self.gravity_m_s2 * _E_Z)
        if fd_ned_n is not None:
            fd = np.asarray(fd_ned_n, dtype=float)
            if fd.shape != (3,) or not np.isfinite(fd).all():
                raise ControlError(f"PositionController.update(): fd_ned_n must be 3 finite numbers, got {fd_ned_n!r}")
            T = T - fd
        tx, ty, up = float(T[0]), float(T[1]), float(-T[2])
        g = self.gains
        thrust_limited = False
        tilt_limited = False
        # vertical first: the climb/descent demand has priority over the horizontal one
        if up < g.min_thrust_n:
            up, thrust_limited = g.min_thrust_n, True
        elif up > g.max_thrust_n:
            up, thrust_limited = g.max_thrust_n, True
        h = math.hypot(tx, ty)
        h_tilt = up * self._tan_tilt
        h_thrust = math.sqrt(max(0.0, g.max_thrust_n * g.max_thrust_n - up * up))
        if h > h_tilt or h > h_thrust:
            if h_tilt <= h_thrust:
                tilt_limited = True
                scale = h_tilt / h
            else:
                thrust_limited = True
                scale = h_thrust / h
            tx, ty = tx * scale, ty * scale
        thrust_n = math.sqrt(tx * tx + ty * ty + up * up)
        d = (tx / thrust_n, ty / thrust_n, -up / thrust_n)
        q = quat_from_thrust_dir_yaw(d, yaw_rad)
        return AttitudeCommand(
            q_wxyz=(float(q[0]), float(q[1]), float(q[2]), float(q[3])),
            thrust_n=thrust_n,
            thrust_dir_ned=d,
            accel_cmd_ned_m_s2=(float(a_cmd[0]), float(a_cmd[1]), float(a_cmd[2])),
            thrust_vector_ned_n=(tx, ty, -up),
            tilt_limited=tilt_limited,
            thrust_limited=thrust_limited,
        )
