"""The thrust scale from the hover at A (method.hover)."""

import math

import pytest

from groundstation.method.hover import ADOPT_MARGIN, HoverThrustScale, WINDOW_S

G = 9.81
LEVEL = (1.0, 0.0, 0.0, 0.0)


def hover(scale: HoverThrustScale, thrust_n: float, ticks: int = int(WINDOW_S / 0.02), q=LEVEL, vel=(0.0, 0.0, 0.0)):
    for k in range(ticks):
        scale.add(0.02 * k, thrust_n, q, vel)


def test_a_vehicle_that_needs_ten_percent_less_thrust_than_the_model_is_scaled_by_it():
    # the mission says 0.1694 kg, the vehicle is 0.154 kg: it hovers on 0.154 g of the model's newtons
    s = HoverThrustScale(0.1694, G)
    hover(s, 0.154 * G)
    assert s.finish() == pytest.approx(0.154 / 0.1694, rel=1e-9)
    assert s.adopted and s.scale == pytest.approx(0.909, abs=1e-3)


def test_a_vehicle_like_its_model_is_left_alone():
    s = HoverThrustScale(0.154, G)
    hover(s, 0.154 * G * (1.0 + 0.5 * ADOPT_MARGIN))  # a vertical flow of half the margin
    assert s.finish() == 1.0 and not s.adopted
    assert s.measured == pytest.approx(1.0 + 0.5 * ADOPT_MARGIN)
    assert "within" in s.reason


def test_the_tilt_and_a_vertical_acceleration_are_accounted_for():
    # tilted 20 deg about x: only cos(20 deg) of the thrust holds the weight
    tilt = math.radians(20.0)
    q = (math.cos(tilt / 2), math.sin(tilt / 2), 0.0, 0.0)
    s = HoverThrustScale(1.0, G)
    hover(s, 1.1 * G / math.cos(tilt), q=q)
    assert s.finish() == pytest.approx(1.1, rel=1e-9)
    # climbing slowly faster (a_down = -0.05 m/s^2): the thrust holds g + 0.05
    c = HoverThrustScale(1.0, G)
    for k in range(int(WINDOW_S / 0.02)):
        c.add(0.02 * k, 1.1 * (G + 0.05), LEVEL, (0.0, 0.0, -0.05 * 0.02 * k))
    assert c.finish() == pytest.approx(1.1, rel=1e-6)


def test_too_few_ticks_measure_nothing():
    s = HoverThrustScale(1.0, G)
    hover(s, 1.2 * G, ticks=5)
    assert s.finish() == 1.0 and s.measured is None and "5 hover ticks" in s.reason


def test_a_swinging_hover_with_lost_ticks_is_measured_by_its_momentum_balance():
    """A take-off that has not settled: the thrust swings by 30 % at 1.2 Hz, the vehicle bobs up
    and down and drifts sideways at 0.4 m/s, and one tick in five is lost on the link (the vehicle
    holds the last thrust until the next). The vehicle is 10 % lighter than the mission says, so it
    hovers on 0.909 of the model's thrust: the balance of the window finds that, where an average
    of the slow ticks' thrust would depend on which ticks were slow."""
    model_mass, true_mass, dt = 0.1694, 0.154, 0.02
    s = HoverThrustScale(model_mass, G)
    v_down, thrust = 0.0, true_mass * G
    for k in range(int(WINDOW_S / dt)):
        t = k * dt
        if k % 5 != 3:                                   # this tick arrived: a new thrust is sent
            thrust = true_mass * G * (1.0 + 0.3 * math.sin(2.0 * math.pi * 1.2 * t))
            s.add(t, thrust, LEVEL, (0.4, 0.0, v_down))
        v_down += (G - thrust / true_mass) * dt          # the vehicle's own response over the tick
    assert s.finish() == pytest.approx(true_mass / model_mass, rel=1e-9)
    assert s.adopted and s.ticks == 80


def test_a_scale_far_outside_any_plausible_vehicle_is_not_applied():
    s = HoverThrustScale(1.0, G)
    hover(s, 3.0 * G)
    assert s.finish() == 1.0 and not s.adopted and s.measured == pytest.approx(3.0)
    assert "not applied" in s.reason
