"""Position hold (AUTO.LOITER / AUTO.LAND), its thrust-direction quaternion, the onboard state
estimate and the land detector."""

import math

import pytest

from sitl_vehicle.autopilot.gains import OnboardGains
from sitl_vehicle.autopilot.land_detector import TRIGGER_TIME_S, LandDetector
from sitl_vehicle.autopilot.position_hold import PositionHold
from sitl_vehicle.autopilot.quat import quat_from_thrust_dir_yaw, rotate_frd_to_ned
from sitl_vehicle.params import load_params
from sitl_vehicle.physics.wind import load_world, parse_world
from sitl_vehicle.simulator import Simulator

from offboard import altitude_hold_thrust, arm_in_offboard

# the bounds below come from the sensors' own noise; the rotors' vibration has its own tests
# (test_vibration.py)
PARAMS = load_params(overrides={"imu_vibration_enabled": False})
GAINS = OnboardGains.from_motor_time_constant(PARAMS.motor_time_constant_s)


@pytest.mark.parametrize("direction, yaw", [((0.0, 0.0, -1.0), 0.3), ((0.3, -0.2, -0.93), -2.0),
                                            ((0.0, 0.6, -0.8), math.pi / 2), ((0.5, 0.0, -0.866), 0.0)])
def test_thrust_direction_quaternion_points_body_minus_z_along_it_and_keeps_the_heading(direction, yaw):
    n = math.sqrt(sum(v * v for v in direction))
    d = tuple(v / n for v in direction)
    q = quat_from_thrust_dir_yaw(d, yaw)
    assert rotate_frd_to_ned(q, (0.0, 0.0, -1.0)) == pytest.approx(d, abs=1e-12)
    fwd = rotate_frd_to_ned(q, (1.0, 0.0, 0.0))
    # body x lies in the vertical plane of the heading: normal to (-sin yaw, cos yaw, 0)
    assert -math.sin(yaw) * fwd[0] + math.cos(yaw) * fwd[1] == pytest.approx(0.0, abs=1e-12)
    assert math.cos(yaw) * fwd[0] + math.sin(yaw) * fwd[1] > 0.0


def test_hover_at_the_target_asks_for_m_g_level():
    ph = PositionHold(GAINS, PARAMS.mass_kg, PARAMS.gravity_m_s2, PARAMS.max_thrust_total_n)
    ph.start((1.0, 2.0, -1.0), 0.0, descend=False)
    q, thrust_norm = ph.update(0.002, (1.0, 2.0, -1.0), (0.0, 0.0, 0.0), on_ground=False)
    assert thrust_norm == pytest.approx(PARAMS.weight_n / PARAMS.max_thrust_total_n, rel=1e-12)
    assert q == pytest.approx((1.0, 0.0, 0.0, 0.0), abs=1e-12)


def test_position_error_tilts_towards_the_target_within_the_tilt_limit():
    ph = PositionHold(GAINS, PARAMS.mass_kg, PARAMS.gravity_m_s2, PARAMS.max_thrust_total_n)
    ph.start((0.0, 0.0, -1.0), 0.0, descend=False)
    # target 5 m north: speed setpoint clipped to 1 m/s, acceleration 4 /s x 1 m/s = 4 m/s^2 north
    q, _ = ph.update(0.002, (-5.0, 0.0, -1.0), (0.0, 0.0, 0.0), on_ground=False)
    up = rotate_frd_to_ned(q, (0.0, 0.0, -1.0))
    assert up[0] > 0.0 and up[1] == pytest.approx(0.0, abs=1e-12)        # thrust leans north
    a_north = 4.0 + GAINS.vel_i_xy_1_s2 * 1.0 * 0.002       # P term + one step of the integral
    assert math.acos(-up[2]) == pytest.approx(math.atan(a_north / PARAMS.gravity_m_s2), rel=1e-9)
    # moving south at 1 m/s as well: 8 m/s^2 would need 39 deg, the limit holds it at 25 deg
    ph.start((0.0, 0.0, -1.0), 0.0, descend=False)
    q, _ = ph.update(0.002, (-5.0, 0.0, -1.0), (-1.0, 0.0, 0.0), on_ground=False)
    up = rotate_frd_to_ned(q, (0.0, 0.0, -1.0))
    assert math.acos(-up[2]) == pytest.approx(GAINS.max_tilt_rad, rel=1e-9)


def test_land_descends_at_the_land_speed_setpoint_and_spools_down_on_the_ground():
    ph = PositionHold(GAINS, PARAMS.mass_kg, PARAMS.gravity_m_s2, PARAMS.max_thrust_total_n)
    ph.start((0.0, 0.0, -1.0), 0.0, descend=True)
    hover = PARAMS.weight_n / PARAMS.max_thrust_total_n
    _, t = ph.update(0.002, (0.0, 0.0, -1.0), (0.0, 0.0, GAINS.land_speed_m_s), on_ground=False)
    assert t == pytest.approx(hover, rel=1e-9)               # already at 0.5 m/s down: hover thrust
    for _ in range(int(GAINS.land_spooldown_s / 0.002) + 1):
        _, t = ph.update(0.002, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), on_ground=True)
    assert t == 0.0


def test_land_detector_needs_ground_low_thrust_and_rest_for_the_trigger_time():
    ld = LandDetector(hover_thrust_n=1.5)
    assert ld.landed                                          # boots landed
    rest = (0.0, 0.0, 0.0)
    assert not ld.update(0.0, False, 1.5, rest)               # off the ground: in air at once
    assert not ld.update(0.1, True, 1.5, rest)                # ground, but carrying its weight
    assert not ld.update(0.15, True, 0.1, (0.0, 0.3, 0.0))    # ground, low thrust, but moving
    assert not ld.update(0.2, True, 0.1, rest)
    assert not ld.update(0.2 + TRIGGER_TIME_S - 0.01, True, 0.1, rest)
    assert ld.update(0.2 + TRIGGER_TIME_S, True, 0.1, rest)


def test_loiter_holds_position_in_wind_after_offboard():
    """OFFBOARD -> AUTO.LOITER in the air over a 1 m/s breeze: the vehicle stays within 15 cm of
    where it was when LOITER began (the velocity integrator takes up the drag)."""
    breeze = parse_world({"air_density_kg_m3": 1.2,
                          "wind": [{"type": "uniform", "velocity_ned_m_s": [0.0, 1.0, 0.0]}]}, "test", "breeze")
    sim = Simulator(PARAMS, breeze, seed=8)
    level = (1.0, 0.0, 0.0, 0.0)
    hover = PARAMS.weight_n / PARAMS.max_thrust_total_n
    arm_in_offboard(sim, setpoints=5)
    for _ in range(100):
        s = sim.snapshot()
        sim.set_attitude_target(level, altitude_hold_thrust(s, hover))
        for _ in range(10):
            sim.step()
    assert sim.set_mode(4, 3).accepted
    start = sim.snapshot().true_pos_ned_m
    worst = 0.0
    for _ in range(5000):                                     # 10 s
        sim.step()
        worst = max(worst, math.dist(sim.snapshot().true_pos_ned_m, start))
    assert worst < 0.15
    assert sim.armed and (sim.snapshot().main_mode, sim.snapshot().sub_mode) == (4, 3)


def test_velocity_estimate_follows_the_truth_in_the_jet():
    sim = Simulator(PARAMS, load_world("jet", seed=2), seed=2, spawn_ned_m=(0.0, -0.12, 0.0))
    level = (1.0, 0.0, 0.0, 0.0)
    hover = PARAMS.weight_n / PARAMS.max_thrust_total_n
    for _ in range(5):
        sim.set_attitude_target(level, 0.0)
        for _ in range(10):
            sim.step()
    sim.set_mode(6)
    sim.arm(True)
    errs = []
    for k in range(200):
        s = sim.snapshot()
        sim.set_attitude_target(level, altitude_hold_thrust(s, hover))
        for _ in range(10):
            sim.step()
        if k > 50:
            s = sim.snapshot()
            errs.append(math.dist(s.vel_ned_m_s, s.true_vel_ned_m_s))
    # drifting with the jet at up to ~1 m/s: the estimate stays within 3 cm/s of the truth
    assert max(errs) < 0.03
