"""Onboard state estimate: the gains of the position/velocity/accelerometer-bias filter, and a
constant accelerometer bias learnt without a steady velocity error (alone and in the Simulator)."""

import math
import statistics

import numpy as np
import pytest

from sitl_vehicle.autopilot.estimator import OnboardEstimator, translation_gains
from sitl_vehicle.autopilot.gains import OnboardGains
from sitl_vehicle.params import load_params
from sitl_vehicle.physics.rotation import quat_from_euler, rotate_ned_to_frd
from sitl_vehicle.physics.wind import load_world
from sitl_vehicle.simulator import Simulator

from offboard import altitude_hold_thrust, arm_in_offboard

PARAMS = load_params()
GAINS = OnboardGains.from_motor_time_constant(PARAMS.motor_time_constant_s)
W_A = GAINS.att_est_bandwidth_rad_s
W_V = GAINS.vel_est_bandwidth_rad_s                    # 2 pi 2 Hz
ZETA = OnboardEstimator.ZETA                           # 0.7
W_B = OnboardEstimator.ACCEL_BIAS_POLE_RATIO * W_V     # 2 pi 0.25 Hz
DT = Simulator.DT_S                                    # 0.002 s IMU
T_M = 1.0 / PARAMS.mocap_rate_hz                       # 0.005 s mocap
G = PARAMS.gravity_m_s2
BIAS = 0.1                                             # m/s^2, injected on body x
VEL_BOUND_M_S = 0.5e-3


def _error_matrix(l_p, l_v, l_b, t):
    """(I - L H) F: error of (p, v, b) over one mocap interval, b the bias in NED acceleration."""
    f = np.array([[1.0, t, -0.5 * t * t], [0.0, 1.0, -t], [0.0, 0.0, 1.0]])
    lh = np.array([[l_p, 0.0, 0.0], [l_v, 0.0, 0.0], [-l_b, 0.0, 0.0]])
    return (np.eye(3) - lh) @ f


def test_gains_place_the_discrete_error_poles_at_exp_s_t():
    gains = translation_gains(W_V, ZETA, W_B, T_M)
    poles = np.sort_complex(np.linalg.eigvals(_error_matrix(*gains, T_M)))
    wd = W_V * math.sqrt(1.0 - ZETA * ZETA)
    want = np.sort_complex(np.exp(np.array([complex(-ZETA * W_V, -wd), complex(-ZETA * W_V, wd),
                                            complex(-W_B, 0.0)]) * T_M))
    assert poles == pytest.approx(want, abs=1e-12)
    est = OnboardEstimator((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), DT, T_M, W_A, W_V, G)
    assert est.translation_gains == gains


def test_gains_tend_to_the_continuous_pole_placement_for_a_fast_mocap():
    # s^3 + k1 s^2 + k2 s + k3 = (s + w_b)(s^2 + 2 zeta w_v s + w_v^2), l_i -> k_i T as T -> 0
    t = 1e-5
    l_p, l_v, l_b = translation_gains(W_V, ZETA, W_B, t)
    assert l_p / t == pytest.approx(2.0 * ZETA * W_V + W_B, rel=1e-3)
    assert l_v / t == pytest.approx(W_V ** 2 + 2.0 * ZETA * W_V * W_B, rel=1e-3)
    assert l_b / t == pytest.approx(W_B * W_V ** 2, rel=1e-3)


@pytest.mark.parametrize("bad", [dict(zeta=1.0), dict(w_b=0.0), dict(t=0.0), dict(w_v=-1.0)])
def test_gains_refuse_meaningless_arguments(bad):
    args = dict(w_v=W_V, zeta=ZETA, w_b=W_B, t=T_M) | bad
    with pytest.raises(ValueError, match="translation_gains"):
        translation_gains(args["w_v"], args["zeta"], args["w_b"], args["t"])


def _at_rest(q_wxyz, seconds, yaw_rate_rad_s=0.0, est=None):
    """Noise-free IMU and mocap of a vehicle at rest at the origin (optionally spinning about
    NED down), the accelerometer reading BIAS too on body x; mocap on the Simulator's schedule
    (2.5 IMU steps per sample). Returns the estimator and the largest |v_hat| over the last
    second."""
    if est is None:
        est = OnboardEstimator((0.0, 0.0, 0.0), q_wxyz, DT, T_M, W_A, W_V, G)
    f = rotate_ned_to_frd(q_wxyz, (0.0, 0.0, -G))      # specific force at rest (yaw leaves it)
    accel = (f[0] + BIAS, f[1], f[2])
    phase, worst, n = 0.0, 0.0, int(round(seconds / DT))
    q = q_wxyz
    for k in range(1, n + 1):
        if yaw_rate_rad_s:
            half = 0.5 * yaw_rate_rad_s * k * DT
            q = (math.cos(half), 0.0, 0.0, math.sin(half))
        est.predict((0.0, 0.0, yaw_rate_rad_s), accel)
        phase += DT / T_M
        if phase >= 1.0 - 1e-9:
            phase -= 1.0
            est.correct((0.0, 0.0, 0.0), q)
        if k > n - int(round(1.0 / DT)):
            worst = max(worst, math.sqrt(sum(v * v for v in est.vel_ned_m_s)))
    return est, worst


def test_constant_accel_bias_at_rest_decays_on_the_bias_pole_and_is_learnt():
    """A constant bias b in a filter that starts with b_hat = 0: the error obeys
    E_v(s) = -b (s + k1) / P(s), P(s) = (s + w_b)(s^2 + 2 zeta w_v s + w_v^2). After the velocity
    pair has died out (exp(-zeta w_v t) < 1e-7 at 2 s) only the bias pole remains:
    |v_hat(t)| = b 2 zeta w_v / (w_v^2 - 2 zeta w_v w_b + w_b^2) exp(-w_b t)
    (13 mm/s x exp(-w_b t); within 5 %: the discretisation at w_v T = 0.06 moves it by 3 %;
    the second-order filter would keep 2 zeta b / w_v = 11 mm/s)."""
    q = quat_from_euler(0.05, -0.03, 0.7)              # yawed and slightly tilted
    est, _ = _at_rest(q, 2.0)
    amp = BIAS * 2.0 * ZETA * W_V / (W_V ** 2 - 2.0 * ZETA * W_V * W_B + W_B ** 2)
    speed = math.sqrt(sum(v * v for v in est.vel_ned_m_s))
    assert speed == pytest.approx(amp * math.exp(-W_B * 2.0), rel=0.05)
    est, worst = _at_rest(q, 8.0, est=est)             # 10 s: amp exp(-w_b t) = 2e-9 m/s
    assert worst < VEL_BOUND_M_S
    assert est.accel_bias_frd_m_s2[0] == pytest.approx(BIAS, rel=0.1)
    assert est.accel_bias_frd_m_s2 == pytest.approx((BIAS, 0.0, 0.0), abs=1e-6)


def test_the_bias_is_held_in_the_body_frame_while_the_vehicle_yaws():
    """Spinning at 1 rad/s about the vertical, a body-x bias turns in NED at 1 rad/s. Held in the
    body frame it stays learnt; a NED bias state would chase it and leave a velocity error of
    order b |E_v(j 1 rad/s)| (several mm/s)."""
    est, worst = _at_rest((1.0, 0.0, 0.0, 0.0), 12.0, yaw_rate_rad_s=1.0)
    assert worst < VEL_BOUND_M_S
    assert est.accel_bias_frd_m_s2[0] == pytest.approx(BIAS, rel=0.1)


def test_hover_with_an_injected_accel_bias_leaves_no_velocity_offset(simulator_parts):
    """Simulator, still air, IMU and mocap noise on, a constant 0.1 m/s^2 body-x accelerometer bias
    (random walk off, infinite correlation time), hovering level in OFFBOARD. With the integral
    action of the bias state, integrating the error equations over a window of length T_w gives
    exactly mean(e_v) = (delta e_p + k1/k3 delta e_b) / T_w: with e_p ~ 0.3 mm and e_b ~ 4 mm/s^2
    (k1/k3 = 0.077 s^2) the window mean over 10 s spreads by about 0.06 mm/s; the bound 0.5 mm/s
    is 8 of those and 20 times below the 11 mm/s offset of the second-order filter."""
    params = load_params(overrides={"imu_accel_bias_random_walk_m_s3_rthz": 0.0,
                                    "imu_accel_bias_correlation_time_s": 1e12,
                                    "imu_vibration_enabled": False})  # the bound is the sensor noise's
    imus, estimators = simulator_parts("Imu"), simulator_parts("OnboardEstimator")
    sim = Simulator(params, load_world("still", seed=3), seed=3)
    (imu,), (est,) = imus, estimators
    imu.accel_bias_frd_m_s2[0] = BIAS                  # the IMU's own bias state: the only way to inject it
    level = (1.0, 0.0, 0.0, 0.0)
    hover = params.weight_n / params.max_thrust_total_n
    arm_in_offboard(sim, setpoints=5)
    err = ([], [], [])
    bias_x = []
    for k in range(1000):                              # 20 s at 50 Hz, the last 10 s measured
        s = sim.snapshot()
        sim.set_attitude_target(level, altitude_hold_thrust(s, hover))
        for _ in range(10):
            sim.step()
            if k >= 500:
                s = sim.snapshot()
                for i in range(3):
                    err[i].append(s.vel_ned_m_s[i] - s.true_vel_ned_m_s[i])
                bias_x.append(est.accel_bias_frd_m_s2[0])
    assert sim.snapshot().in_air
    for e in err:
        assert abs(statistics.fmean(e)) < VEL_BOUND_M_S
    assert statistics.fmean(bias_x) == pytest.approx(BIAS, rel=0.1)
