"""SET_ATTITUDE_TARGET validation: PX4 type_mask semantics, rejection of what cannot be flown."""

from __future__ import annotations

import math

import pytest

from sitl_vehicle.wire.setpoint import (IGNORE_ATTITUDE, IGNORE_RATES, IGNORE_THRUST, AttitudeSetpoint,
                                        QUAT_NORM_TOLERANCE, SetpointRejected, parse_set_attitude_target)

LEVEL = (1.0, 0.0, 0.0, 0.0)
ZERO = (0.0, 0.0, 0.0)


def parse(q=LEVEL, thrust=0.5, mask=IGNORE_RATES, rates=ZERO, last=None, current=LEVEL):
    return parse_set_attitude_target(list(q), thrust, mask, rates, last, current)


def test_attitude_and_thrust_without_rates():
    sp = parse(q=(0.9999, 0.0, 0.0, 0.0), thrust=0.33)
    assert sp.q_wxyz == pytest.approx((1.0, 0.0, 0.0, 0.0))     # renormalized
    assert sp.thrust_norm == 0.33 and sp.body_rate_frd_rad_s is None


def test_rates_given_per_axis_with_ignored_axes_zero():
    sp = parse(mask=4, rates=(0.1, -0.2, 5.0))                  # yaw rate ignored
    assert sp.body_rate_frd_rad_s == (0.1, -0.2, 0.0)


def test_ignored_fields_keep_the_last_valid_setpoint():
    last = AttitudeSetpoint((0.0, 1.0, 0.0, 0.0), 0.4, None)
    sp = parse(q=(math.nan,) * 4, thrust=math.nan, mask=IGNORE_ATTITUDE | IGNORE_THRUST | IGNORE_RATES, last=last)
    assert sp == last
    first = parse(mask=IGNORE_ATTITUDE | IGNORE_THRUST | IGNORE_RATES, current=(0.0, 0.0, 0.0, 1.0))
    assert first.q_wxyz == (0.0, 0.0, 0.0, 1.0) and first.thrust_norm == 0.0


def test_ignored_attitude_with_rates_is_a_rates_only_setpoint():
    sp = parse(mask=IGNORE_ATTITUDE, rates=(0.0, 0.0, 1.0))
    assert sp.q_wxyz is None and sp.body_rate_frd_rad_s == (0.0, 0.0, 1.0)


@pytest.mark.parametrize("kw, word", [
    (dict(q=(math.nan, 0, 0, 0)), "not finite"),
    (dict(q=(1.0 + 2 * QUAT_NORM_TOLERANCE, 0, 0, 0)), "|q|"),
    (dict(q=(0.0, 0.0, 0.0, 0.0)), "|q|"),
    (dict(thrust=math.inf), "not finite"),
    (dict(thrust=1.01), "outside 0..1"),
    (dict(thrust=-0.01), "outside 0..1"),
    (dict(mask=0, rates=(math.nan, 0, 0)), "body rate"),
    (dict(mask=0, rates=(100.0, 0, 0)), "2000 deg/s"),
])
def test_invalid_setpoints_are_rejected_with_a_reason(kw, word):
    with pytest.raises(SetpointRejected) as exc:
        parse(**kw)
    assert word in exc.value.reason
