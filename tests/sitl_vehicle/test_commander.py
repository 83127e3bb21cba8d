"""Commander: modes, arming, offboard proof of life, and the offboard-loss failsafe flown on the
simulated vehicle (land at 0.5 m/s over the held position, disarm on touchdown)."""

import math

import pytest

from sitl_vehicle.autopilot.commander import (
    MAIN_AUTO,
    MAIN_OFFBOARD,
    MAIN_POSCTL,
    OFFBOARD_MIN_SETPOINTS,
    SEVERITY_CRITICAL,
    SUB_AUTO_LAND,
    SUB_AUTO_LOITER,
    Commander,
    encode_custom_mode,
)
from sitl_vehicle.params import load_params
from sitl_vehicle.physics.wind import load_world
from sitl_vehicle.simulator import Simulator

LEVEL = (1.0, 0.0, 0.0, 0.0)


def stream(c, t0, n, dt=0.02):
    for k in range(n):
        c.on_setpoint(t0 + k * dt)
    return t0 + (n - 1) * dt


# ---- pure state machine -------------------------------------------------------------------------

def test_boots_disarmed_in_auto_loiter():
    c = Commander()
    assert not c.armed and (c.main_mode, c.sub_mode) == (MAIN_AUTO, SUB_AUTO_LOITER)
    assert c.custom_mode == (4 << 16) | (3 << 24) == 50593792


def test_offboard_refused_before_setpoints_and_accepted_after_a_stream():
    c = Commander(0.5)
    assert not c.set_mode(0.0, MAIN_OFFBOARD).accepted
    t = stream(c, 1.0, OFFBOARD_MIN_SETPOINTS - 1)
    assert not c.set_mode(t, MAIN_OFFBOARD).accepted           # one short of the stream
    c.on_setpoint(t + 0.02)
    out = c.set_mode(t + 0.02, MAIN_OFFBOARD)
    assert out.accepted and c.main_mode == MAIN_OFFBOARD
    assert c.custom_mode == 6 << 16 == 393216


def test_offboard_refused_when_the_newest_setpoint_is_older_than_com_of_loss_t():
    c = Commander(0.5)
    t = stream(c, 0.0, 10)
    assert not c.set_mode(t + 0.51, MAIN_OFFBOARD).accepted
    assert c.set_mode(t + 0.49, MAIN_OFFBOARD).accepted


def test_a_gap_longer_than_com_of_loss_t_restarts_the_stream_count():
    c = Commander(0.5)
    t = stream(c, 0.0, 10)
    t = stream(c, t + 1.0, 2)                                    # 2 after a 1 s gap
    assert not c.set_mode(t, MAIN_OFFBOARD).accepted


def test_unsupported_modes_are_refused_with_a_reason():
    c = Commander()
    out = c.set_mode(0.0, MAIN_POSCTL)
    assert not out.accepted and "not supported" in out.reason
    assert c.main_mode == MAIN_AUTO


def test_arming_rules():
    c = Commander()
    assert not c.arm(0.0, True, landed=False).accepted           # in air
    assert c.arm(0.0, True, landed=False, force=True).accepted   # forced
    assert not c.arm(0.0, False, landed=False).accepted          # no disarm in air
    assert c.arm(0.0, False, landed=True).accepted
    c.set_mode(0.0, MAIN_AUTO, SUB_AUTO_LAND)
    assert not c.arm(0.0, True, landed=True).accepted            # AUTO.LAND is not armable
    t = stream(c, 0.0, 5)
    assert c.set_mode(t, MAIN_OFFBOARD).accepted
    assert not c.arm(t + 1.0, True, landed=True).accepted        # offboard signal gone
    assert c.arm(t, True, landed=True).accepted


def test_failsafe_switches_to_land_just_after_com_of_loss_t():
    c = Commander(0.5)
    t = stream(c, 0.0, 10)
    c.set_mode(t, MAIN_OFFBOARD)
    c.arm(t, True, landed=True)
    c.pop_status_texts()
    c.update(t + 0.5, landed=False)
    assert c.main_mode == MAIN_OFFBOARD and not c.failsafe
    c.update(t + 0.502, landed=False)
    assert (c.main_mode, c.sub_mode) == (MAIN_AUTO, SUB_AUTO_LAND) and c.failsafe
    assert (SEVERITY_CRITICAL, "Failsafe: offboard signal lost, landing") in c.pop_status_texts()
    c.update(t + 3.0, landed=True)
    assert not c.armed and not c.failsafe
    assert c.pop_status_texts() == [(6, "Landing detected, disarmed")]
    assert encode_custom_mode(MAIN_AUTO, SUB_AUTO_LAND) == (4 << 16) | (6 << 24)


# ---- flown on the simulated vehicle -------------------------------------------------------------

def offboard_hover(sim, params, altitude_m=1.0, seconds=2.0, east_m=0.0):
    """Stream PD setpoints (like the ground station) to hold the given point, ``seconds`` long."""
    hover = params.weight_n / params.max_thrust_total_n
    for _ in range(int(round(seconds / 0.02))):
        s = sim.snapshot()
        up = 4.0 * (s.pos_ned_m[2] + altitude_m) + 3.0 * s.vel_ned_m_s[2]
        sim.set_attitude_target(LEVEL, min(max(hover * (1.0 + up / params.gravity_m_s2), 0.0), 1.0))
        for _ in range(10):
            sim.step()


def airborne_sim(seed=2, world="still"):
    params = load_params()
    sim = Simulator(params, load_world(world), seed=seed, spawn_ned_m=(0.5, -0.25, 0.0))
    assert not sim.set_mode(MAIN_OFFBOARD).accepted              # no setpoints yet
    for _ in range(OFFBOARD_MIN_SETPOINTS):
        sim.set_attitude_target(LEVEL, 0.0)
        for _ in range(10):
            sim.step()
    assert sim.set_mode(MAIN_OFFBOARD).accepted
    assert sim.arm(True).accepted
    offboard_hover(sim, params, seconds=3.0)
    assert sim.snapshot().in_air
    sim.pop_status_texts()
    return sim, params


def descend_and_watch(sim, max_s):
    """Step without setpoints; return samples (t, true pos, armed, mode) until disarmed."""
    samples = []
    for _ in range(int(max_s / Simulator.DT_S)):
        sim.step()
        s = sim.snapshot()
        samples.append((s.t_s, s.true_pos_ned_m, s.armed, (s.main_mode, s.sub_mode), s.on_ground))
        if not s.armed:
            break
    return samples


def check_landing(samples, start_pos, t_start):
    # holds the horizontal position it had when the landing began (5 cm)
    for _, pos, *_ in samples:
        assert math.hypot(pos[0] - start_pos[0], pos[1] - start_pos[1]) < 0.05
    # descends at 0.5 m/s: mean true descent rate between 0.7 m and 0.2 m above the ground
    mid = [(t, p[2]) for t, p, *_ in samples if -0.7 <= p[2] <= -0.2]
    rate = (mid[-1][1] - mid[0][1]) / (mid[-1][0] - mid[0][0])
    assert rate == pytest.approx(0.5, abs=0.05)
    # and disarms on touchdown, within a second of ground contact
    touchdown = next(t for t, _, _, _, on_ground in samples if on_ground)
    t_end, _, armed, _, _ = samples[-1]
    assert not armed
    assert 0.0 < t_end - touchdown < 1.0


def test_failsafe_after_com_of_loss_t_lands_at_half_a_metre_per_second_and_disarms():
    sim, _ = airborne_sim()
    t_last = sim.t_s - (sim.snapshot().setpoint_age_s)
    start = sim.snapshot().true_pos_ned_m
    samples = descend_and_watch(sim, 8.0)
    t_fs = next(t for t, _, _, mode, _ in samples if mode == (MAIN_AUTO, SUB_AUTO_LAND))
    assert 0.5 < t_fs - t_last <= 0.5 + Simulator.DT_S + 1e-9
    assert all(mode == (MAIN_OFFBOARD, 0) for t, _, _, mode, _ in samples if t < t_fs)
    texts = sim.pop_status_texts()
    assert (SEVERITY_CRITICAL, "Failsafe: offboard signal lost, landing") in texts
    assert (6, "Landing detected, disarmed") in texts
    fs_pos = next(p for t, p, *_ in samples if t >= t_fs)
    check_landing(samples, fs_pos, t_fs)
    assert math.hypot(fs_pos[0] - start[0], fs_pos[1] - start[1]) < 0.05
    s = sim.snapshot()
    assert s.motor_thrust_norm == (0.0, 0.0, 0.0, 0.0) and s.landed and not s.failsafe


def test_com_of_loss_t_parameter_sets_the_timeout():
    sim, _ = airborne_sim(seed=4)
    assert sim.set_param("COM_OF_LOSS_T", 1.2).accepted
    assert sim.param_values["COM_OF_LOSS_T"] == 1.2
    t_last = sim.t_s - sim.snapshot().setpoint_age_s
    samples = descend_and_watch(sim, 1.5)
    t_fs = next(t for t, _, _, mode, _ in samples if mode != (MAIN_OFFBOARD, 0))
    assert 1.2 < t_fs - t_last <= 1.2 + Simulator.DT_S + 1e-9


def test_nav_land_lands_the_same_way():
    sim, _ = airborne_sim(seed=6)
    out = sim.land()
    assert out.accepted and (sim.snapshot().main_mode, sim.snapshot().sub_mode) == (MAIN_AUTO, SUB_AUTO_LAND)
    start = sim.snapshot().true_pos_ned_m
    samples = descend_and_watch(sim, 8.0)
    check_landing(samples, start, samples[0][0])
    assert not sim.snapshot().failsafe


def test_no_disarm_in_air_and_motors_off_when_disarmed():
    sim, params = airborne_sim(seed=7)
    assert not sim.arm(False).accepted
    assert sim.armed
    offboard_hover(sim, params, altitude_m=0.0, seconds=2.5)     # the PD puts it down
    # commanding zero thrust on the ground lets the land detector see it landed
    for _ in range(30):
        sim.set_attitude_target(LEVEL, 0.0)
        for _ in range(10):
            sim.step()
    assert sim.landed
    assert sim.arm(False).accepted
    sim.step()
    assert sim.snapshot().motor_thrust_norm == (0.0, 0.0, 0.0, 0.0)
