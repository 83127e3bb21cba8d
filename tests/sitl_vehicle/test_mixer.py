"""Mixer: hover split, torque allocation by hand, and the desaturation priorities
(roll/pitch first, then collective, yaw last)."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sitl_vehicle.autopilot.mixer import Mixer, MixerError, MotorModel
from sitl_vehicle.params import load_params

PARAMS = load_params()
MIXER = Mixer.from_params(PARAMS)
TOP = PARAMS.max_thrust_total_n / 4.0                  # 1.15 N
ARM_XY = PARAMS.arm_length_m * math.sqrt(0.5)          # |x| = |y| of each rotor, m
KM = PARAMS.yaw_moment_coeff_m


def test_hover_gives_m_g_over_4_on_each_motor():
    thrusts = MIXER.mix(PARAMS.mass_kg * 9.81, (0.0, 0.0, 0.0))
    assert thrusts == pytest.approx((0.154 * 9.81 / 4.0,) * 4, rel=1e-12)


def test_pure_roll_torque_by_hand():
    # +roll (right side down) needs more thrust on the left motors (2 RL, 3 FL, y < 0):
    # tau_x = sum(-y_i T_i) = 4 * ARM_XY * dT  ->  dT = tau_x / (4 ARM_XY)
    tau_x = 0.01
    d = tau_x / (4.0 * ARM_XY)
    t = MIXER.mix(2.0, (tau_x, 0.0, 0.0))
    assert t == pytest.approx((0.5 - d, 0.5 + d, 0.5 + d, 0.5 - d), rel=1e-9)


def test_pure_yaw_torque_by_hand():
    # +yaw (nose right) from the CCW motors 1 and 2: tau_z = k_m (T1 + T2 - T3 - T4) = 4 k_m dT
    tau_z = 0.002
    d = tau_z / (4.0 * KM)
    t = MIXER.mix(2.0, (0.0, 0.0, tau_z))
    assert t == pytest.approx((0.5 + d, 0.5 + d, 0.5 - d, 0.5 - d), rel=1e-9)


def test_unsaturated_demand_is_delivered_exactly():
    demand = (0.004, -0.003, 0.001)
    total, *tau = MIXER.wrench(MIXER.mix(2.2, demand))
    assert total == pytest.approx(2.2, rel=1e-12)
    assert tau == pytest.approx(demand, rel=1e-9)
    assert MIXER.last_rp_scale == 1.0 and MIXER.last_yaw_scale == 1.0


def test_saturated_demand_keeps_roll_pitch_and_gives_up_yaw_first():
    """Hand computation (docs/autopilot.md "Mixer"): collective 4.0 N, tau = (0.02, 0.01, 0.01).
    Roll/pitch parts per motor (-0.0604, 0.0604, 0.1813, -0.1813) N fit the 1.15 N range, but
    1.0 + 0.1813 > 1.15: the collective drops to 4 * (1.15 - 0.1813) = 3.875 N. Yaw +-0.4545 N
    per motor would push motor 2 (1.029 N) past the top: only s = (1.15 - 1.029)/0.4545 = 0.265
    of the yaw torque is applied."""
    r = 0.01 / (4.0 * ARM_XY)           # tau_y share
    c = TOP - 3.0 * r                    # motor 3 (FL) carries +2r + r
    u2 = c + r                           # motor 2 (RL): +2r - r
    s_expected = (TOP - u2) / (0.01 / (4.0 * KM))
    t = MIXER.mix(4.0, (0.02, 0.01, 0.01))
    total, tx, ty, tz = MIXER.wrench(t)
    assert all(0.0 <= ti <= TOP + 1e-12 for ti in t)
    assert (tx, ty) == pytest.approx((0.02, 0.01), rel=1e-9)          # roll/pitch delivered in full
    assert total == pytest.approx(4.0 * c, rel=1e-9)                   # collective gave way second
    assert tz == pytest.approx(0.01 * s_expected, rel=1e-9)            # yaw gave way first
    assert MIXER.last_yaw_scale == pytest.approx(s_expected, rel=1e-9)
    assert 0.2 < s_expected < 0.3


def test_roll_pitch_beyond_the_motor_range_is_scaled_keeping_its_direction():
    t = MIXER.mix(2.0, (0.2, 0.1, 0.05))     # needs a spread of 3.6 N: far beyond 1.15 N
    _, tx, ty, tz = MIXER.wrench(t)
    assert min(t) == pytest.approx(0.0, abs=1e-12) and max(t) == pytest.approx(TOP, rel=1e-12)
    assert ty / tx == pytest.approx(0.5, rel=1e-9)                     # direction kept
    assert tz == pytest.approx(0.0, abs=1e-12)                         # no room left for yaw
    assert MIXER.last_rp_scale < 1.0


def test_low_collective_is_raised_to_keep_roll_pitch():
    t = MIXER.mix(0.0, (0.005, 0.0, 0.0))
    _, tx, _, _ = MIXER.wrench(t)
    assert tx == pytest.approx(0.005, rel=1e-9)
    assert min(t) == pytest.approx(0.0, abs=1e-12)


@settings(max_examples=300, deadline=None)
@given(st.floats(-1.0, 6.0), st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(-0.05, 0.05))
def test_any_demand_stays_in_range_and_keeps_the_roll_pitch_direction(collective, tx, ty, tz):
    t = MIXER.mix(collective, (tx, ty, tz))
    assert all(0.0 <= ti <= TOP + 1e-12 for ti in t)
    _, ox, oy, oz = MIXER.wrench(t)
    # delivered roll/pitch torque is parallel to the demand and not longer
    assert abs(ox * ty - oy * tx) <= 1e-9 * max(1.0, math.hypot(tx, ty))
    assert ox * tx + oy * ty >= -1e-12
    assert math.hypot(ox, oy) <= math.hypot(tx, ty) * (1 + 1e-9) + 1e-12
    # yaw is reduced, never reversed or amplified
    assert oz * tz >= -1e-15 and abs(oz) <= abs(tz) * (1 + 1e-9) + 1e-12


def test_non_quad_x_geometry_is_refused():
    with pytest.raises(MixerError, match="mixer.py"):
        Mixer([(0.1, 0.1, 0.0), (-0.1, -0.1, 0.0), (0.1, -0.1, 0.0), (-0.2, 0.2, 0.0)], (1, 1, -1, -1), 0.005, 1.0)


def test_motor_model_follows_the_first_order_lag():
    mm = MotorModel(0.02, 0.002)
    for _ in range(10):                     # 20 ms = one time constant
        mm.update((1.0, 0.5, 0.0, 0.25))
    assert mm.thrust_n == pytest.approx(tuple(v * (1.0 - math.exp(-1.0)) for v in (1.0, 0.5, 0.0, 0.25)),
                                        rel=1e-12)
