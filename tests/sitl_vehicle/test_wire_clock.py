"""Real-time pacing against a scripted clock: due times, late steps, slips; the wall timer."""

from __future__ import annotations

import pytest

from sitl_vehicle.wire.clock import RealTimePacer, WallTimer


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_steps_on_time_are_not_late():
    clk = FakeClock()
    p = RealTimePacer(0.002, clk)
    for k in range(10):
        clk.t = 100.0 + (k + 1) * 0.002 + 0.0001    # 0.1 ms after each due time
        assert p.wait_s() <= 0
        p.begin_step()
    assert p.steps == 10 and p.late_steps == 0
    assert p.wait_s() == pytest.approx(0.002 - 0.0001)


def test_a_stall_makes_back_to_back_steps_and_counts_the_late_ones():
    clk = FakeClock()
    p = RealTimePacer(0.002, clk)
    clk.t = 100.0 + 0.0101                           # 10.1 ms stall: steps 0..4 are due
    n = 0
    while p.wait_s() <= 0:
        p.begin_step()
        n += 1
    assert n == 5
    # step k due at 2(k + 1) ms, started at 10.1 ms: lateness > 2 ms for k = 0..3
    assert p.late_steps == 4
    assert p.max_late_s == pytest.approx(0.0081)


def test_a_long_stall_slips_the_schedule_instead_of_replaying_it():
    clk = FakeClock()
    p = RealTimePacer(0.002, clk, max_lag_s=0.25)
    clk.t = 101.0                                    # 1 s stall
    n = 0
    while p.wait_s() <= 0:
        p.begin_step()
        n += 1
    assert n <= 130                                  # at most the lag bound's worth, not 500
    assert p.slipped_steps >= 370


def test_wall_timer_fires_once_per_period():
    clk = FakeClock()
    t = WallTimer(1.0, clk)
    assert t.due() and not t.due()
    clk.t += 0.999
    assert not t.due()
    clk.t += 0.002
    assert t.due()
    t.set_period(0.0)
    clk.t += 5
    assert not t.due()
