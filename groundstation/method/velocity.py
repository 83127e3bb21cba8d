"""Whether the vehicle's reported velocity agrees with its reported position, and a velocity that does.

The position controller's damping acts on the velocity the vehicle reports (LOCAL_POSITION_NED).
With motion capture the two agree (windback's SITL, ArduPilot SITL: the position's change per
second is the mean velocity to within a few per cent). PX4 SIH's estimator reports a velocity
whose horizontal part is more than twice what its position's change shows (docs/autopilot.md
"Real autopilots"), and a vertical velocity that wanders against its height by 0.08 m/s rms:
damping on either fights motions the vehicle does not make (kd 8 1/s turns 0.08 m/s into 0.6 N
of false vertical thrust on the 1 kg SIH, 4 cm of height through kp 16 1/s^2).
:class:`VelocityCheck` measures the agreement in flight, as the least-squares slope of the
position's change over :data:`WINDOW_S` against the reported velocity's integral over the same
window (1 when they agree), and as the rms of their difference (a velocity that wanders against
the position at the right scale); :class:`PositionVelocity` is the position's derivative through a
first-order low-pass (:data:`DERIVATIVE_CUTOFF_HZ`), the velocity the controller uses instead
where the slope is outside :data:`AGREEMENT`, judged for the horizontal pair and the vertical axis
apart (:data:`HORIZONTAL`, :data:`VERTICAL`). Where the slope agrees but the difference is above
:data:`MAX_DISAGREEMENT_M_S` (a velocity right in scale that wanders slowly against the position:
ArduPilot's EKF3 on GNSS), the controller uses the reported velocity with that wander taken out,
:attr:`PositionVelocity.corrected`: the position's derivative below the cut-off, the reported
velocity above it (a complementary filter). The low-passed derivative alone lags the velocity by
its time constant and half a tick (60 ms at 3 Hz, measured on ArduPilot's return): at the return's
2 m/s^2 that is 0.12 m/s, which the damping turns into a push along the track (ahead in the
speed-up, behind in the slow-down) that a timely feed-forward adds to (docs/autopilot.md
"The position's derivative lags").

Pure: no I/O, no clock. NED, m and m/s; times in vehicle ms.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

WINDOW_S = 0.5
"""Window of the agreement's slope, s: long against the position's noise (1 mm / 0.5 s = 2 mm/s)."""
AGREEMENT = (0.8, 1.25)
"""Slopes inside this range count as agreement, the vehicle's velocity is used."""
MIN_WINDOWS = 6
"""Windows needed for a verdict (3 s at 0.5 s): PX4 SIH's slopes (0.4-0.7 in most flights) lie
far outside :data:`AGREEMENT` after that, and the take-off must not be flown on a wrong velocity
for longer (with 20 windows the verdict came 10 s into a 12 s take-off)."""
MIN_SPEED_RMS_M_S = 0.02
"""Below this rms of the mean velocity the vehicle has not moved enough to tell."""
MAX_DISAGREEMENT_M_S = 0.01
"""Largest rms of (the position's change per window minus the velocity's integral over it) / the
window, m/s, that counts as agreement. A velocity off by dv moves a PD-controlled vehicle by
(kd / kp) dv at rest, 1 s x dv with the default gains (kp = kd = 4): 0.01 m/s is 1 cm, a third
of the outbound tracking asked of the real autopilots. Measured over whole flights: windback's
SITL 0.001 m/s (0.004-0.005 with vibration), PX4 firmware on windback's physics (its EKF2 on
the motion-capture pose) 0.006-0.007, ArduPilot SITL 0.017-0.018, ArduPilot firmware on
windback's physics 0.021-0.032 (its EKF3 on GNSS), PX4 SIH 0.06-0.07 after 6 windows and
0.15-0.23 over a flight, whose velocity wanders against its position even where the slope is
0.9. At 0.03 (the first value) ArduPilot SITL's velocity was kept and its outbound sat 2.6 cm
off; on the position's derivative it tracks to 0.5 cm (docs/autopilot.md)."""
DERIVATIVE_CUTOFF_HZ = 3.0
"""Cut-off of the position's derivative, Hz: above the position loop's 0.3 Hz, below the 10 Hz
where a millimetre of position noise becomes centimetres per second."""


SOURCE_VEHICLE = "vehicle"
SOURCE_DERIVATIVE = "position derivative"
SOURCE_CORRECTED = "vehicle, wander removed"
"""The velocity a :class:`VelocityCheck` picks (:meth:`VelocityCheck.source`)."""


HORIZONTAL = (0, 1)
VERTICAL = (2,)
"""The axes a :class:`VelocityCheck` judges together (NED indices). The horizontal pair and the
vertical axis are judged apart: an estimator may fuse the two from different sensors (PX4's EKF2
takes its height from the barometer and GPS, its horizontal position from GPS alone)."""


class VelocityCheck:
    """The slope of the position's change against the reported velocity on ``axes`` (default
    the horizontal pair)."""

    def __init__(self, axes: Sequence[int] = HORIZONTAL):
        self.axes = tuple(int(a) for a in axes)
        if not self.axes or any(a not in (0, 1, 2) for a in self.axes):
            raise ValueError(f"VelocityCheck(): axes must be NED indices 0..2, got {axes!r}")
        self._start: tuple[int, np.ndarray] | None = None
        self._last: tuple[int, np.ndarray] | None = None  # the previous sample's time and velocity
        self._vel_int = np.zeros(len(self.axes))  # the velocity's integral over the open window (trapezoid), m
        self._dp: list[np.ndarray] = []
        self._vt: list[np.ndarray] = []
        self._span: list[float] = []
        self._slope: float | None = None  # recomputed when a window closes, not every tick
        self._disagreement: float | None = None

    def add(self, time_ms: int, pos_ned_m: Sequence[float], vel_ned_m_s: Sequence[float]) -> None:
        p = np.asarray([pos_ned_m[a] for a in self.axes], dtype=float)
        v = np.asarray([vel_ned_m_s[a] for a in self.axes], dtype=float)
        if self._start is None:
            self._start = (time_ms, p)
            self._last = (time_ms, v)
            return
        t_prev, v_prev = self._last
        self._vel_int += 0.5 * (v + v_prev) * (time_ms - t_prev) / 1000.0
        self._last = (time_ms, v)
        t0, p0 = self._start
        span_s = (time_ms - t0) / 1000.0
        if span_s >= WINDOW_S:
            self._dp.append(p - p0)
            self._vt.append(self._vel_int.copy())
            self._span.append(span_s)
            self._slope = self._fit()
            self._disagreement = self._rms_disagreement()
            self._start = (time_ms, p)
            self._vel_int = np.zeros(len(self.axes))

    def slope(self) -> float | None:
        """Least-squares slope of the position's change on the velocity's, or None (too little)."""
        return self._slope

    def _fit(self) -> float | None:
        if len(self._dp) < MIN_WINDOWS:
            return None
        dp = np.concatenate(self._dp)
        vt = np.concatenate(self._vt)
        if float(np.sqrt(np.mean(vt * vt))) < MIN_SPEED_RMS_M_S * WINDOW_S:
            return None
        return float(dp @ vt / (vt @ vt))

    def disagreement(self) -> float | None:
        """Rms of the position's change minus the velocity's integral, per window and second,
        m/s, or None (fewer than :data:`MIN_WINDOWS` windows)."""
        return self._disagreement

    def _rms_disagreement(self) -> float | None:
        if len(self._dp) < MIN_WINDOWS:
            return None
        r = (np.array(self._dp) - np.array(self._vt)) / np.array(self._span)[:, None]
        return float(np.sqrt(np.mean(r * r)))

    def agrees(self) -> bool:
        """True unless the slope is known and outside :data:`AGREEMENT`, or the disagreement is
        known and above :data:`MAX_DISAGREEMENT_M_S`."""
        d = self.disagreement()
        if d is not None and d > MAX_DISAGREEMENT_M_S:
            return False
        return self.scale_agrees()

    def scale_agrees(self) -> bool:
        """True unless the slope is known and outside :data:`AGREEMENT`: the reported velocity is
        right in scale (it may still wander against the position)."""
        k = self.slope()
        return k is None or AGREEMENT[0] <= k <= AGREEMENT[1]

    def source(self) -> str:
        """What the controller damps on, in report.json's words: ``vehicle`` (it agrees),
        ``position derivative`` (its scale is wrong), ``vehicle, wander removed`` (right in scale,
        wandering: :attr:`PositionVelocity.corrected`)."""
        if self.agrees():
            return SOURCE_VEHICLE
        return SOURCE_CORRECTED if self.scale_agrees() else SOURCE_DERIVATIVE


class PositionVelocity:
    """The position's derivative, low-passed: a velocity consistent with the position by construction
    (:meth:`update`); and the reported velocity with its wander against the position removed
    (:attr:`corrected`): the reported velocity plus the low-passed difference between the
    position's change per tick and the reported velocity's mean over that tick (trapezoid, as
    :class:`VelocityCheck` integrates it). Below the cut-off that is the position's derivative,
    above it the reported velocity, with no lag where the reported velocity is right in time."""

    def __init__(self, cutoff_hz: float = DERIVATIVE_CUTOFF_HZ):
        self.cutoff_hz = float(cutoff_hz)
        self._last: tuple[int, np.ndarray, np.ndarray] | None = None  # time, position, reported velocity
        self._vel: np.ndarray | None = None
        self._wander: np.ndarray | None = None  # low-passed position change minus velocity integral, per s
        self._reported: np.ndarray | None = None

    def update(self, time_ms: int, pos_ned_m: Sequence[float], vel_ned_m_s: Sequence[float]) -> np.ndarray:
        """One tick -> the low-passed position derivative; starts from the reported velocity."""
        p = np.asarray(pos_ned_m, dtype=float)
        v = np.asarray(vel_ned_m_s, dtype=float).copy()
        if self._last is None or self._vel is None:
            self._vel = v.copy()
            self._wander = np.zeros(3)
        else:
            dt = (time_ms - self._last[0]) / 1000.0
            if dt > 0.0:
                a = 1.0 - math.exp(-2.0 * math.pi * self.cutoff_hz * dt)
                self._vel = self._vel + a * ((p - self._last[1]) / dt - self._vel)
                mismatch = (p - self._last[1]) / dt - 0.5 * (v + self._last[2])
                self._wander = self._wander + a * (mismatch - self._wander)
        self._last = (time_ms, p, v)
        self._reported = v
        return self._vel.copy()

    @property
    def corrected(self) -> np.ndarray:
        """The last reported velocity plus its low-passed disagreement with the position, NED, m/s
        (call :meth:`update` first)."""
        if self._reported is None or self._wander is None:
            raise ValueError("PositionVelocity.corrected: update() it first")
        return self._reported + self._wander


__all__ = ["VelocityCheck", "PositionVelocity", "HORIZONTAL", "VERTICAL", "AGREEMENT", "WINDOW_S", "MIN_WINDOWS",
           "MAX_DISAGREEMENT_M_S", "SOURCE_VEHICLE", "SOURCE_DERIVATIVE", "SOURCE_CORRECTED"]
