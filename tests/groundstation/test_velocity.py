"""Velocity agreement: the slope of the position's change against the reported velocity."""

import math

import numpy as np
import pytest

from groundstation.method.velocity import (MAX_DISAGREEMENT_M_S, MIN_WINDOWS, SOURCE_CORRECTED, SOURCE_DERIVATIVE,
                                          SOURCE_VEHICLE, WINDOW_S, PositionVelocity, VelocityCheck)


def fly(check, velocity_scale, seconds=20.0, noise=0.0, seed=1):
    """A vehicle swinging east (0.3 m/s amplitude, 0.2 Hz) whose reported velocity is the true one
    times ``velocity_scale``; position with ``noise`` m of white noise."""
    rng = np.random.default_rng(seed)
    for k in range(int(seconds / 0.02)):
        t = 0.02 * k
        w = 2 * math.pi * 0.2
        e = 0.3 / w * math.sin(w * t)
        v = 0.3 * math.cos(w * t)
        check.add(20 * k, (0.0, e + rng.normal(0.0, noise), -1.0), (0.0, velocity_scale * v, 0.0))


def test_a_velocity_that_agrees_has_slope_one_and_is_kept():
    check = VelocityCheck()
    fly(check, 1.0, noise=0.001)  # motion capture's millimetre
    assert check.slope() == pytest.approx(1.0, abs=0.05) and check.agrees()


def test_a_velocity_twice_the_positions_change_is_not_used():
    # PX4 SIH's horizontal velocity reads 2.2 times its position's change (slope 0.45)
    check = VelocityCheck()
    fly(check, 2.2)
    assert check.slope() == pytest.approx(1 / 2.2, rel=0.05) and not check.agrees()


def test_no_verdict_before_enough_windows_or_motion():
    check = VelocityCheck()
    fly(check, 2.2, seconds=MIN_WINDOWS * WINDOW_S - 0.1)  # one window short of a verdict
    assert check.slope() is None and check.agrees()
    soon = VelocityCheck()
    fly(soon, 2.2, seconds=MIN_WINDOWS * WINDOW_S + 0.1)  # and a verdict as soon as there are enough
    assert soon.slope() is not None and not soon.agrees()
    still = VelocityCheck()
    for k in range(1000):
        still.add(20 * k, (0.0, 0.0, -1.0), (0.0, 0.0, 0.0))
    assert still.slope() is None


def test_the_position_derivative_follows_a_constant_velocity():
    pv = PositionVelocity()
    v = None
    for k in range(200):
        v = pv.update(20 * k, (0.5 * 0.02 * k, 0.0, -1.0), (1.0, 0.0, 0.0))  # starts from a wrong 1.0 m/s
    assert v == pytest.approx([0.5, 0.0, 0.0], abs=1e-6)


def test_a_velocity_that_wanders_against_the_position_at_the_right_scale_is_refused():
    # PX4 SIH's kind: the slope near 1 but an offset that drifts slowly (0.1 m/s, 0.07 Hz):
    # damping on it moves the vehicle by kd/kp x 0.1 m/s = 10 cm
    check = VelocityCheck()
    for k in range(1000):
        t = 0.02 * k
        w = 2 * math.pi * 0.2
        e = 0.3 / w * math.sin(w * t)
        v = 0.3 * math.cos(w * t) + 0.1 * math.sin(2 * math.pi * 0.07 * t)
        check.add(20 * k, (0.0, e, -1.0), (0.0, v, 0.0))
    assert 0.8 < check.slope() < 1.25
    assert check.disagreement() > MAX_DISAGREEMENT_M_S and not check.agrees()
    # the same motion with a velocity that agrees: the trapezoid integral matches the position's
    # change to the swing's curvature, far below the limit
    good = VelocityCheck()
    fly(good, 1.0)
    assert good.disagreement() < 0.1 * MAX_DISAGREEMENT_M_S and good.agrees()


def test_the_vertical_axis_is_judged_apart_from_the_horizontal():
    # PX4 SIH's kind: a horizontal velocity that agrees, a vertical one that wanders against the
    # height by 0.08 m/s (0.07 Hz) while the vehicle bobs 0.2 m/s at 0.2 Hz
    horizontal, vertical = VelocityCheck(), VelocityCheck((2,))
    for k in range(1000):
        t = 0.02 * k
        w = 2 * math.pi * 0.2
        p = (0.3 / w * math.sin(w * t), 0.0, -2.0 + 0.2 / w * math.sin(w * t))
        v = (0.3 * math.cos(w * t), 0.0, 0.2 * math.cos(w * t) + 0.08 * math.sin(2 * math.pi * 0.07 * t))
        horizontal.add(20 * k, p, v)
        vertical.add(20 * k, p, v)
    assert horizontal.agrees() and horizontal.disagreement() < 0.1 * MAX_DISAGREEMENT_M_S
    assert vertical.disagreement() > MAX_DISAGREEMENT_M_S and not vertical.agrees()


def test_a_check_needs_real_axes():
    with pytest.raises(ValueError, match="axes"):
        VelocityCheck((3,))
    with pytest.raises(ValueError, match="axes"):
        VelocityCheck(())


@pytest.mark.parametrize("wander_m_s, kept", [(0.004, True), (0.02, False)])
def test_a_gnss_estimators_centimetre_per_second_wander_is_refused_a_mocap_ones_is_not(wander_m_s, kept):
    """An offset drifting slowly against the position (0.07 Hz) of rms ``wander``: 0.004 m/s
    (windback's SITL with vibration, PX4's EKF2 on motion capture) is kept; 0.02 m/s (ArduPilot's
    EKF3 on GNSS) would hold a PD-controlled vehicle 2 cm off and is refused."""
    check = VelocityCheck()
    for k in range(1000):
        t = 0.02 * k
        w = 2 * math.pi * 0.2
        e = 0.3 / w * math.sin(w * t)
        v = 0.3 * math.cos(w * t) + wander_m_s * math.sqrt(2.0) * math.sin(2 * math.pi * 0.07 * t)
        check.add(20 * k, (0.0, e, -1.0), (0.0, v, 0.0))
    assert check.disagreement() == pytest.approx(wander_m_s, rel=0.3)
    assert check.agrees() is kept


def _speed_up(t):
    """ArduPilot's return, the kind of it: from rest to 2 m/s east with 2 m/s^2 (1 s from t = 2 s)."""
    if t < 2.0:
        return 0.0, 0.0
    if t < 3.0:
        return (t - 2.0) ** 2, 2.0 * (t - 2.0)
    return 1.0 + 2.0 * (t - 3.0), 2.0


def test_the_corrected_velocity_removes_the_wander_without_the_derivatives_lag():
    # ArduPilot's EKF3 on GNSS: a velocity right in time and scale that wanders against its
    # position by 0.03 m/s (0.3 Hz). The low-passed derivative agrees with the position but lags
    # 60 ms (0.12 m/s in the speed-up); the corrected velocity neither wanders nor lags.
    pv = PositionVelocity()
    worst_corrected = worst_derived = worst_reported = 0.0
    check = VelocityCheck()
    for k in range(300):
        t = 0.02 * k
        e, v = _speed_up(t)
        reported = (0.0, v + 0.03 * math.sin(2 * math.pi * 0.3 * t), 0.0)
        derived = pv.update(20 * k, (0.0, e, -1.0), reported)
        corrected = pv.corrected
        check.add(20 * k, (0.0, e, -1.0), corrected)
        if t > 1.0:  # after the filters' start
            worst_corrected = max(worst_corrected, abs(corrected[1] - v))
            worst_derived = max(worst_derived, abs(derived[1] - v))
            worst_reported = max(worst_reported, abs(reported[1] - v))
    assert worst_reported > 0.029
    assert worst_derived > 0.1  # the derivative's lag at 2 m/s^2
    assert worst_corrected < 0.01
    assert check.disagreement() < 0.2 * MAX_DISAGREEMENT_M_S


def test_the_corrected_velocity_needs_an_update_first():
    with pytest.raises(ValueError, match="update"):
        PositionVelocity().corrected


def test_the_source_names_what_the_controller_damps_on():
    kept, wrong_scale, wandering = VelocityCheck(), VelocityCheck(), VelocityCheck()
    fly(kept, 1.0)
    fly(wrong_scale, 2.2)
    for k in range(1000):
        t = 0.02 * k
        w = 2 * math.pi * 0.2
        v = 0.3 * math.cos(w * t) + 0.03 * math.sin(2 * math.pi * 0.07 * t)
        wandering.add(20 * k, (0.0, 0.3 / w * math.sin(w * t), -1.0), (0.0, v, 0.0))
    assert kept.source() == SOURCE_VEHICLE
    assert wrong_scale.source() == SOURCE_DERIVATIVE and not wrong_scale.scale_agrees()
    assert wandering.source() == SOURCE_CORRECTED and wandering.scale_agrees() and not wandering.agrees()
