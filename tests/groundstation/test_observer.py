"""The disturbance observer (method.observer): its gain against the eq. (7) low-pass it replaces,
its noise measurement, the fusion with the position, and the return's residual observer."""

import math

import numpy as np
import pytest

from groundstation.method.estimation import EstimationError, LowPassFilter, lowpass_alpha, lowpass_ramp_lag_s
from groundstation.method.observer import (DEFAULT_DISTURBANCE_WALK_M_S2, DisturbanceObserver, ObserverInput,
                                           ReturnObserver, accel_noise_floor)

DT = 0.02
G = np.array([0.0, 0.0, 9.80665])


def fly(observer, d_true, n, accel_noise=0.0, pos_noise=0.0, seed=1, known=None):
    """A point mass hovering (thrust cancels gravity) under the disturbance acceleration
    ``d_true(k)`` (3 floats), measured by ``observer``; returns the estimates and the truths."""
    rng = np.random.default_rng(seed)
    p, v = np.zeros(3), np.zeros(3)
    u = np.zeros(3)  # thrust + gravity: hover
    observer.start(p, v)
    est, truth = [], []
    for k in range(n):
        d = np.asarray(d_true(k), float)
        p = p + v * DT + 0.5 * (u + d) * DT * DT
        v = v + (u + d) * DT
        z = d + accel_noise * rng.standard_normal(3)
        pm = p + pos_noise * rng.standard_normal(3)
        est.append(observer.update(pm, z, u, DT, None if known is None else known(k)))
        truth.append(d)
    return np.array(est), np.array(truth)


def test_noise_floor_is_where_the_steady_gain_equals_the_low_pass():
    # K^2 / (1 - K) = q^2 / r^2 with K = alpha(4 Hz): by hand
    alpha = 1.0 - math.exp(-2.0 * math.pi * 4.0 * DT)
    r = accel_noise_floor(4.0, 0.035)
    assert r == pytest.approx(0.035 * math.sqrt(1.0 - alpha) / alpha)
    assert alpha ** 2 / (1.0 - alpha) == pytest.approx(0.035 ** 2 / r ** 2)
    assert accel_noise_floor(math.inf, 0.035) == 0.0
    with pytest.raises(EstimationError):
        accel_noise_floor(4.0, 0.0)


def test_with_a_quiet_accelerometer_and_no_position_it_is_the_low_pass():
    # no position, a noise-free accelerometer: the floor binds, the steady gain is alpha, so a
    # step settles as the first-order low-pass's 1 - (1 - alpha)^k
    obs = DisturbanceObserver(4.0, DEFAULT_DISTURBANCE_WALK_M_S2, position_noise_m=None)
    obs.start(np.zeros(3), np.zeros(3))
    for _ in range(500):
        obs.update(None, np.zeros(3), np.zeros(3), DT)
    alpha = lowpass_alpha(4.0, DT)
    # a small step (the filter is linear): a large one would itself be measured as noise
    step = 1e-3
    y = [obs.update(None, np.array([step, 0.0, 0.0]), np.zeros(3), DT)[0] / step for _ in range(10)]
    expected = [1.0 - (1.0 - alpha) ** (k + 1) for k in range(10)]
    assert np.allclose(y, expected, atol=2e-3)


def test_the_low_pass_trails_a_ramp_by_its_closed_form():
    # y_k = y_(k-1) + alpha (x_k - y_(k-1)) on x_k = r k dt settles r dt (1 - alpha) / alpha behind
    f = LowPassFilter(4.0, DT, 0.0)
    for k in range(1, 400):
        y = f.update(k * DT)
    assert k * DT - y == pytest.approx(lowpass_ramp_lag_s(4.0, DT), rel=1e-6)
    assert lowpass_ramp_lag_s(4.0, DT) == pytest.approx(DT * (1 - lowpass_alpha(4.0, DT)) / lowpass_alpha(4.0, DT))


def test_ramp_lag_with_a_quiet_accelerometer_and_no_position_is_the_low_pass_s():
    # the floor binds: the steady gain is the 4 Hz low-pass's alpha, so is the delay
    obs = DisturbanceObserver(4.0, DEFAULT_DISTURBANCE_WALK_M_S2, position_noise_m=None)
    assert obs.ramp_lag_s() == pytest.approx(lowpass_ramp_lag_s(4.0, DT), rel=0.01)


def test_ramp_lag_is_how_far_the_observer_trails_a_ramp_in_flight():
    # a vibrating accelerometer (0.56 m/s^2 per sample, the SITL's with vibration) and the 1 mm
    # position: the observer measures the noise and trails a ramp in d by the delay ramp_lag_s
    # says for the noise it measured; the position makes it faster than the accelerometer alone
    rate = 0.5  # m/s^2 per s
    obs = DisturbanceObserver()
    est, truth = fly(obs, lambda k: (rate * k * DT, 0.0, 0.0), 3000, accel_noise=0.56, pos_noise=2e-4, seed=3)
    trailing = (truth[500:, 0] - est[500:, 0]).mean() / rate
    lag = obs.ramp_lag_s()
    assert trailing == pytest.approx(lag, rel=0.1)
    accel_only = DisturbanceObserver(position_noise_m=None)
    accel_only._noise_var = obs._noise_var.copy()
    assert lowpass_ramp_lag_s(4.0, DT) < lag < accel_only.ramp_lag_s()


def test_it_measures_the_accelerometer_noise():
    obs = DisturbanceObserver(4.0, DEFAULT_DISTURBANCE_WALK_M_S2, position_noise_m=1e-3)
    fly(obs, lambda k: (0.2 * math.sin(0.5 * k * DT), 0.0, 0.0), 1500, accel_noise=0.5, pos_noise=3e-4)
    # half the squared change of white noise is its variance; 2 s of averaging: within 15 %
    assert np.allclose(obs.measured_noise_m_s2, 0.5, rtol=0.15)
    assert np.all(obs.accel_noise_m_s2 >= obs.noise_floor_m_s2)


def test_the_position_cuts_a_noisy_accelerometer_and_the_spread_matches_the_filter_s_own():
    d = np.array([0.3, -0.2, 0.1])
    fused = DisturbanceObserver(4.0, DEFAULT_DISTURBANCE_WALK_M_S2, position_noise_m=1e-3)
    est, _ = fly(fused, lambda k: d, 3000, accel_noise=0.5, pos_noise=3e-4)
    tail = est[1000:]
    # unbiased: the mean over 40 s within 0.02 m/s^2 of the truth
    assert np.allclose(tail.mean(axis=0), d, atol=0.02)
    # the 4 Hz low-pass alone would pass 0.5 * sqrt(alpha / (2 - alpha)) = 0.25 m/s^2 of it
    alpha = lowpass_alpha(4.0, DT)
    lowpass_std = 0.5 * math.sqrt(alpha / (2.0 - alpha))
    assert np.all(tail.std(axis=0) < 0.5 * lowpass_std)
    # and the spread is what the filter says it is (its covariance), within 40 %
    # (the position noise assumed, 1 mm, exceeds the 0.3 mm applied: the claim is an upper bound)
    own = math.sqrt(fused._P[0, 2, 2])
    assert np.all(tail.std(axis=0) < 1.4 * own)


def test_a_lost_sample_only_predicts():
    obs = DisturbanceObserver()
    obs.start(np.zeros(3), np.zeros(3), (0.1, 0.0, 0.0))
    before = obs.value_m_s2
    obs.update(None, None, np.zeros(3), 2 * DT)
    assert np.array_equal(obs.value_m_s2, before)
    with pytest.raises(EstimationError):
        DisturbanceObserver().update(None, None, np.zeros(3))
    with pytest.raises(EstimationError):
        DisturbanceObserver(position_noise_m=0.0)
    with pytest.raises(EstimationError):
        obs.update(None, None, (math.nan, 0.0, 0.0))


def test_a_known_disturbance_leaves_a_zero_residual():
    # the known part is the whole disturbance: the residual stays at zero, noise aside
    d = lambda k: (0.5 * math.sin(2 * math.pi * 1.5 * k * DT), 0.0, 0.2)
    obs = DisturbanceObserver()
    est, _ = fly(obs, d, 500, accel_noise=0.05, pos_noise=2e-4, known=d)
    # only noise is left: at most the 4 Hz low-pass's share (0.50) of the floor's 0.069 m/s^2;
    # a residual that lagged the 1.5 Hz sine by the low-pass's 40 ms would hold 0.13 m/s^2 rms
    assert np.all(np.sqrt((est[100:] ** 2).mean(axis=0)) < 0.5 * 0.069)


class PointMass:
    """A hovering point mass pushed by a constant disturbance acceleration ``d``: the observer's
    inputs, consistent between the position and the accelerometer."""

    def __init__(self, d):
        self.d = np.asarray(d, float)
        self.p, self.v = np.zeros(3), np.zeros(3)

    def tick(self) -> ObserverInput:
        self.p = self.p + self.v * DT + 0.5 * self.d * DT * DT
        self.v = self.v + self.d * DT
        return ObserverInput(self.p.copy(), self.d.copy(), np.zeros(3), DT)


def live_observer(body):
    obs = DisturbanceObserver()
    obs.start(body.p, body.v, body.d)
    return obs


def test_return_observer_starts_from_the_force_in_use_and_passes_the_record_ahead_at_once():
    m = 0.154
    body = PointMass((0.2, 0.0, 0.0))
    f = 0.2 * m  # the force the record (here) and the live estimate agree on
    ret = ReturnObserver(live_observer(body), m, initial_estimate_ned_n=(f, 0.0, 0.0))
    first = ret.update(body.tick(), (f, 0.0, 0.0), (f, 0.0, 0.0))
    assert np.allclose(first, (f, 0.0, 0.0))  # continues the live estimate
    # the record ahead jumps: the output follows in the same tick, by the same amount
    second = ret.update(body.tick(), (f + 0.05, 0.0, 0.0), (f, 0.0, 0.0))
    assert second[0] - first[0] == pytest.approx(0.05, abs=0.002)


def test_return_observer_is_continuous_when_coverage_ends():
    m = 0.154
    body = PointMass((0.2, 0.0, 0.0))
    f = 0.2 * m
    ret = ReturnObserver(live_observer(body), m, initial_estimate_ned_n=(f, 0.0, 0.0))
    for _ in range(20):  # a record ahead that differs from the one here
        before = ret.update(body.tick(), (f + 0.02, 0.0, 0.0), (f, 0.0, 0.0))
    assert before[0] == pytest.approx(f + 0.02, abs=1e-3)
    after = ret.update(body.tick(), None, None)
    # no jump where coverage ends: the output only takes its first step from the force in use
    # towards the measured one, no larger than the low-pass's alpha times the gap (without the
    # shift it would drop by the whole record, 0.05 N)
    assert 0.0 < before[0] - after[0] <= lowpass_alpha(4.0, DT) * 0.02 + 1e-4
    # off the record it is the live observer: back to the force the vehicle meets
    for _ in range(300):
        out = ret.update(body.tick(), None, None)
    assert out[0] == pytest.approx(f, rel=0.02)
