"""Attitude and rate loops: rate setpoints against hand-computed values, the thrust-direction-first
property against the closed-form exponential, and a 20 deg tilt step flown on the real dynamics."""

import math

import pytest

from sitl_vehicle.autopilot.attitude import AttitudeController
from sitl_vehicle.autopilot.gains import OnboardGains
from sitl_vehicle.autopilot.quat import quat_from_euler, quat_multiply, quat_normalize
from sitl_vehicle.autopilot.rates import RateController
from sitl_vehicle.params import load_params
from sitl_vehicle.physics.wind import load_world
from sitl_vehicle.simulator import Simulator

from offboard import altitude_hold_thrust, arm_in_offboard

TAU_XY = 0.1
TAU_Z = 0.4
LEVEL = (1.0, 0.0, 0.0, 0.0)


def controller(max_rate=100.0):
    return AttitudeController(TAU_XY, TAU_Z, max_rate, max_rate)


def tilt_rad(q):
    """Angle between body z and world z: cos = R[2][2] = 1 - 2 (x^2 + y^2)."""
    w, x, y, z = q
    return math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (x * x + y * y))))


def test_pure_roll_error_gives_roll_rate_alpha_over_tau():
    # rolled +10 deg, target level: rotate back about body x at -10 deg / tau_xy
    w = controller().rate_setpoint(quat_from_euler(math.radians(10.0), 0.0, 0.0), LEVEL)
    assert w[0] == pytest.approx(-math.radians(10.0) / TAU_XY, rel=1e-9)
    assert w[1] == pytest.approx(0.0, abs=1e-12)
    assert w[2] == pytest.approx(0.0, abs=1e-12)


def test_pure_yaw_error_gives_yaw_rate_psi_over_tau_z():
    # heading 30 deg, target 0: yaw back at -30 deg / tau_z, no tilt rate
    w = controller().rate_setpoint(quat_from_euler(0.0, 0.0, math.radians(30.0)), LEVEL)
    assert w[2] == pytest.approx(-math.radians(30.0) / TAU_Z, rel=1e-9)
    assert math.hypot(w[0], w[1]) == pytest.approx(0.0, abs=1e-12)


def test_pitch_error_about_a_yawed_target_is_seen_in_the_body_frame():
    # target pitched up 15 deg at heading 90 deg; vehicle level at heading 90 deg:
    # pitch up about body y at +15 deg / tau_xy
    q = quat_from_euler(0.0, 0.0, math.radians(90.0))
    target = quat_from_euler(0.0, math.radians(15.0), math.radians(90.0))
    w = controller().rate_setpoint(q, target)
    assert w[1] == pytest.approx(math.radians(15.0) / TAU_XY, rel=1e-9)
    assert w[0] == pytest.approx(0.0, abs=1e-9)
    assert w[2] == pytest.approx(0.0, abs=1e-9)


def test_feedforward_is_added_and_limits_clip():
    ctl = AttitudeController(TAU_XY, TAU_Z, 2.0, 1.0)
    w = ctl.rate_setpoint(LEVEL, LEVEL, (0.5, -0.25, 0.125))
    assert w == pytest.approx((0.5, -0.25, 0.125))
    w = ctl.rate_setpoint(LEVEL, LEVEL, (3.0, 4.0, -5.0))      # |xy| = 5 > 2, direction kept
    assert w == pytest.approx((1.2, 1.6, -1.0))


@pytest.mark.parametrize("yaw_error_deg", [0.0, 90.0, 150.0, 179.0])
def test_tilt_decays_as_exp_minus_t_over_tau_xy_whatever_the_yaw_error(yaw_error_deg):
    """Kinematics q_dot = q (0, omega_des)/2 under the attitude law alone: the thrust-direction
    error must follow alpha0 exp(-t/tau_xy) (the closed form of d alpha/dt = -alpha/tau_xy)
    for any yaw error, and the yaw must also converge (more slowly)."""
    ctl = controller()
    q = quat_from_euler(math.radians(20.0), 0.0, math.radians(yaw_error_deg))
    dt = 1e-4
    for k in range(1, int(0.25 / dt) + 1):
        w = ctl.rate_setpoint(q, LEVEL)
        h = 0.5 * dt
        q = quat_normalize(quat_multiply(q, (1.0, w[0] * h, w[1] * h, w[2] * h)))
        if k % 500 == 0:
            t = k * dt
            assert math.degrees(tilt_rad(q)) == pytest.approx(20.0 * math.exp(-t / TAU_XY), rel=2e-3)
    # 2.5 tau_xy later the tilt is 20 e^-2.5 = 1.6 deg; the yaw error has shrunk by e^-(0.25/0.4)
    # at least (it decays with tau_z once the tilt is gone)
    w, x, y, z = q
    yaw = math.degrees(math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))
    assert abs(yaw) <= yaw_error_deg * math.exp(-0.25 / TAU_Z) * 1.05 + 1e-6


def test_rate_loop_inverts_the_rigid_body():
    j = (1.5e-4, 1.5e-4, 2.8e-4)
    rc = RateController(j, 0.04, 0.06)
    # at rest: tau = J (omega_des - 0) / tau_rate - tau_d_hat
    tau = rc.torque_setpoint((0.0, 0.0, 0.0), (1.0, -2.0, 0.5), (1e-4, 0.0, -2e-4))
    assert tau == pytest.approx((1.5e-4 / 0.04 - 1e-4, -2.0 * 1.5e-4 / 0.04, 0.5 * 2.8e-4 / 0.06 + 2e-4))
    # rotating about x and y: the gyroscopic term omega x J omega appears on z
    tau = rc.torque_setpoint((2.0, 3.0, 0.0), (2.0, 3.0, 0.0))
    assert tau == pytest.approx((0.0, 0.0, (1.5e-4 - 1.5e-4) * 6.0))
    tau = rc.torque_setpoint((0.0, 3.0, 5.0), (0.0, 3.0, 5.0))
    assert tau[0] == pytest.approx((2.8e-4 - 1.5e-4) * 15.0)


def test_gains_derive_from_the_motor_time_constant():
    g = OnboardGains.from_motor_time_constant(0.02)
    assert g.rate_xy_time_constant_s == pytest.approx(0.04)
    assert g.tilt_time_constant_s == pytest.approx(0.1)
    assert g.yaw_time_constant_s == pytest.approx(0.4)
    assert g.yaw_time_constant_s >= g.tilt_time_constant_s


def _hover_sim():
    """Offboard hover at about 1 m in still air, held by a simple PD on the reported state."""
    params = load_params()
    sim = Simulator(params, load_world("still"), seed=3)
    hover = params.weight_n / params.max_thrust_total_n
    arm_in_offboard(sim, setpoints=6)
    for _ in range(150):
        s = sim.snapshot()
        sim.set_attitude_target(LEVEL, altitude_hold_thrust(s, hover, gravity_m_s2=params.gravity_m_s2))
        for _ in range(10):
            sim.step()
    return sim, hover


def test_20_deg_tilt_step_settles_within_0_3_s_with_little_overshoot():
    """Closed loop with the real dynamics, motors, IMU noise and estimator: the true roll must be
    within 5 % of the 20 deg step from 0.3 s on, and never exceed it by 20 %."""
    sim, hover = _hover_sim()
    assert not sim.landed
    step = math.radians(20.0)
    target = quat_from_euler(step, 0.0, 0.0)
    rolls = []
    for k in range(250):                       # 0.5 s at 500 Hz, setpoints at 50 Hz
        if k % 10 == 0:
            sim.set_attitude_target(target, hover / math.cos(step))
        sim.step()
        w, x, y, z = sim.dynamics.q_wxyz
        rolls.append(math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y)))
    settled = rolls[int(0.3 / Simulator.DT_S) - 1:]
    assert all(abs(r - step) <= 0.05 * step for r in settled)
    assert max(rolls) < 1.2 * step
    assert rolls[int(0.1 / Simulator.DT_S)] > 0.5 * step     # and it does move promptly


def test_recovers_level_after_a_large_rate_kick():
    """A 20 rad/s roll and 5 rad/s yaw kick in hover (a collision, say). The rate loop alone lets
    the roll rate decay with tau_rate = 0.04 s, i.e. the vehicle rolls on by about
    20 rad/s * 0.04 s = 0.8 rad (46 deg), less with the attitude loop already pulling back and
    well inside the mixer's authority (about 1300 rad/s^2 of roll acceleration, 500 asked); then
    the thrust direction returns with tau_xy = 0.1 s: level within 2 deg 0.5 s after the kick."""
    sim, hover = _hover_sim()
    d = sim.dynamics
    d.rate_frd_rad_s[0] = 20.0
    d.rate_frd_rad_s[2] = 5.0
    tilts = []
    for k in range(250):
        if k % 10 == 0:
            sim.set_attitude_target(LEVEL, hover)
        sim.step()
        tilts.append(math.degrees(tilt_rad(d.q_wxyz)))
    assert max(tilts) < 60.0
    assert tilts[-1] < 2.0
    assert sim.snapshot().in_air
