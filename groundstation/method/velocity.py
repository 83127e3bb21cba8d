"""Whether the vehicle's reported velocity agrees with its reported position, and a velocity that does.

The position controller's damping acts on the velocity the vehicle reports (LOCAL_POSITION_NED).
With motion capture the two agree (windback's SITL, ArduPilot SITL: the position's change per
second is the mean velocity to within a few per cent). PX4 SIH's estimator reports a velocity
whose horizontal part is more than twice what its position's change shows (docs/autopilot.md
"Real autopilots"): damping on it fights motions the vehicle does not make.
:class:`VelocityCheck` measures the agreement in flight, as the least-squares slope of the
position's change over :data:`WINDOW_S` against the reported velocity's mean over the same
window (1 when they agree); :class:`PositionVelocity` is the position's derivative through a
first-order low-pass (:data:`DERIVATIVE_CUTOFF_HZ`), the velocity the controller uses instead
where the slope is outside :data:`AGREEMENT`.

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
DERIVATIVE_CUTOFF_HZ = 3.0
"""Cut-off of the position's derivative, Hz: above the position loop's 0.3 Hz, below the 10 Hz
where a millimetre of position noise becomes centimetres per second."""


class VelocityCheck:
    """The slope of the position's change against the reported velocity, horizontal axes."""

    def __init__(self):
        self._start: tuple[int, np.ndarray] | None = None
        self._vel_sum = np.zeros(2)
        self._n = 0
        self._dp: list[np.ndarray] = []
        self._vt: list[np.ndarray] = []
        self._slope: float | None = None  # recomputed when a window closes, not every tick

    def add(self, time_ms: int, pos_ned_m: Sequence[float], vel_ned_m_s: Sequence[float]) -> None:
        p = np.asarray(pos_ned_m[:2], dtype=float)
        if self._start is None:
            self._start = (time_ms, p)
            return
        self._vel_sum += np.asarray(vel_ned_m_s[:2], dtype=float)
        self._n += 1
        t0, p0 = self._start
        span_s = (time_ms - t0) / 1000.0
        if span_s >= WINDOW_S:
            self._dp.append(p - p0)
            self._vt.append(self._vel_sum / self._n * span_s)
            self._slope = self._fit()
            self._start = (time_ms, p)
            self._vel_sum = np.zeros(2)
            self._n = 0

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

    def agrees(self) -> bool:
        """True unless the slope is known and outside :data:`AGREEMENT`."""
        k = self.slope()
        return k is None or AGREEMENT[0] <= k <= AGREEMENT[1]


class PositionVelocity:
    """The position's derivative, low-passed: a velocity consistent with the position by construction."""

    def __init__(self, cutoff_hz: float = DERIVATIVE_CUTOFF_HZ):
        self.cutoff_hz = float(cutoff_hz)
        self._last: tuple[int, np.ndarray] | None = None
        self._vel: np.ndarray | None = None

    def update(self, time_ms: int, pos_ned_m: Sequence[float], vel_ned_m_s: Sequence[float]) -> np.ndarray:
        """One tick; starts from the reported velocity."""
        p = np.asarray(pos_ned_m, dtype=float)
        if self._last is None or self._vel is None:
            self._vel = np.asarray(vel_ned_m_s, dtype=float).copy()
        else:
            dt = (time_ms - self._last[0]) / 1000.0
            if dt > 0.0:
                a = 1.0 - math.exp(-2.0 * math.pi * self.cutoff_hz * dt)
                self._vel = self._vel + a * ((p - self._last[1]) / dt - self._vel)
        self._last = (time_ms, p)
        return self._vel.copy()


__all__ = ["VelocityCheck", "PositionVelocity", "AGREEMENT", "WINDOW_S"]
