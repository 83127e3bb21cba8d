"""Disturbance estimation: first-order low-pass filters, the paper's force estimate (eq. 7),
its return-leg combination with the recorded map (eq. 10), and the thrust the estimate needs.

All classes are pure state machines updated once per control tick (50 Hz in windback): state
in, state out, no clock. Vectors are ``numpy`` arrays of 3 floats; frames are in the names
(NED world, FRD body). See docs/control.md for the derivations and the chosen defaults.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

# The loop period, gravity and the motor lag are the control module's (defined once there);
# GRAVITY_M_S2 and DEFAULT_MOTOR_TIME_CONSTANT_S are also read from here by the flight.
from groundstation.method.control import DEFAULT_MOTOR_TIME_CONSTANT_S, GRAVITY_M_S2, TICK_S
from groundstation.method.frames import quat_to_rotmat

__all__ = [
    "EstimationError",
    "DEFAULT_FORCE_CUTOFF_HZ",
    "DEFAULT_TORQUE_CUTOFF_HZ",
    "DEFAULT_RESIDUAL_CUTOFF_HZ",
    "DEFAULT_BIAS_CUTOFF_HZ",
    "lowpass_alpha",
    "lowpass_ramp_lag_s",
    "LowPassFilter",
    "MotorThrustModel",
    "thrust_from_normalized",
    "collective_thrust_from_actuators",
    "AccelBiasEstimator",
    "ForceEstimator",
    "ReturnForceEstimator",
    "TorqueFilter",
]

#: Cut-off of the eq. (7) force low-pass, Hz (time constant 40 ms). The largest cut-off for which
#: the loop closed by a thrust that lags its command (motor tau_m = 20 ms) stays damped with
#: zeta >= 0.7 even when the plain commanded thrust is used (zeta = sqrt(tau_f / tau_m) / 2);
#: 6x the horizontal position loop's crossover (0.64 Hz); white accelerometer noise is passed
#: with a factor sqrt(alpha / (2 - alpha)) = 0.50 at 50 Hz (docs/control.md "Force estimate").
DEFAULT_FORCE_CUTOFF_HZ = 4.0

#: Cut-off of the low-pass on the onboard disturbance-torque estimate (TAU_D), Hz. Equal to the
#: force cut-off so that the force and torque stored in one map row have the same lag, i.e.
#: describe the same place.
DEFAULT_TORQUE_CUTOFF_HZ = 4.0

#: Cut-off of the eq. (10) residual low-pass (live estimate minus the record at the vehicle's own
#: position), Hz: the force filter's. The residual compares the live estimate with the record at
#: the place the live estimate describes, so the flow's spatial structure cancels out of it and
#: what remains is what the record cannot know: a flow that drifted, and above all the faster
#: vehicle's own drag (the record was taken at the outbound speed). That drag builds up during
#: the return's speed-up like any force the baseline follows, so the residual gets the same
#: bandwidth as the baseline's own estimate: then the map estimate is the baseline's plus the
#: record's change between the vehicle and the look-ahead point, never slower than the baseline
#: at what the record misses (docs/control.md "Return estimate").
DEFAULT_RESIDUAL_CUTOFF_HZ = DEFAULT_FORCE_CUTOFF_HZ

#: Cut-off of the accelerometer-bias estimate, Hz (time constant 1.6 s). The bias is the slow
#: difference between the accelerometer and the derivative of the vehicle's velocity estimate
#: (whose low frequencies come from motion capture, so it is unbiased). The disturbance and the
#: thrust cancel out of that difference, so the cut-off only trades noise against following the
#: bias's drift, which takes minutes (a Gauss-Markov bias with a 300 s correlation time in the
#: SITL, similar on real IMUs): 0.1 Hz follows it with margin and converges during the take-off.
DEFAULT_BIAS_CUTOFF_HZ = 0.1

_E_Z = np.array([0.0, 0.0, 1.0])


class EstimationError(ValueError):
    """An estimator got an invalid parameter or a non-finite input; the message names which."""


def _vec3(value: Sequence[float], origin: str, name: str) -> np.ndarray:
    v = np.asarray(value, dtype=float)
    if v.shape != (3,):
        raise EstimationError(f"{origin}: {name} must have 3 components, got shape {v.shape}")
    if not np.isfinite(v).all():
        raise EstimationError(f"{origin}: {name} is not finite: {v.tolist()}")
    return v


def lowpass_alpha(cutoff_hz: float, dt_s: float) -> float:
    """Gain of the discrete first-order low-pass, ``alpha = 1 - exp(-2 pi fc dt)``.

    This is the exact zero-order-hold discretisation of ``tau dy/dt = x - y`` with
    ``tau = 1 / (2 pi fc)``: if the input is constant over each period, the discrete output
    equals the continuous one at every sample time. ``cutoff_hz = inf`` gives ``alpha = 1``
    (no filtering).
    """
    if not (dt_s > 0.0 and math.isfinite(dt_s)):
        raise EstimationError(f"lowpass_alpha(): dt_s must be a positive number, got {dt_s}")
    if not cutoff_hz > 0.0:
        raise EstimationError(f"lowpass_alpha(): cutoff_hz must be > 0 (or inf), got {cutoff_hz}")
    return 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * dt_s)


def lowpass_ramp_lag_s(cutoff_hz: float, dt_s: float) -> float:
    """How far behind a ramp the first-order low-pass of :func:`lowpass_alpha` settles, s:
    ``dt (1 - alpha) / alpha`` (its steady error on a ramp of slope r is r times this)."""
    a = lowpass_alpha(cutoff_hz, dt_s)
    return dt_s * (1.0 - a) / a


class LowPassFilter:
    """First-order low-pass, exact zero-order-hold discretisation.

    ``y[k] = y[k-1] + alpha (x[k] - y[k-1])``, ``alpha = 1 - exp(-2 pi fc dt)``, time constant
    ``tau = 1 / (2 pi fc)``. From ``y = 0``, a unit step applied at ``t = 0`` gives, after the
    ``k``-th update (``t = k dt``), ``y = 1 - exp(-t / tau)`` exactly.

    Parameters
    ----------
    cutoff_hz : float
        -3 dB cut-off of the continuous prototype, Hz (``inf``: pass-through).
    dt_s : float
        Update period, s (the caller's fixed rate; ``control.TICK_S`` in the 50 Hz loop).
    initial : scalar or array, optional
        Initial state. ``None``: the first update returns its input (no start-up transient
        from zero).
    """

    __slots__ = ("cutoff_hz", "dt_s", "alpha", "_y")

    def __init__(self, cutoff_hz: float, dt_s: float, initial=None):
        self.cutoff_hz = float(cutoff_hz)
        self.dt_s = float(dt_s)
        self.alpha = lowpass_alpha(self.cutoff_hz, self.dt_s)
        self._y = None if initial is None else np.array(initial, dtype=float)

    @property
    def time_constant_s(self) -> float:
        """``1 / (2 pi fc)``, s."""
        return 1.0 / (2.0 * math.pi * self.cutoff_hz)

    @property
    def value(self):
        """Current output (a copy), or ``None`` before the first update without an initial."""
        return None if self._y is None else self._y.copy()

    @property
    def initialized(self) -> bool:
        return self._y is not None

    def reset(self, x=None) -> None:
        """Set the state to ``x`` (``None``: uninitialised, the next input is taken as is)."""
        self._y = None if x is None else np.array(x, dtype=float)

    def update(self, x):
        """Filter one sample; returns the new output (a copy)."""
        x = np.asarray(x, dtype=float)
        if self._y is None:
            self._y = x.copy()
        else:
            self._y += self.alpha * (x - self._y)
        return self._y.copy()


class MotorThrustModel:
    """Collective thrust the motors actually produce, from the thrust commanded, first order.

    A commanded thrust ``C`` held over one period ``dt`` moves the motors' thrust as
    ``T(t + dt) = T(t) + (1 - exp(-dt / tau_m)) (C - T(t))`` (exact for a first-order motor).
    Call :meth:`advance` once per tick with the command just sent; :attr:`thrust_n` is then the
    thrust at the next tick's measurement, the one eq. (7) needs with that tick's IMU sample.

    Parameters
    ----------
    time_constant_s : float
        Motor time constant tau_m, s (``0``: no lag, the command is the thrust).
    dt_s : float
        Tick period, s.
    initial_thrust_n : float
        Thrust at the start (0 on the ground, motors off).
    """

    def __init__(self, time_constant_s: float = DEFAULT_MOTOR_TIME_CONSTANT_S,
                 dt_s: float = TICK_S, initial_thrust_n: float = 0.0):
        if not (time_constant_s >= 0.0 and math.isfinite(time_constant_s)):
            raise EstimationError(f"MotorThrustModel(): time_constant_s must be >= 0, got {time_constant_s}")
        if not (dt_s > 0.0 and math.isfinite(dt_s)):
            raise EstimationError(f"MotorThrustModel(): dt_s must be > 0, got {dt_s}")
        self.time_constant_s = float(time_constant_s)
        self.dt_s = float(dt_s)
        self.alpha = 1.0 if time_constant_s == 0.0 else 1.0 - math.exp(-dt_s / time_constant_s)
        self.thrust_n = float(initial_thrust_n)

    def reset(self, thrust_n: float = 0.0) -> None:
        self.thrust_n = float(thrust_n)

    def advance(self, thrust_cmd_n: float) -> float:
        """Apply the command held over the next period; returns the thrust at its end, N."""
        if not math.isfinite(thrust_cmd_n):
            raise EstimationError(f"MotorThrustModel.advance(): thrust_cmd_n is not finite ({thrust_cmd_n})")
        self.thrust_n += self.alpha * (float(thrust_cmd_n) - self.thrust_n)
        return self.thrust_n


def thrust_from_normalized(thrust_norm: float, max_thrust_total_n: float) -> float:
    """Collective thrust in N from the normalized 0..1 thrust of SET_ATTITUDE_TARGET."""
    return float(thrust_norm) * float(max_thrust_total_n)


def collective_thrust_from_actuators(actuator_norm: Sequence[float], max_thrust_total_n: float) -> float:
    """Collective thrust in N from ACTUATOR_OUTPUT_STATUS outputs.

    Each output is taken as the motor's thrust as a fraction (0..1) of its maximum (windback's
    SITL convention; a real autopilot reports a motor command whose thrust curve must be known
    first). With ``n`` motors of equal maximum ``max_thrust_total_n / n``:
    ``thrust_n = sum(actuator_norm) * max_thrust_total_n / n``.
    """
    n = len(actuator_norm)
    if n == 0:
        raise EstimationError("collective_thrust_from_actuators(): no actuator outputs")
    return float(sum(float(a) for a in actuator_norm)) * float(max_thrust_total_n) / n


class AccelBiasEstimator:
    """Accelerometer bias (FRD, m/s^2) from the velocity estimate.

    The accelerometer reads ``a_meas = R^T (a - g e_z) + b``. The vehicle's velocity estimate
    (LOCAL_POSITION_NED, fused with motion capture) gives ``a`` without that bias at low
    frequencies, ``a_kin[k] = (v[k] - v[k-1]) / dt``. So::

        b_hat = LPF_slow(a_meas + R^T (g e_z - a_kin))

    The thrust and the disturbance cancel out of the difference: it holds on the ground, in
    wind, with any thrust error. The slow low-pass averages the noise of the differentiated
    velocity (its output noise is about ``alpha sigma_v / dt``, under 2 mm/s^2 for 3 mm/s of
    velocity noise at 0.1 Hz) and the half-tick misalignment of the two accelerations.

    Without it, a bias ``b`` enters eq. (7) as a force ``m R b`` (0.154 kg x 0.05 m/s^2 = 8 mN,
    a 12 mm offset with the default position gain), fed back by the baseline and recorded in
    the map, while the PD controller alone is unaffected.
    """

    def __init__(self, cutoff_hz: float = DEFAULT_BIAS_CUTOFF_HZ, dt_s: float = TICK_S,
                 gravity_m_s2: float = GRAVITY_M_S2):
        self._filter = LowPassFilter(cutoff_hz, dt_s, initial=np.zeros(3))
        self.dt_s = float(dt_s)
        self.gravity_m_s2 = float(gravity_m_s2)
        self._vel_prev: np.ndarray | None = None

    @property
    def bias_frd_m_s2(self) -> np.ndarray:
        """Current bias estimate, FRD, m/s^2 (zeros until the second velocity sample)."""
        return self._filter.value

    def reset(self) -> None:
        self._filter.reset(np.zeros(3))
        self._vel_prev = None

    def update(self, specific_force_frd_m_s2: np.ndarray, R_ned_frd: np.ndarray,
               vel_ned_m_s: Sequence[float], since_prev_s: float | None = None) -> np.ndarray:
        """One tick (same instant for all three inputs) -> bias estimate, FRD, m/s^2.
        ``since_prev_s``: seconds since the previous velocity (default one period; a sample
        lost on the link makes it two, and the velocity's change is over both)."""
        v = _vec3(vel_ned_m_s, "AccelBiasEstimator.update()", "vel_ned_m_s")
        prev, self._vel_prev = self._vel_prev, v
        if prev is None:
            return self._filter.value
        dt = self.dt_s if since_prev_s is None or not since_prev_s > 0.0 else float(since_prev_s)
        a_kin = (v - prev) / dt
        g_minus_a = -a_kin
        g_minus_a[2] += self.gravity_m_s2
        return self._filter.update(specific_force_frd_m_s2 + R_ned_frd.T @ g_minus_a)


class ForceEstimator:
    """The paper's eq. (7): ``f_d_hat = LPF(m R a_meas + T R e_z)``, NED, N.

    Newton in NED with the thrust ``T`` along body -z, ``m a = -T R e_z + m g e_z + f_d``, and
    the accelerometer's specific force ``a_meas = R^T (a - g e_z)`` (FRD; ``-g e_z`` at rest)
    give ``f_d = m R a_meas + T R e_z`` (the paper's ``m R alpha - c_sum 3^B`` with its z-up
    body axis ``3^B`` = our ``-e_z``). On the ground the normal force shows up as
    ``f_d = -m g e_z``.

    Parameters
    ----------
    mass_kg : float
        Vehicle mass the estimate assumes (mission ``vehicle.mass_kg``).
    cutoff_hz : float
        Low-pass cut-off, Hz (default :data:`DEFAULT_FORCE_CUTOFF_HZ`).
    dt_s : float
        Update period, s (one control tick).
    bias_cutoff_hz : float or None
        Cut-off of the accelerometer-bias estimate (:class:`AccelBiasEstimator`), used when
        :meth:`update` gets the velocity; ``None`` turns it off (the paper's estimate).

    Notes
    -----
    ``thrust_n`` must be the collective thrust at the IMU sample's time. Feed
    :attr:`MotorThrustModel.thrust_n` (the commanded thrust through the motor lag, the
    recommended source) or :func:`collective_thrust_from_actuators`. While on the ground the
    estimate reads the normal force; :meth:`reset` it (to zero) at lift-off.
    """

    def __init__(self, mass_kg: float, cutoff_hz: float = DEFAULT_FORCE_CUTOFF_HZ,
                 dt_s: float = TICK_S, initial_force_ned_n: Sequence[float] | None = (0.0, 0.0, 0.0),
                 bias_cutoff_hz: float | None = DEFAULT_BIAS_CUTOFF_HZ, gravity_m_s2: float = GRAVITY_M_S2):
        if not (mass_kg > 0.0 and math.isfinite(mass_kg)):
            raise EstimationError(f"ForceEstimator(): mass_kg must be > 0, got {mass_kg}")
        self.mass_kg = float(mass_kg)
        self._filter = LowPassFilter(cutoff_hz, dt_s, initial_force_ned_n)
        self._bias = None if bias_cutoff_hz is None else AccelBiasEstimator(bias_cutoff_hz, dt_s, gravity_m_s2)
        self._raw = np.zeros(3)
        self.R_ned_frd = np.eye(3)  # the attitude of the last update, as a rotation matrix

    @property
    def cutoff_hz(self) -> float:
        return self._filter.cutoff_hz

    @property
    def raw(self) -> np.ndarray:
        """Last unfiltered eq. (7) estimate, NED, N (a copy; zeros before the first update)."""
        return self._raw.copy()

    @property
    def value(self) -> np.ndarray:
        """Last filtered estimate, NED, N (zeros before the first update)."""
        v = self._filter.value
        return np.zeros(3) if v is None else v

    @property
    def accel_bias_frd_m_s2(self) -> np.ndarray:
        """Accelerometer-bias estimate subtracted, FRD, m/s^2 (zeros if off or not yet fed)."""
        return np.zeros(3) if self._bias is None else self._bias.bias_frd_m_s2

    def reset(self, force_ned_n: Sequence[float] | None = (0.0, 0.0, 0.0)) -> None:
        """Restart the force filter from ``force_ned_n`` (``None``: from the next raw value).
        The bias estimate is kept (it is valid on the ground and in the air alike)."""
        self._filter.reset(force_ned_n)

    def update(self, specific_force_frd_m_s2: Sequence[float], q_wxyz: Sequence[float],
               thrust_n: float, vel_ned_m_s: Sequence[float] | None = None,
               since_prev_s: float | None = None) -> np.ndarray:
        """One tick: accelerometer specific force (FRD, m/s^2, e.g. HIGHRES_IMU x/y/zacc),
        attitude ``[w, x, y, z]`` at the same instant, collective thrust (N, >= 0), and the
        velocity estimate (NED, m/s, LOCAL_POSITION_NED; ``None``: no bias correction this
        tick) -> the filtered disturbance force, NED, N."""
        a = _vec3(specific_force_frd_m_s2, "ForceEstimator.update()", "specific_force_frd_m_s2")
        if not math.isfinite(thrust_n):
            raise EstimationError(f"ForceEstimator.update(): thrust_n is not finite ({thrust_n})")
        self.R_ned_frd = R = quat_to_rotmat(q_wxyz)
        if self._bias is not None and vel_ned_m_s is not None:
            a = a - self._bias.update(a, R, vel_ned_m_s, since_prev_s)
        elif self._bias is not None:
            a = a - self._bias.bias_frd_m_s2
        self._raw = self.mass_kg * (R @ a) + float(thrust_n) * R[:, 2]
        return self._filter.update(self._raw)


class ReturnForceEstimator:
    """Return-leg force estimate, the paper's eq. (10) read as a residual filter:

        f_ret[k] = f_rec(x_ahead)[k] + LPF(f_raw[k] - f_rec(x)[k])

    The recorded force at the feed-forward's query point ``x_ahead`` (the look-ahead point;
    the vehicle's position ``x`` without look-ahead, as in the paper) passes straight through,
    with no filter lag; only the residual between the live raw eq. (7) estimate and the record
    *at the vehicle's position* ``x``, where the live estimate is measured, is low-passed. The
    flow's shape cancels out of that residual, so it carries only what the record gets wrong
    (bias, a drifted flow, the faster vehicle's own drag). Comparing the live estimate with the
    record at the look-ahead point instead would put the difference between two places into the
    residual, which then cancels part of the feed-forward at every edge of the flow.
    With ``f_raw == f_rec`` the output is ``f_rec`` at once; a step in ``f_rec`` appears in
    the output in the same tick. docs/control.md explains why this, and not the literal
    typesetting, is the sensible reading.

    Map misses (``recorded_force_ned_n=None``, beyond ``max_distance_m``) use ``f_rec = 0``,
    i.e. the estimate falls back to the plain low-passed live estimate. When coverage starts
    or ends the residual state is shifted so that the output is continuous (no double
    counting of the force, no jump); within coverage changes of the record pass through.

    Parameters
    ----------
    cutoff_hz : float
        Residual low-pass cut-off, Hz (default :data:`DEFAULT_RESIDUAL_CUTOFF_HZ`).
    dt_s : float
        Update period, s.
    initial_estimate_ned_n : 3 floats, optional
        The force estimate in use just before the return (the baseline's filtered value): the
        first output then continues from it. ``None``: the residual starts at zero (trust the
        record), or at the raw value when there is no record.
    """

    def __init__(self, cutoff_hz: float = DEFAULT_RESIDUAL_CUTOFF_HZ, dt_s: float = TICK_S,
                 initial_estimate_ned_n: Sequence[float] | None = None):
        self._filter = LowPassFilter(cutoff_hz, dt_s)
        self._initial = None if initial_estimate_ned_n is None else _vec3(
            initial_estimate_ned_n, "ReturnForceEstimator()", "initial_estimate_ned_n")
        self._had_record: bool | None = None  # None: no update yet
        self._value = np.zeros(3)

    @property
    def cutoff_hz(self) -> float:
        return self._filter.cutoff_hz

    @property
    def value(self) -> np.ndarray:
        """Last output, NED, N (a copy)."""
        return self._value.copy()

    @property
    def residual(self) -> np.ndarray:
        """Filtered residual ``LPF(f_raw - f_rec)``, NED, N (zeros before the first update)."""
        v = self._filter.value
        return np.zeros(3) if v is None else v

    def reset(self, initial_estimate_ned_n: Sequence[float] | None = None) -> None:
        """Start over, as if newly constructed with ``initial_estimate_ned_n``."""
        self.__init__(self._filter.cutoff_hz, self._filter.dt_s, initial_estimate_ned_n)

    def update(self, raw_force_ned_n: Sequence[float], recorded_force_ned_n: Sequence[float] | None,
               recorded_here_ned_n: Sequence[float] | None | str = "same") -> np.ndarray:
        """One tick -> the return estimate, NED, N.

        Parameters
        ----------
        raw_force_ned_n : the live raw eq. (7) estimate (``ForceEstimator.raw``).
        recorded_force_ned_n : the record at the feed-forward's query point (the look-ahead
            point), ``None`` if the map has none there.
        recorded_here_ned_n : the record at the vehicle's own position, where the live estimate
            is measured (``None``: none there, counts as zero; ignored when
            ``recorded_force_ned_n`` is ``None``); ``"same"`` (default): the vehicle is at the
            query point (no look-ahead).
        """
        raw = _vec3(raw_force_ned_n, "ReturnForceEstimator.update()", "raw_force_ned_n")
        has_record = recorded_force_ned_n is not None
        rec = (_vec3(recorded_force_ned_n, "ReturnForceEstimator.update()", "recorded_force_ned_n")
               if has_record else np.zeros(3))
        if isinstance(recorded_here_ned_n, str):
            if recorded_here_ned_n != "same":
                raise EstimationError(f"ReturnForceEstimator.update(): recorded_here_ned_n must be 3 numbers, "
                                      f"None or 'same', got {recorded_here_ned_n!r}")
            here = rec
        elif recorded_here_ned_n is None or not has_record:
            # no record ahead: nothing is fed forward, so the residual is the live estimate
            # itself (the plain low-pass fallback), whatever the record holds at the vehicle
            here = np.zeros(3)
        else:
            here = _vec3(recorded_here_ned_n, "ReturnForceEstimator.update()", "recorded_here_ned_n")
        if self._had_record is None:
            if self._initial is not None:
                self._filter.reset(self._initial - rec)
            elif has_record:
                self._filter.reset(np.zeros(3))
            # else: uninitialised, the first residual (= raw) is taken as is
        elif has_record != self._had_record:
            # coverage starts or ends: keep rec + residual continuous across the switch
            self._filter.reset(self._value - rec)
        residual = self._filter.update(raw - here)
        self._value = rec + residual
        self._had_record = has_record
        return self._value.copy()


class TorqueFilter:
    """Low-pass on the vehicle's onboard disturbance-torque estimate (DEBUG_VECT ``TAU_D``,
    FRD, N m), for the map. A missing sample (``None``) holds the last output.

    The torque estimate itself (the paper's eq. (8), ``J dw/dt + w x J w - tau_p``, filtered)
    runs onboard at 500 Hz, where the rate gyro and the motor torques are; the ground station
    only records it, so the map's torque column is smoothed with the same cut-off as the force
    (same lag, same place).
    """

    def __init__(self, cutoff_hz: float = DEFAULT_TORQUE_CUTOFF_HZ, dt_s: float = TICK_S):
        self._filter = LowPassFilter(cutoff_hz, dt_s)

    @property
    def value(self) -> np.ndarray:
        """Last output, FRD, N m (zeros before the first sample)."""
        v = self._filter.value
        return np.zeros(3) if v is None else v

    def reset(self, torque_frd_nm: Sequence[float] | None = None) -> None:
        self._filter.reset(torque_frd_nm)

    def update(self, tau_d_frd_nm: Sequence[float] | None) -> np.ndarray:
        """One tick with the latest TAU_D (``None`` if none arrived) -> filtered torque, FRD, N m."""
        if tau_d_frd_nm is None:
            return self.value
        return self._filter.update(_vec3(tau_d_frd_nm, "TorqueFilter.update()", "tau_d_frd_nm"))
