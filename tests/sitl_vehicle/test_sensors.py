"""IMU and motion-capture noise models: statistics against the parameter densities, seeding."""

import math

import numpy as np
import pytest

from sitl_vehicle.params import load_params
from sitl_vehicle.physics.rotation import quat_conjugate, quat_from_euler, quat_multiply
from sitl_vehicle.physics.sensors import Imu, MocapPose

DT = 0.002


def imu_samples(imu, n, f=(0.1, -0.2, -9.81), w=(0.01, 0.02, -0.03)):
    a = np.empty((n, 3))
    g = np.empty((n, 3))
    for k in range(n):
        a[k], g[k] = imu.sample(k * DT, DT, f, w)
    return a, g


def test_noise_free_imu_passes_the_truth_through():
    p = load_params(overrides={
        "imu_accel_noise_density_m_s2_rthz": 0.0, "imu_accel_bias_random_walk_m_s3_rthz": 0.0,
        "imu_gyro_noise_density_rad_s_rthz": 0.0, "imu_gyro_bias_random_walk_rad_s2_rthz": 0.0})
    a, g = Imu(p, seed=1).sample(0.0, DT, (1.0, 2.0, -9.81), (0.1, 0.2, 0.3))
    assert a == (1.0, 2.0, -9.81) and g == (0.1, 0.2, 0.3)


def test_white_noise_std_is_density_over_sqrt_dt():
    p = load_params(overrides={"imu_accel_bias_random_walk_m_s3_rthz": 0.0,
                               "imu_gyro_bias_random_walk_rad_s2_rthz": 0.0})
    a, g = imu_samples(Imu(p, seed=3), 20_000)
    sa = 0.004 / math.sqrt(DT)          # 0.0894 m/s^2
    sg = 3.3937e-4 / math.sqrt(DT)      # 0.00759 rad/s
    assert a.std(axis=0) == pytest.approx([sa] * 3, rel=0.03)
    assert g.std(axis=0) == pytest.approx([sg] * 3, rel=0.03)
    assert a.mean(axis=0) == pytest.approx([0.1, -0.2, -9.81], abs=4 * sa / math.sqrt(20_000))


def test_bias_wanders_as_a_random_walk_of_the_given_density():
    p = load_params(overrides={"imu_accel_noise_density_m_s2_rthz": 0.0,
                               "imu_gyro_noise_density_rad_s_rthz": 0.0})
    imu = Imu(p, seed=4)
    n = 20_000
    a, g = imu_samples(imu, n, f=(0.0, 0.0, 0.0), w=(0.0, 0.0, 0.0))
    # Increments of a (nearly) pure random walk: std K sqrt(dt). Over 40 s << tau the
    # Gauss-Markov decay is negligible.
    da, dg = np.diff(a, axis=0), np.diff(g, axis=0)
    assert da.std(axis=0) == pytest.approx([0.006 * math.sqrt(DT)] * 3, rel=0.03)
    assert dg.std(axis=0) == pytest.approx([3.8785e-5 * math.sqrt(DT)] * 3, rel=0.03)
    # The bias is small over a flight: far below 1 % of g after 40 s.
    assert abs(a[-1]).max() < 0.1


def test_imu_is_seeded():
    p = load_params()
    a1, g1 = imu_samples(Imu(p, seed=9), 5000)
    a2, g2 = imu_samples(Imu(p, seed=9), 5000)
    a3, _ = imu_samples(Imu(p, seed=10), 5000)
    assert np.array_equal(a1, a2) and np.array_equal(g1, g2)
    assert not np.array_equal(a1, a3)


def test_mocap_noise_and_rate():
    p = load_params()
    m = MocapPose(p, seed=2)
    q_true = quat_from_euler(0.1, -0.2, 2.5)
    n = 10_000
    pos = np.empty((n, 3))
    ang = np.empty((n, 3))
    for k in range(n):
        pm, qm = m.sample(k * 0.005, (1.0, 2.0, -1.0), q_true)
        pos[k] = pm
        assert math.sqrt(sum(v * v for v in qm)) == pytest.approx(1.0, abs=1e-12)
        e = quat_multiply(quat_conjugate(q_true), qm)      # body-frame error rotation
        ang[k] = [2 * e[1] / e[0], 2 * e[2] / e[0], 2 * e[3] / e[0]]
    assert pos.std(axis=0) == pytest.approx([0.001] * 3, rel=0.04)
    assert pos.mean(axis=0) == pytest.approx([1.0, 2.0, -1.0], abs=1e-4)
    assert np.degrees(ang.std(axis=0)) == pytest.approx([0.1] * 3, rel=0.04)
    # 200 Hz out of 500 Hz steps: 200 samples due per second, evenly.
    m2 = MocapPose(p, seed=0)
    due = [k for k in range(500) if m2.due(k * DT)]
    assert len(due) == 200
    gaps = np.diff(due) * DT
    assert gaps.min() >= 0.004 - 1e-9 and gaps.max() <= 0.006 + 1e-9
