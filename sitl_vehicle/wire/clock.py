"""Pacing of the 500 Hz loop: real time (held to a monotonic wall clock) or lockstep.

Real time: step k (k = 0, 1, ...) takes simulated time to (k + 1) * period and is due at
``start + (k + 1) * period``, so simulated time never runs ahead of the wall clock. The loop waits (receiving input) until
the next step is due, then runs it. When it is behind it runs steps back to back to catch
up; a step that starts more than one period after its due time is *late* (counted). If the
loop falls more than ``max_lag_s`` behind (the process was stopped, the machine is
overloaded), the schedule is moved forward instead of replaying the backlog at full speed:
simulated time then lags the wall clock by the slipped amount, counted in ``slipped_steps``.

Lockstep: the clock does not pace steps at all; the server advances
LOCKSTEP_STEPS_PER_SETPOINT steps per SET_ATTITUDE_TARGET on the API link. Only the
wall-clock HEARTBEAT uses a ``WallTimer`` in that mode.
"""

from __future__ import annotations

import time
from typing import Callable

#: Steps per SET_ATTITUDE_TARGET in lockstep: 10 x 2 ms = one 20 ms (50 Hz) control period.
LOCKSTEP_STEPS_PER_SETPOINT = 10

#: Backlog beyond which the real-time schedule slips forward instead of catching up (s).
MAX_LAG_S = 0.25


class RealTimePacer:
    """Holds a fixed-period loop to ``now()`` (seconds, monotonic).

    Parameters
    ----------
    period_s : step period (s), 0.002 for 500 Hz.
    now : monotonic clock, injectable for tests.
    max_lag_s : backlog (s) beyond which the schedule slips instead of catching up.
    """

    def __init__(self, period_s: float, now: Callable[[], float] = time.monotonic,
                 max_lag_s: float = MAX_LAG_S) -> None:
        self.period_s = float(period_s)
        self.now = now
        self.max_lag_s = float(max_lag_s)
        self.start_s = now()
        self.steps = 0
        self.late_steps = 0
        self.slipped_steps = 0
        self.max_late_s = 0.0

    def due_s(self) -> float:
        """Wall time (``now`` scale) at which the next step is due."""
        return self.start_s + (self.steps + self.slipped_steps + 1) * self.period_s

    def wait_s(self, t_now: float | None = None) -> float:
        """Seconds until the next step is due (<= 0: run it now)."""
        return self.due_s() - (self.now() if t_now is None else t_now)

    def begin_step(self, t_now: float | None = None) -> None:
        """Account for the step about to run (call when ``wait_s() <= 0``)."""
        t = self.now() if t_now is None else t_now
        lateness = t - self.due_s()
        if lateness > self.max_lag_s:
            skip = int(lateness / self.period_s)
            self.slipped_steps += skip
            lateness -= skip * self.period_s
        if lateness > self.period_s:
            self.late_steps += 1
        if lateness > self.max_late_s:
            self.max_late_s = lateness
        self.steps += 1


class WallTimer:
    """A periodic wall-clock deadline (HEARTBEAT): ``due()`` is true once per period."""

    def __init__(self, period_s: float, now: Callable[[], float] = time.monotonic) -> None:
        self.period_s = float(period_s)
        self.now = now
        self.next_s = now()

    def set_period(self, period_s: float) -> None:
        self.period_s = float(period_s)
        self.next_s = min(self.next_s, self.now() + max(self.period_s, 0.0))

    def wait_s(self) -> float:
        if self.period_s <= 0:
            return 1.0
        return self.next_s - self.now()

    def due(self) -> bool:
        if self.period_s <= 0:
            return False
        t = self.now()
        if t < self.next_s:
            return False
        self.next_s += self.period_s
        if self.next_s <= t:
            self.next_s = t + self.period_s
        return True
