"""Quadrotor rigid body: hover, free fall, ground, drag, torque signs, attitude integration.

Every expected value is computed by hand from the parameters and the documented formulas
(docs/physics.md), never read back from the model.
"""

import math

import pytest

from sitl_vehicle.params import load_params
from sitl_vehicle.physics.dynamics import Quadrotor
from sitl_vehicle.physics.rotation import (quat_from_euler, quat_from_rotvec, quat_multiply,
                                           quat_to_rotmat)
from sitl_vehicle.physics.wind import UniformWind, World, WindSum, load_world

DT = 0.002
RHO = 1.204


def world_with(*components, rho=RHO):
    return World(name="test", air_density_kg_m3=rho, wind=WindSum(components), path="<test>")


def still():
    return world_with()


def hovering(params, world, pos=(0.0, 0.0, -1.0), yaw=0.0, thrusts=None):
    q = Quadrotor(params, world, pos_ned_m=pos, yaw_rad=yaw)
    h = params.hover_thrust_per_motor_n
    q.motor_thrust_n = list(thrusts or [h, h, h, h])
    return q


def run(q, n, cmd, t0=0.0):
    info = None
    for k in range(n):
        info = q.step(t0 + k * DT, DT, cmd)
    return info


def test_hover_with_weight_over_four_has_zero_acceleration():
    p = load_params()
    q = hovering(p, still())
    h = p.mass_kg * p.gravity_m_s2 / 4
    info = run(q, 500, [h] * 4)                 # 1 s
    assert max(abs(v) for v in q.vel_ned_m_s) < 1e-12
    assert q.pos_ned_m == pytest.approx([0.0, 0.0, -1.0], abs=1e-12)
    assert max(abs(w) for w in q.rate_frd_rad_s) < 1e-12
    # The accelerometer reads the thrust per mass: -g along body z.
    assert info.specific_force_frd_m_s2 == pytest.approx((0.0, 0.0, -9.81), abs=1e-12)
    assert info.true_force_ned_n == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    assert not info.on_ground


def test_motors_off_free_fall_then_the_ground_stops_it():
    p = load_params(overrides={"body_area_frd_m2": [0.0, 0.0, 0.0]})   # no body drag: pure free fall
    q = Quadrotor(p, still(), pos_ned_m=(0.0, 0.0, -5.0))
    info = run(q, 250, [0.0] * 4)               # 0.5 s
    t = 0.5
    assert q.pos_ned_m[2] == pytest.approx(-5.0 + 0.5 * 9.81 * t * t, abs=1e-9)
    assert q.vel_ned_m_s[2] == pytest.approx(9.81 * t, abs=1e-9)
    assert info.specific_force_frd_m_s2 == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)   # weightless
    # Falls 5 m in sqrt(2*5/g) = 1.01 s; after 2 s it rests on the ground.
    info = run(q, 750, [0.0] * 4, t0=0.5)
    assert q.pos_ned_m[2] == 0.0
    assert q.vel_ned_m_s == [0.0, 0.0, 0.0]
    assert info.on_ground and q.on_ground
    assert info.specific_force_frd_m_s2 == pytest.approx((0.0, 0.0, -9.81), abs=1e-12)


def test_falling_drag_matches_half_rho_cd_a_v_squared():
    p = load_params()
    q = Quadrotor(p, still(), pos_ned_m=(0.0, 0.0, -50.0))
    q.vel_ned_m_s = [0.0, 0.0, 3.0]
    info = q.step(0.0, DT, [0.0] * 4)
    expected = -0.5 * RHO * p.body_drag_coeff * p.body_area_frd_m2[2] * 3.0 * 3.0
    assert info.true_force_ned_n == pytest.approx((0.0, 0.0, expected), rel=1e-12, abs=1e-15)


def test_ground_rest_weak_thrust_and_liftoff():
    p = load_params()
    q = Quadrotor(p, still(), pos_ned_m=(0.0, 0.0, 0.0), yaw_rad=0.7)
    assert q.on_ground
    weak = 0.9 * p.hover_thrust_per_motor_n
    info = run(q, 200, [weak] * 4)
    assert q.pos_ned_m[2] == 0.0 and info.on_ground
    assert info.specific_force_frd_m_s2 == pytest.approx((0.0, 0.0, -9.81), abs=1e-12)
    strong = 1.3 * p.hover_thrust_per_motor_n
    info = run(q, 200, [strong] * 4, t0=0.4)
    assert q.pos_ned_m[2] < -0.01 and not info.on_ground


def test_touchdown_stops_horizontal_motion_and_levels():
    p = load_params()
    q = Quadrotor(p, still(), pos_ned_m=(0.0, 0.0, -0.01), yaw_rad=0.3)
    q.q_wxyz = list(quat_from_euler(0.1, -0.05, 0.3))
    q.vel_ned_m_s = [1.0, -0.5, 2.0]
    info = run(q, 20, [0.0] * 4)
    assert info.on_ground
    assert q.vel_ned_m_s == [0.0, 0.0, 0.0]
    assert q.pos_ned_m[2] == 0.0
    # Settled level with the same heading.
    assert q.q_wxyz == pytest.approx([math.cos(0.15), 0.0, 0.0, math.sin(0.15)], abs=1e-12)


def test_touchdown_impact_is_in_the_accelerometer():
    """An IMU integrating the specific force through a touchdown must end at rest, as the vehicle
    does: the sum of (f + g_body) dt over the fall and the impact is the velocity change, zero."""
    p = load_params(overrides={"body_area_frd_m2": [0.0, 0.0, 0.0]})
    q = Quadrotor(p, still(), pos_ned_m=(0.0, 0.0, -0.15), yaw_rad=0.4)
    q.vel_ned_m_s = [0.3, 0.0, 0.5]
    dv = [0.0, 0.0, 0.0]
    t = 0.0
    for _ in range(150):                          # 0.3 s: the fall (about 0.13 s) and the rest
        info = q.step(t, DT, [0.0] * 4)
        t += DT
        f = info.specific_force_frd_m_s2          # body FRD; the vehicle is level and keeps yaw 0.4
        c, s_ = math.cos(0.4), math.sin(0.4)
        f_ned = (c * f[0] - s_ * f[1], s_ * f[0] + c * f[1], f[2])
        for i in range(3):
            dv[i] += (f_ned[i] + (9.81 if i == 2 else 0.0)) * DT
    assert info.on_ground and q.vel_ned_m_s == [0.0, 0.0, 0.0]
    assert dv == pytest.approx([-0.3, 0.0, -0.5], abs=1e-9)
    # at rest afterwards the reading is -g again
    assert info.specific_force_frd_m_s2 == pytest.approx((0.0, 0.0, -9.81), abs=1e-12)


def test_a_long_step_reports_the_mean_of_its_substeps():
    """A 4 ms step (a firmware's 250 Hz) is two substeps; a touchdown in the first one must
    still be in the step's specific force (its mean), or an estimator never sees the impact."""
    p = load_params()
    q = Quadrotor(p, still(), pos_ned_m=(0.0, 0.0, -0.0005))
    q.vel_ned_m_s = [0.0, 0.0, 0.5]                  # lands within the first 2 ms substep
    info = q.step(0.0, 0.004, [0.0] * 4)
    assert info.on_ground
    # mean over the 4 ms: the 0.5 m/s stopped, plus gravity's reading
    assert info.specific_force_frd_m_s2[2] == pytest.approx(-9.81 - 0.5 / 0.004, rel=1e-9)


def test_uniform_wind_gives_the_documented_steady_drag():
    """Vehicle at rest, hovering thrust, wind W along north: rotor drag + body drag."""
    p = load_params()
    W = 4.0
    q = hovering(p, world_with(UniformWind((W, 0.0, 0.0))))
    info = q.step(0.0, DT, [p.hover_thrust_per_motor_n] * 4)
    omega_h = math.sqrt(p.hover_thrust_per_motor_n / p.rotor_thrust_coeff_n_s2_rad2)
    rotor = 4 * p.rotor_drag_coeff_kg_rad * omega_h * W
    body = 0.5 * RHO * p.body_drag_coeff * p.body_area_frd_m2[0] * W * W
    assert rotor + body == pytest.approx(0.1039, abs=5e-4)       # the figure docs/physics.md quotes
    fd = info.true_force_ned_n
    assert fd == pytest.approx((rotor + body, 0.0, 0.0), rel=1e-9, abs=1e-12)
    # A uniform wind makes no yaw or roll torque; the rotor plane above the CoM pitches nose down.
    tau = info.true_torque_frd_nm
    assert tau[0] == pytest.approx(0.0, abs=1e-15) and tau[2] == pytest.approx(0.0, abs=1e-15)
    assert tau[1] == pytest.approx(p.rotor_plane_z_frd_m * rotor, rel=1e-9)
    assert tau[1] < 0.0


def test_axial_inflow_changes_thrust():
    """Air rising through the rotors (wind d = -2 m/s): like descending, the rotors push harder."""
    p = load_params()
    q = hovering(p, world_with(UniformWind((0.0, 0.0, -2.0))))
    info = q.step(0.0, DT, [p.hover_thrust_per_motor_n] * 4)
    omega_h = math.sqrt(p.hover_thrust_per_motor_n / p.rotor_thrust_coeff_n_s2_rad2)
    axial = -4 * p.rotor_inflow_coeff_kg_rad * omega_h * 2.0
    body = -0.5 * RHO * p.body_drag_coeff * p.body_area_frd_m2[2] * 2.0 * 2.0
    assert info.true_force_ned_n == pytest.approx((0.0, 0.0, axial + body), rel=1e-9, abs=1e-12)


def test_true_force_is_what_eq7_estimates():
    """f_d = m R a_meas + T R e_z, at an arbitrary attitude and rate in the jet."""
    p = load_params()
    world = load_world("jet", seed=3)
    q = hovering(p, world, pos=(0.0, 0.03, -1.0), thrusts=[0.30, 0.42, 0.36, 0.40])
    q.q_wxyz = list(quat_from_euler(0.2, -0.15, 0.4))
    q.rate_frd_rad_s = [0.5, -0.3, 0.8]
    q.vel_ned_m_s = [0.1, 0.4, -0.2]
    R = quat_to_rotmat(q.q_wxyz)
    info = q.step(0.0, DT, [0.35] * 4)
    t_sum = sum(info.motor_thrust_mean_n)
    # The mean of the exact first-order lag over the step: c + (T0 - c) tau/dt (1 - exp(-dt/tau)).
    tau = p.motor_time_constant_s
    beta = tau / DT * (1 - math.exp(-DT / tau))
    assert t_sum == pytest.approx(sum(0.35 + (t0 - 0.35) * beta for t0 in (0.30, 0.42, 0.36, 0.40)), rel=1e-12)
    a = info.specific_force_frd_m_s2
    est = [p.mass_kg * (R[3 * i] * a[0] + R[3 * i + 1] * a[1] + R[3 * i + 2] * a[2]) + t_sum * R[3 * i + 2]
           for i in range(3)]
    assert est == pytest.approx(list(info.true_force_ned_n), abs=1e-12)
    assert math.hypot(*info.true_force_ned_n) > 0.05      # the jet really pushes


def test_wind_gradient_across_the_vehicle_yaws_it():
    """Wind only on the right half (y > 0): rotor drag on the right rotors yaws the nose left."""
    p = load_params()

    class RightHalfWind:   # a bare WindField (no batch method): exercises the generic path
        def velocity_ned_m_s(self, t_s, pos):
            return (5.0, 0.0, 0.0) if pos[1] > 0.0 else (0.0, 0.0, 0.0)

        def advance(self, t_s, dt_s):
            pass

    q = hovering(p, world_with(RightHalfWind()))
    info = q.step(0.0, DT, [p.hover_thrust_per_motor_n] * 4)
    omega_h = math.sqrt(p.hover_thrust_per_motor_n / p.rotor_thrust_coeff_n_s2_rad2)
    f_rotor = p.rotor_drag_coeff_kg_rad * omega_h * 5.0          # per rotor, along +x
    y = p.arm_length_m / math.sqrt(2)
    # Rotors 1 (FR) and 4 (RR) at y = +a: tau_z = sum(x F_y - y F_x) = -2 a F.
    assert info.true_torque_frd_nm[2] == pytest.approx(-2 * y * f_rotor, rel=1e-9)
    assert info.true_force_ned_n[0] == pytest.approx(2 * f_rotor, rel=1e-9)


def test_yaw_torque_turns_the_right_way():
    """More thrust on the CCW rotors (1, 2): reaction yaws the body clockwise seen from above (+z FRD)."""
    p = load_params()
    h, d = p.hover_thrust_per_motor_n, 0.05
    cmd = [h + d, h + d, h - d, h - d]
    q = hovering(p, still(), thrusts=cmd)
    T = 0.1
    run(q, int(round(T / DT)), cmd)
    tau_z = p.yaw_moment_coeff_m * 4 * d
    expected_rate = tau_z / p.inertia_kg_m2[2] * T
    assert q.rate_frd_rad_s[2] == pytest.approx(expected_rate, rel=0.02)   # 2 %: rotor-drag yaw damping
    assert q.rate_frd_rad_s[0] == pytest.approx(0.0, abs=1e-9)
    yaw = math.atan2(2 * (q.q_wxyz[0] * q.q_wxyz[3]), 1 - 2 * q.q_wxyz[3] ** 2)
    assert yaw == pytest.approx(0.5 * tau_z / p.inertia_kg_m2[2] * T * T, rel=0.03)
    assert yaw > 0.0


def test_roll_and_pitch_torque_signs():
    # Rotor aerodynamics off: a pure thrust-torque check (rate about one axis: omega x J omega = 0).
    p = load_params(overrides={"rotor_drag_coeff_kg_rad": 0.0, "rotor_inflow_coeff_kg_rad": 0.0})
    h, d = p.hover_thrust_per_motor_n, 0.02
    # Right rotors (1 FR, 4 RR) push harder: right side rises, roll rate negative.
    cmd = [h + d, h - d, h - d, h + d]
    q = hovering(p, still(), thrusts=cmd)
    run(q, 10, cmd)
    a = p.arm_length_m / math.sqrt(2)
    assert q.rate_frd_rad_s[0] == pytest.approx(-4 * a * d / p.inertia_kg_m2[0] * 10 * DT, rel=1e-9)
    # Front rotors (1 FR, 3 FL) push harder: nose rises, pitch rate positive.
    cmd = [h + d, h - d, h + d, h - d]
    q = hovering(p, still(), thrusts=cmd)
    run(q, 10, cmd)
    assert q.rate_frd_rad_s[1] == pytest.approx(4 * a * d / p.inertia_kg_m2[1] * 10 * DT, rel=1e-9)


def test_attitude_integration_is_exact_about_a_principal_axis():
    p = load_params(overrides={"rotor_drag_coeff_kg_rad": 0.0, "rotor_inflow_coeff_kg_rad": 0.0})
    q = Quadrotor(p, still(), pos_ned_m=(0.0, 0.0, -1e6))
    q0 = (0.9, 0.1, -0.3, 0.2)
    n = math.sqrt(sum(v * v for v in q0))
    q0 = tuple(v / n for v in q0)
    q.q_wxyz = list(q0)
    q.rate_frd_rad_s = [0.0, 0.0, 7.0]          # principal axis: omega x J omega = 0
    run(q, 2500, [0.0] * 4)                      # 5 s, 35 rad
    expected = quat_multiply(q0, quat_from_rotvec(0.0, 0.0, 7.0 * 5.0))
    assert q.q_wxyz == pytest.approx(list(expected), abs=1e-9)


def test_quaternion_stays_unit_over_a_long_tumbling_run():
    p = load_params()
    q = Quadrotor(p, still(), pos_ned_m=(0.0, 0.0, -1e6))
    q.rate_frd_rad_s = [3.0, -2.0, 5.0]
    h = p.hover_thrust_per_motor_n
    cmd = [h * 1.02, h * 0.98, h, h]
    worst = 0.0
    for k in range(20000):                       # 40 s
        q.step(k * DT, DT, cmd)
        if k % 97 == 0:
            worst = max(worst, abs(math.sqrt(sum(v * v for v in q.q_wxyz)) - 1.0))
    assert worst < 1e-12
    assert abs(math.sqrt(sum(v * v for v in q.q_wxyz)) - 1.0) < 1e-12


def test_torque_free_rotational_energy_is_conserved():
    """Euler's equations without torque keep 1/2 w.J w: checks the omega x J omega sign."""
    p = load_params(overrides={"rotor_drag_coeff_kg_rad": 0.0, "rotor_inflow_coeff_kg_rad": 0.0})
    q = Quadrotor(p, still(), pos_ned_m=(0.0, 0.0, -1e6))
    q.rate_frd_rad_s = [2.0, 0.5, 1.0]
    J = p.inertia_kg_m2

    def energy():
        return 0.5 * sum(j * w * w for j, w in zip(J, q.rate_frd_rad_s))

    def momentum_ned():
        R = quat_to_rotmat(q.q_wxyz)
        h = [j * w for j, w in zip(J, q.rate_frd_rad_s)]
        return [R[3 * i] * h[0] + R[3 * i + 1] * h[1] + R[3 * i + 2] * h[2] for i in range(3)]

    e0, h0 = energy(), momentum_ned()
    run(q, 1000, [0.0] * 4)
    assert energy() == pytest.approx(e0, rel=5e-3)
    assert momentum_ned() == pytest.approx(h0, rel=5e-3, abs=1e-9)


def test_motor_first_order_lag_and_limits():
    p = load_params()
    q = Quadrotor(p, still(), pos_ned_m=(0.0, 0.0, -10.0))
    tau = p.motor_time_constant_s
    n = int(round(tau / DT))
    run(q, n, [1.0, 10.0, float("nan"), -1.0])
    tmax = p.max_thrust_per_motor_n
    assert q.motor_thrust_n[0] == pytest.approx(1.0 * (1 - math.exp(-1)), rel=1e-9)
    assert q.motor_thrust_n[1] == pytest.approx(tmax * (1 - math.exp(-1)), rel=1e-9)   # clipped to 4.6/4
    assert q.motor_thrust_n[2] == 0.0 and q.motor_thrust_n[3] == 0.0


def test_long_step_is_substepped_to_the_same_result():
    p = load_params()
    h = p.hover_thrust_per_motor_n
    cmd = [h * 1.05, h * 1.02, h * 1.03, h * 1.04]
    a = Quadrotor(p, still(), pos_ned_m=(0.0, 0.0, -1.0))
    b = Quadrotor(p, still(), pos_ned_m=(0.0, 0.0, -1.0))
    for k in range(10):
        a.step(k * 0.02, 0.02, cmd)
    for k in range(200):
        b.step(k * 0.001, 0.001, cmd)
    assert a.pos_ned_m == pytest.approx(b.pos_ned_m, abs=2e-4)
    assert a.q_wxyz == pytest.approx(b.q_wxyz, abs=2e-4)


def test_bad_step_arguments():
    p = load_params()
    q = Quadrotor(p, still())
    with pytest.raises(ValueError):
        q.step(0.0, 0.0, [0.0] * 4)
    with pytest.raises(ValueError):
        q.step(0.0, DT, [0.0] * 3)


def test_body_rates_move_the_rotors_through_the_air_and_are_damped():
    """omega x r_i enters the rotor air velocity: yaw rate -> in-plane drag torque
    -4 k_d W L^2 r; roll rate -> axial inflow and in-plane terms -W p sum(k_z y_i^2 + k_d z_i^2)."""
    p = load_params()
    omega_h = math.sqrt(p.hover_thrust_per_motor_n / p.rotor_thrust_coeff_n_s2_rad2)
    L, zr = p.arm_length_m, p.rotor_plane_z_frd_m
    q = hovering(p, still())
    q.rate_frd_rad_s = [0.0, 0.0, 2.0]
    info = q.step(0.0, DT, [p.hover_thrust_per_motor_n] * 4)
    expected_z = -4 * p.rotor_drag_coeff_kg_rad * omega_h * L * L * 2.0
    assert info.true_torque_frd_nm[2] == pytest.approx(expected_z, rel=1e-9)
    q = hovering(p, still())
    q.rate_frd_rad_s = [1.5, 0.0, 0.0]
    info = q.step(0.0, DT, [p.hover_thrust_per_motor_n] * 4)
    expected_x = -omega_h * 1.5 * 4 * (p.rotor_inflow_coeff_kg_rad * L * L / 2 + p.rotor_drag_coeff_kg_rad * zr * zr)
    assert info.true_torque_frd_nm[0] == pytest.approx(expected_x, rel=1e-9)
