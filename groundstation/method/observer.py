"""Disturbance observer: the live force estimate fused from the accelerometer (eq. 7) and the
position, a Kalman filter sized to the accelerometer noise the flight measures.

Eq. (7) alone reads the disturbance through the accelerometer, whose noise it passes through a
fixed 4 Hz low-pass. That is right for a quiet sensor and wrong for a vibrating one: a flying
multirotor's accelerometer carries its rotors' vibration, and PX4's SIH hover measured 1.26 m/s^2
rms, twenty times the SITL's own sensor. The position the vehicle reports has no such noise, and
a disturbance also shows in it: twice differentiated, it is the acceleration the thrust does not
explain. The observer combines the two with the weights their noise deserves (docs/control.md
"Disturbance observer").

Per NED axis, the state ``x = [p, v, d]`` (m, m/s, m/s^2; ``d`` the disturbance force over the
mass) moves over a period ``dt`` with the known acceleration ``u`` (thrust and gravity)::

    p+ = p + v dt + (u + d) dt^2 / 2,   v+ = v + (u + d) dt,   d+ = d + w,   E[w^2] = q^2 dt / TICK_S

and two measurements arrive each tick: the position ``p`` (noise ``sigma_p``) and eq. (7)'s raw
force over the mass (noise ``sigma_a``, measured in flight from the samples' tick-to-tick change).
The ``sigma_a`` used is never below the one at which the accelerometer-only filter's steady gain
equals the eq. (7) low-pass's at its cut-off: the observer is never faster than that filter.

A known part of the disturbance (``known_ned_m_s2``, the record at the vehicle on the return)
turns the state's ``d`` into the residual around it: the prediction moves with ``known + d``, and
the accelerometer is compared with ``known + d``. That is eq. (10)'s residual, read as an observer.

Pure: state in, state out, no clock. Vectors are NED.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence

import numpy as np

from groundstation.method.control import TICK_S
from groundstation.method.estimation import DEFAULT_FORCE_CUTOFF_HZ, EstimationError, lowpass_alpha

__all__ = ["DEFAULT_DISTURBANCE_WALK_M_S2", "DEFAULT_POSITION_NOISE_M", "NOISE_TIME_CONSTANT_S", "RAMP_LAG_TICKS",
           "accel_noise_floor", "DisturbanceObserver"]

#: How much the disturbance acceleration may change in one 20 ms tick (rms), m/s^2: the process
#: noise of ``d``. Measured from the simulator's true force along the jet mission's return (the
#: paper's 6 m/s jet crossed at its 1 m/s): 0.048 m/s^2 along the jet, 0.02 across and vertically
#: (docs/control.md "Disturbance observer"); 0.035 lies between. With the SITL's quiet
#: accelerometer (0.065 m/s^2 per tick) this puts the accelerometer-only steady gain at the 4 Hz
#: low-pass's: the design of eq. (7)'s filter and this one agree where both apply.
DEFAULT_DISTURBANCE_WALK_M_S2 = 0.035

#: Noise of the position the vehicle reports (LOCAL_POSITION_NED), m, per sample. Motion capture
#: of the paper's kind measures to 0.1-0.5 mm; the autopilot's estimator passes that through a
#: filter. 1 mm covers both with margin (the SITL's reported-minus-true position is 0.27 mm). A
#: vehicle localised by GPS reports a position whose error is centimetres but slow; set the mission
#: key ``estimator.position_noise_m`` for it.
DEFAULT_POSITION_NOISE_M = 1.0e-3

#: Time constant of the accelerometer-noise measurement, s: long against the 20 ms tick (the
#: estimate averages 100 samples), short against a flight's stages (vibration changes with the
#: rotor speeds of a manoeuvre).
NOISE_TIME_CONSTANT_S = 2.0

#: Ticks of the ramp ``DisturbanceObserver.ramp_lag_s`` runs: 2 s, thirteen times the slowest
#: time constant the observer's gains reach (0.155 s at 2 m/s^2 of accelerometer noise per sample);
#: the delay it gives agrees with a 20 s ramp's to 1e-4 s at every noise from the floor to that.
#: About 5-10 ms of CPU.
RAMP_LAG_TICKS = 100


def accel_noise_floor(cutoff_hz: float, walk_m_s2: float, dt_s: float = TICK_S) -> float:
    """The accelerometer noise (m/s^2 per sample) at which the accelerometer-only observer's steady
    gain equals the first-order low-pass's ``alpha`` at ``cutoff_hz``.

    The scalar random walk ``d+ = d + w`` (variance ``q^2``) observed with noise ``r^2`` has the
    steady Kalman gain ``K`` with ``K^2 / (1 - K) = q^2 / r^2``; the filter is then the low-pass
    with ``alpha = K``. So ``r = q sqrt(1 - alpha) / alpha``.
    """
    if not walk_m_s2 > 0.0:
        raise EstimationError(f"accel_noise_floor(): walk_m_s2 must be > 0, got {walk_m_s2}")
    if math.isinf(cutoff_hz):
        return 0.0
    alpha = lowpass_alpha(cutoff_hz, dt_s)
    return walk_m_s2 * math.sqrt(1.0 - alpha) / alpha


class DisturbanceObserver:
    """The three-axis observer (module docstring).

    Parameters
    ----------
    cutoff_hz : float
        The eq. (7) low-pass cut-off it never exceeds (the accelerometer-noise floor), Hz.
    walk_m_s2 : float
        Disturbance change per tick, rms, m/s^2 (:data:`DEFAULT_DISTURBANCE_WALK_M_S2`).
    position_noise_m : float or None
        Position noise per sample, m; ``None``: the position is not used (eq. 7 alone, filtered
        by the accelerometer-noise-sized gain).
    dt_s : float
        The nominal period, s (``update`` takes the real one).
    """

    def __init__(self, cutoff_hz: float = DEFAULT_FORCE_CUTOFF_HZ,
                 walk_m_s2: float = DEFAULT_DISTURBANCE_WALK_M_S2,
                 position_noise_m: float | None = DEFAULT_POSITION_NOISE_M, dt_s: float = TICK_S):
        if position_noise_m is not None and not (position_noise_m > 0.0 and math.isfinite(position_noise_m)):
            raise EstimationError(f"DisturbanceObserver(): position_noise_m must be > 0, got {position_noise_m}")
        if not (dt_s > 0.0 and math.isfinite(dt_s)):
            raise EstimationError(f"DisturbanceObserver(): dt_s must be > 0, got {dt_s}")
        self.dt_s = float(dt_s)
        self.walk_m_s2 = float(walk_m_s2)
        self.position_noise_m = position_noise_m
        self.noise_floor_m_s2 = accel_noise_floor(cutoff_hz, self.walk_m_s2, self.dt_s)
        self._noise_var = np.full(3, self.noise_floor_m_s2 ** 2)  # measured accelerometer noise, per axis
        self._z_prev: np.ndarray | None = None
        self._x: np.ndarray | None = None  # (3 axes, [p, v, d])
        self._P: np.ndarray | None = None  # (3 axes, 3, 3)

    # -- state -----------------------------------------------------------------------------------
    @property
    def started(self) -> bool:
        return self._x is not None

    @property
    def value_m_s2(self) -> np.ndarray:
        """The estimate of ``d`` (the residual around the known part, if one is given), m/s^2."""
        return np.zeros(3) if self._x is None else self._x[:, 2].copy()

    @property
    def value_std_m_s2(self) -> np.ndarray:
        """The posterior standard deviation of ``d`` per axis, m/s^2 (the walk's before a start)."""
        if self._P is None:
            return np.full(3, self.walk_m_s2)
        return np.sqrt(np.maximum(self._P[:, 2, 2], 0.0))

    @property
    def accel_noise_m_s2(self) -> np.ndarray:
        """The accelerometer noise in use per axis (measured, never below the floor), m/s^2."""
        return np.sqrt(np.maximum(self._noise_var, self.noise_floor_m_s2 ** 2))

    @property
    def measured_noise_m_s2(self) -> np.ndarray:
        """The accelerometer noise measured per axis (before the floor), m/s^2."""
        return np.sqrt(self._noise_var)

    def start(self, pos_ned_m: Sequence[float], vel_ned_m_s: Sequence[float],
              d_ned_m_s2: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        """Start (or restart) from the vehicle's position and velocity and a known ``d``. The
        position and velocity are taken as known to their measurement noise; ``d`` as known to
        one walk step (it continues an estimate the caller trusts). The noise measurement is kept."""
        self._x = np.column_stack([np.asarray(pos_ned_m, float), np.asarray(vel_ned_m_s, float),
                                   np.asarray(d_ned_m_s2, float)])
        sp = self.position_noise_m if self.position_noise_m is not None else 1.0
        P0 = np.diag([sp ** 2, (sp / self.dt_s) ** 2, self.walk_m_s2 ** 2])
        self._P = np.repeat(P0[None, :, :], 3, axis=0)

    def copy(self) -> "DisturbanceObserver":
        return copy.deepcopy(self)

    def ramp_lag_s(self, ticks: int = RAMP_LAG_TICKS) -> float:
        """The estimate's delay of a slowly changing disturbance, s: how far behind a ramp in
        ``d`` its estimate settles, with the accelerometer noise measured so far (the gains it
        flies with), fed noise-free measurements of a point mass under that ramp. A record taken
        at speed ``v`` sits ``v`` times this behind the flow along the path;
        ``DisturbanceMap.lag_compensated`` moves it back (docs/control.md "Where the record
        was taken")."""
        o = DisturbanceObserver(1.0, self.walk_m_s2, self.position_noise_m, self.dt_s)
        o.noise_floor_m_s2 = self.noise_floor_m_s2
        o._noise_var = self._noise_var.copy()
        o.measure_noise = lambda z, since_s: None  # fly the gains of the noise measured, not the ramp's
        o.start((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        dt = self.dt_s
        p = v = d = 0.0
        est = np.zeros(3)
        for k in range(1, ticks + 1):  # a ramp of 1 m/s^2 per s (the filter is linear)
            d_mid = (k - 0.5) * dt  # the ramp's mean over the period just ended
            p += v * dt + 0.5 * d_mid * dt * dt
            v += d_mid * dt
            d = k * dt
            est = o.update((p, p, p), (d, d, d), (0.0, 0.0, 0.0), dt)
        return float(max(0.0, d - est.min()))

    def shift(self, delta_ned_m_s2: Sequence[float]) -> None:
        """Add ``delta`` to the estimate of ``d`` (the known part changed by ``-delta``)."""
        if self._x is not None:
            self._x[:, 2] += np.asarray(delta_ned_m_s2, float)

    # -- one tick ----------------------------------------------------------------------------------
    def measure_noise(self, z_ned_m_s2: np.ndarray, since_s: float) -> None:
        """Update the accelerometer-noise measurement with this tick's eq. (7) sample: half the
        squared tick-to-tick change is the noise variance of a signal that changes slowly."""
        prev, self._z_prev = self._z_prev, z_ned_m_s2.copy()
        if prev is None:
            return
        a = min(1.0, since_s / NOISE_TIME_CONSTANT_S)
        self._noise_var += a * (0.5 * (z_ned_m_s2 - prev) ** 2 - self._noise_var)

    def update(self, pos_ned_m: Sequence[float] | None, z_ned_m_s2: Sequence[float] | None,
               u_ned_m_s2: Sequence[float], since_s: float | None = None,
               known_ned_m_s2: Sequence[float] | None = None) -> np.ndarray:
        """One tick -> the estimate of ``d`` (or of the residual around ``known``), m/s^2.

        pos_ned_m : the position at this tick (``None``: none new, not fused).
        z_ned_m_s2 : eq. (7)'s raw force over the mass at this tick (``None``: no IMU sample).
        u_ned_m_s2 : the acceleration the thrust and gravity gave over the period just ended.
        since_s : the period, s (default the nominal one).
        known_ned_m_s2 : the known part of ``d`` over the period (default none).
        """
        if self._x is None:
            raise EstimationError("DisturbanceObserver.update(): start() it first")
        dt = self.dt_s if since_s is None or not since_s > 0.0 else float(since_s)
        u = np.asarray(u_ned_m_s2, float)
        known = np.zeros(3) if known_ned_m_s2 is None else np.asarray(known_ned_m_s2, float)
        if not (np.isfinite(u).all() and np.isfinite(known).all()):
            raise EstimationError(f"DisturbanceObserver.update(): input not finite: u={u.tolist()} "
                                  f"known={known.tolist()}")
        # predict
        F = np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
        x, P = self._x, self._P
        acc = u + known + x[:, 2]
        x[:, 0] += x[:, 1] * dt + 0.5 * acc * dt * dt
        x[:, 1] += acc * dt
        P = F @ P @ F.T
        P[:, 2, 2] += self.walk_m_s2 ** 2 * dt / TICK_S
        # position
        if pos_ned_m is not None and self.position_noise_m is not None:
            p = np.asarray(pos_ned_m, float)
            if np.isfinite(p).all():
                P = self._fuse(x, P, 0, p, self.position_noise_m ** 2)
        # accelerometer (eq. 7)
        if z_ned_m_s2 is not None:
            z = np.asarray(z_ned_m_s2, float)
            if np.isfinite(z).all():
                self.measure_noise(z, dt)
                r = np.maximum(self._noise_var, self.noise_floor_m_s2 ** 2)
                P = self._fuse(x, P, 2, z - known, r)
        self._P = 0.5 * (P + np.transpose(P, (0, 2, 1)))
        return x[:, 2].copy()

    @staticmethod
    def _fuse(x: np.ndarray, P: np.ndarray, i: int, z: np.ndarray, r) -> np.ndarray:
        """Scalar measurement of state component ``i`` per axis, noise variance ``r``."""
        S = P[:, i, i] + r
        K = P[:, :, i] / S[:, None]  # (axes, 3)
        x += K * (z - x[:, i])[:, None]
        return P - K[:, :, None] * P[:, i, None, :]


class ObserverInput:
    """One tick's measurements for an observer: position (NED, m), eq. (7)'s raw force over the
    mass (NED, m/s^2; ``None``: no IMU sample), the thrust and gravity acceleration over the period
    just ended (NED, m/s^2) and the period (s)."""

    __slots__ = ("pos_ned_m", "z_ned_m_s2", "u_ned_m_s2", "since_s")

    def __init__(self, pos_ned_m, z_ned_m_s2, u_ned_m_s2, since_s: float | None):
        self.pos_ned_m = pos_ned_m
        self.z_ned_m_s2 = z_ned_m_s2
        self.u_ned_m_s2 = u_ned_m_s2
        self.since_s = since_s


class ReturnObserver:
    """Eq. (10) with the observer: ``f_ret = f_rec(x_ahead) + m r_hat``, where ``r_hat`` is the
    observer's estimate of the residual around the record at the vehicle's own position ``x``
    (the record there is the known part of the disturbance). Same contract as
    ``estimation.ReturnForceEstimator``: the record passes with no lag, the first output
    continues the live estimate, a map miss (no record ahead) falls back to the live observer's
    estimate, and the output stays continuous when coverage starts or ends.

    Parameters
    ----------
    observer : the live observer at the return's start, already updated with that tick's
        measurements (copied, not shared; the first update only continues the force in use).
    mass_kg : the vehicle's mass, kg (forces are N, the observer's state m/s^2).
    initial_estimate_ned_n : the force in use just before the return, N.
    """

    def __init__(self, observer: DisturbanceObserver, mass_kg: float, initial_estimate_ned_n: Sequence[float]):
        self.observer = observer.copy()
        self.mass_kg = float(mass_kg)
        self._value = np.asarray(initial_estimate_ned_n, float).copy()
        self._had_record: bool | None = None

    @property
    def value(self) -> np.ndarray:
        return self._value.copy()

    @property
    def residual_n(self) -> np.ndarray:
        """The observer's residual around the record at the vehicle, N."""
        return self.mass_kg * self.observer.value_m_s2

    def update(self, inp: ObserverInput, recorded_ahead_ned_n: Sequence[float] | None,
               recorded_here_ned_n: Sequence[float] | None) -> np.ndarray:
        """One tick -> the return estimate, NED, N."""
        m = self.mass_kg
        has_record = recorded_ahead_ned_n is not None
        ahead = np.asarray(recorded_ahead_ned_n, float) if has_record else np.zeros(3)
        here = np.asarray(recorded_here_ned_n, float) if has_record and recorded_here_ned_n is not None else np.zeros(3)
        obs = self.observer
        first = self._had_record is None
        if first or has_record != self._had_record:
            # the first tick, or coverage starts or ends: continue from the force in use
            obs.shift(self._value / m - ahead / m - obs.value_m_s2)
        if first:  # the live observer has taken this tick's measurements already
            r = obs.value_m_s2
        else:
            r = obs.update(inp.pos_ned_m, inp.z_ned_m_s2, inp.u_ned_m_s2, inp.since_s, here / m)
        self._value = ahead + m * r
        self._had_record = has_record
        return self._value.copy()
