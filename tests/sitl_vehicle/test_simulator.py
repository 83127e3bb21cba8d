"""Simulator facade: boot state, hover at the hover thrust, input validation, parameters,
snapshots and determinism."""

import dataclasses
import math
import statistics

import numpy as np
import pytest

from sitl_vehicle.params import load_params
from sitl_vehicle.physics.sensors import MocapPose
from sitl_vehicle.physics.wind import load_world
from sitl_vehicle.simulator import PARAM_DESCRIPTIONS, Simulator, VehicleSnapshot
from sitl_vehicle.wire.params_protocol import ParamTable
from offboard import altitude_hold_thrust

LEVEL = (1.0, 0.0, 0.0, 0.0)
# the bounds below come from the sensors' own noise; the rotors' vibration has its own tests
# (test_vibration.py)
PARAMS = load_params(overrides={"imu_vibration_enabled": False})
HOVER = PARAMS.weight_n / PARAMS.max_thrust_total_n     # m g / T_max = 0.3284


def make(world="still", seed=0, **kw):
    return Simulator(PARAMS, load_world(world, seed=seed), seed=seed, **kw)


def enter_offboard_armed(sim):
    for _ in range(5):
        sim.set_attitude_target(LEVEL, 0.0)
        for _ in range(10):
            sim.step()
    assert sim.set_mode(6).accepted
    assert sim.arm(True).accepted


def pd_climb(sim, altitude_m, seconds):
    for _ in range(int(round(seconds / 0.02))):
        s = sim.snapshot()
        up = 4.0 * (s.pos_ned_m[2] + altitude_m) + 3.0 * s.vel_ned_m_s[2]
        sim.set_attitude_target(LEVEL, min(max(HOVER * (1.0 + up / PARAMS.gravity_m_s2), 0.0), 1.0))
        for _ in range(10):
            sim.step()


def test_boots_disarmed_in_auto_loiter_on_the_ground_with_motors_off():
    sim = make(spawn_ned_m=(1.0, 2.0, 0.0), spawn_yaw_rad=0.5)
    for _ in range(50):
        sim.step()
    s = sim.snapshot()
    assert isinstance(s, VehicleSnapshot)
    assert not s.armed and s.landed and not s.in_air and not s.failsafe
    assert (s.main_mode, s.sub_mode, s.custom_mode) == (4, 3, (4 << 16) | (3 << 24))
    assert s.motor_thrust_norm == (0.0, 0.0, 0.0, 0.0)
    assert s.t_s == pytest.approx(50 * 0.002)
    assert s.pos_ned_m == pytest.approx((1.0, 2.0, 0.0), abs=0.005)         # estimate from 1 mm mocap
    w, x, y, z = s.q_wxyz
    assert 2.0 * math.atan2(z, w) == pytest.approx(0.5, abs=0.01)
    assert s.accel_frd_m_s2[2] == pytest.approx(-9.81, abs=0.05)              # at rest: -g along z
    assert s.battery_voltage_v > 0.0


def test_armed_offboard_hover_at_hover_thrust_keeps_altitude_within_5_cm_for_5_s():
    """At T = m g (thrust_norm = MPC_THR_HOVER) and level attitude nothing else acts vertically in
    still air: the altitude must stay put, up to the small residual climb rate of the handover."""
    sim = make(seed=1)
    enter_offboard_armed(sim)
    pd_climb(sim, 1.0, 4.0)
    assert sim.param_values["MPC_THR_HOVER"] == pytest.approx(HOVER)
    z0 = sim.dynamics.pos_ned_m[2]
    assert z0 == pytest.approx(-1.0, abs=0.05)
    zs = []
    for _ in range(250):                                  # 5 s of setpoints at 50 Hz
        sim.set_attitude_target(LEVEL, HOVER)
        for _ in range(10):
            sim.step()
        zs.append(sim.dynamics.pos_ned_m[2])
    assert max(abs(z - z0) for z in zs) < 0.05
    assert sim.snapshot().in_air and sim.armed


def test_invalid_setpoints_raise_and_keep_the_last_valid_one():
    sim = make()
    enter_offboard_armed(sim)
    sim.set_attitude_target((0.0, 1.0, 0.0, 0.0), 0.25)
    for bad in [((float("nan"), 0.0, 0.0, 1.0), 0.3, None),
                ((1.0, 0.0, 0.0, 0.0), 1.5, None),
                ((1.0, 0.0, 0.0, 0.0), -0.1, None),
                ((2.0, 0.0, 0.0, 0.0), 0.3, None),
                ((1.0, 0.0, 0.0, 0.0), float("inf"), None),
                ((1.0, 0.0, 0.0, 0.0), 0.3, (0.0, float("nan"), 0.0)),
                ((1.0, 0.0, 0.0, 0.0), 0.3, (100.0, 0.0, 0.0))]:
        with pytest.raises(ValueError, match="set_attitude_target"):
            sim.set_attitude_target(*bad)
    sim.step()                                             # OFFBOARD tracks the setpoint it kept
    s = sim.snapshot()
    assert s.att_target_q_wxyz == pytest.approx((0.0, 1.0, 0.0, 0.0))
    assert s.att_target_thrust_norm == 0.25


def test_parameters_names_values_and_write_protection():
    sim = make()
    values = sim.param_values
    assert list(values) == list(PARAM_DESCRIPTIONS)
    assert all(len(name) <= 16 for name in values)
    assert values["COM_OF_LOSS_T"] == 0.5
    assert values["VEH_MASS_KG"] == 0.154 and values["VEH_THR_MAX_N"] == 4.6
    assert not sim.set_param("VEH_MASS_KG", 1.0).accepted
    assert sim.param_values["VEH_MASS_KG"] == 0.154
    assert not sim.set_param("NO_SUCH_PARAM", 1.0).accepted
    for bad in (0.0, -1.0, 61.0, float("nan")):
        assert not sim.set_param("COM_OF_LOSS_T", bad).accepted
    assert sim.set_param("COM_OF_LOSS_T", 2.0).accepted
    assert sim.param_values["COM_OF_LOSS_T"] == 2.0
    values["COM_OF_LOSS_T"] = 9.0                          # a copy: no effect
    assert sim.param_values["COM_OF_LOSS_T"] == 2.0


def test_ekf2_mcoef_is_the_rotor_drag_linearised_at_hover_and_read_only():
    """EKF2_MCOEF (PX4: propeller momentum drag, 1/s) = 4 k_d omega_h / m with the hover rotor
    speed omega_h = sqrt((m g / 4) / k_eta), from the parameter file's own fields."""
    p = load_params()
    omega_h = math.sqrt(p.mass_kg * p.gravity_m_s2 / 4.0 / p.rotor_thrust_coeff_n_s2_rad2)
    mcoef = 4.0 * p.rotor_drag_coeff_kg_rad * omega_h / p.mass_kg
    assert omega_h == pytest.approx(3178.0, abs=1.0)           # docs/physics.md "Rotor speed"
    assert mcoef == pytest.approx(0.1217, abs=1e-4)            # docs/physics.md "Rotor drag"
    sim = make()
    assert sim.param_values["EKF2_MCOEF"] == pytest.approx(mcoef, rel=1e-12)
    refused = sim.set_param("EKF2_MCOEF", 0.15)
    assert not refused.accepted and "read-only" in refused.reason
    assert sim.param_values["EKF2_MCOEF"] == pytest.approx(mcoef, rel=1e-12)
    # the same value goes out as a PARAM_VALUE (REAL32)
    table = ParamTable(sim)
    assert "EKF2_MCOEF" in table.names and table.count == len(PARAM_DESCRIPTIONS)
    reply = table.read("EKF2_MCOEF", -1)
    assert reply is not None and reply.value == pytest.approx(mcoef, rel=1e-6)
    # a heavier vehicle on the same rotors: omega_h grows as sqrt(m), so mu falls as 1/sqrt(m)
    heavy = Simulator(load_params(overrides={"mass_kg": 2.0 * p.mass_kg}), load_world("still"))
    assert heavy.param_values["EKF2_MCOEF"] == pytest.approx(mcoef / math.sqrt(2.0), rel=1e-12)


def _position_noise_factor(l_p, l_v, l_b, mocap_dt_s):
    """Steady-state standard deviation of the position estimate per unit of white mocap noise,
    right after a correction: error e = (p, v, b) per axis, e+ = A e + L n with
    A = (I - L H) F, F = [[1, T, -T^2/2], [0, 1, -T], [0, 0, 1]], L = (l_p, l_v, -l_b), H = (1, 0, 0)
    (sitl_vehicle/autopilot/estimator.py); P = A P A^T + L L^T iterated to its fixed point."""
    t = mocap_dt_s
    f = np.array([[1.0, t, -0.5 * t * t], [0.0, 1.0, -t], [0.0, 0.0, 1.0]])
    gain = np.array([[l_p], [l_v], [-l_b]])
    a = (np.eye(3) - gain @ np.array([[1.0, 0.0, 0.0]])) @ f
    cov = np.zeros((3, 3))
    for _ in range(5000):                   # |eigenvalues| <= 0.99: converged far below 1e-6
        cov = a @ cov @ a.T + gain @ gain.T
    return math.sqrt(cov[0, 0])


def test_reported_position_is_the_filtered_estimate_not_the_raw_mocap_sample(simulator_parts):
    """Steady hover in still air: the reported position (LOCAL_POSITION_NED's source) minus the
    true position has a standard deviation per axis well below the 1 mm mocap noise. A
    first-order filter of gain l_p per sample passes sqrt(l_p / (2 - l_p)) of white noise (0.22
    for l_p = 0.091); the estimator's velocity correction adds a little: its third-order error
    dynamics give 0.27 (computed below), i.e. about 0.27 mm. The bound 0.5 mm leaves room for
    the IMU noise and the scatter of a 5 s window, and is half of the mocap noise, which is
    measured in the same run; a lower bound shows the estimate is not the truth either."""
    mocap_err = [[], [], []]
    recording = False

    class RecordedMocap(MocapPose):
        def sample(self, t_s, pos_ned_m, q_wxyz):
            pose = super().sample(t_s, pos_ned_m, q_wxyz)
            if recording:
                for i in range(3):
                    mocap_err[i].append(pose[0][i] - pos_ned_m[i])
            return pose

    simulator_parts("MocapPose", RecordedMocap)
    estimators = simulator_parts("OnboardEstimator")
    sim = make(seed=4)
    sigma_m = PARAMS.mocap_pos_noise_m
    (est,) = estimators
    l_p, l_v, l_b = est.translation_gains
    assert math.sqrt(l_p / (2.0 - l_p)) == pytest.approx(0.22, abs=0.01)
    factor = _position_noise_factor(l_p, l_v, l_b, 1.0 / PARAMS.mocap_rate_hz)
    assert factor == pytest.approx(0.27, abs=0.01)
    enter_offboard_armed(sim)
    pd_climb(sim, 1.0, 3.0)
    recording = True
    reported_err = [[], [], []]
    for _ in range(250):                    # 5 s at 50 Hz setpoints, every 2 ms step recorded
        s = sim.snapshot()
        sim.set_attitude_target(LEVEL, altitude_hold_thrust(s, HOVER))
        for _ in range(10):
            sim.step()
            s = sim.snapshot()
            for i in range(3):
                reported_err[i].append(s.pos_ned_m[i] - s.true_pos_ned_m[i])
    assert s.in_air and s.true_pos_ned_m[2] == pytest.approx(-1.0, abs=0.05)
    assert len(mocap_err[0]) == 1000        # 200 Hz over 5 s
    for axis in range(3):
        mocap_std = statistics.pstdev(mocap_err[axis])
        reported_std = statistics.pstdev(reported_err[axis])
        assert mocap_std == pytest.approx(sigma_m, rel=0.15)
        assert reported_std < 0.5e-3
        assert reported_std < 0.5 * mocap_std
        assert reported_std > 0.5 * factor * sigma_m


def test_snapshot_is_frozen():
    s = make().snapshot()
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.armed = True


def _fly(seed, world="jet"):
    sim = make(world, seed=seed, spawn_ned_m=(0.0, -0.12, 0.0))
    enter_offboard_armed(sim)
    pd_climb(sim, 1.0, 2.0)
    return sim.snapshot()


def test_deterministic_for_a_seed_and_different_across_seeds():
    a, b, c = _fly(11), _fly(11), _fly(12)
    assert a == b
    assert a.gyro_frd_rad_s != c.gyro_frd_rad_s


def test_true_disturbance_force_is_reported_in_the_jet():
    s = _fly(3)
    assert s.in_air
    # hovering in the jet's shear layer: the flow pushes north (the jet's direction)
    assert s.true_fd_ned_n[0] > 0.01


def test_mocap_samples_fall_on_the_first_step_at_or_after_each_5_ms(simulator_parts):
    """200 Hz mocap in 2 ms steps: due at 0, 5, 10, 15, ... ms, taken by the first step whose
    time reaches it, i.e. at 0 (boot), 6, 10, 16, 20, 26, 30 ms (docs/autopilot.md). The reported
    position is the onboard estimate, which moves every step, so the samples are counted where
    the step takes them."""
    times_ms = []

    class CountedMocap(MocapPose):
        def sample(self, t_s, pos_ned_m, q_wxyz):
            times_ms.append(round(t_s * 1000))
            return super().sample(t_s, pos_ned_m, q_wxyz)

    simulator_parts("MocapPose", CountedMocap)
    sim = make()
    assert times_ms == [0]                     # the boot sample initializes the estimate
    for _ in range(15):
        sim.step()
    assert sim.t_s == pytest.approx(0.030)
    assert times_ms == [0, 6, 10, 16, 20, 26, 30]
