"""Simulator facade: boot state, hover at the hover thrust, input validation, parameters,
snapshots and determinism."""

import dataclasses
import math

import pytest

from sitl_vehicle.params import load_params
from sitl_vehicle.physics.wind import load_world
from sitl_vehicle.simulator import PARAM_DESCRIPTIONS, Simulator, VehicleSnapshot

LEVEL = (1.0, 0.0, 0.0, 0.0)
PARAMS = load_params()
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
        sim.set_attitude_target(LEVEL, min(max(HOVER * (1.0 + up / 9.81), 0.0), 1.0))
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
    assert s.pos_ned_m == pytest.approx((1.0, 2.0, 0.0), abs=0.005)         # mocap, 1 mm noise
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
    assert sim._sp_q == pytest.approx((0.0, 1.0, 0.0, 0.0))
    assert sim._sp_thrust_norm == 0.25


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


def test_mocap_samples_fall_on_the_first_step_at_or_after_each_5_ms():
    """200 Hz mocap in 2 ms steps: due at 0, 5, 10, 15, ... ms, taken by the first step whose
    time reaches it, i.e. at 0 (boot), 6, 10, 16, 20, 26, 30 ms (docs/autopilot.md)."""
    sim = make()
    times_ms = [0]
    last = sim.snapshot().pos_ned_m
    for _ in range(15):
        sim.step()
        pos = sim.snapshot().pos_ned_m
        if pos != last:                        # a new noisy sample (the vehicle rests on the ground)
            times_ms.append(round(sim.t_s * 1000))
        last = pos
    assert times_ms == [0, 6, 10, 16, 20, 26, 30]
