"""Rotor vibration in the accelerometer: the sampled harmonics and broadband against the closed form
of the model (docs/physics.md "Vibration"), the switch, and what stays as it was when it is off."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl_vehicle.params import ParamsError, load_params
from sitl_vehicle.physics.sensors import RotorVibration
from sitl_vehicle.physics.wind import load_world
from sitl_vehicle.simulator import Simulator
from sitl_vehicle.wire.cli import build_parser, vehicle_params

DT = 0.002
N_STEPS = 20_000


def sinc(x: float) -> float:
    """Normalized sinc, sin(pi x) / (pi x): the gain of a mean over dt at frequency x / dt."""
    return 1.0 if x == 0.0 else math.sin(math.pi * x) / (math.pi * x)


def rotor_hz(params, thrust_n: float) -> float:
    return math.sqrt(thrust_n / params.rotor_thrust_coeff_n_s2_rad2) / (2.0 * math.pi)


def run(vib: RotorVibration, thrusts, n: int = N_STEPS) -> np.ndarray:
    return np.array([vib.sample(DT, thrusts) for _ in range(n)])


def harmonics_only(**extra):
    return load_params(overrides={"imu_vib_broadband_density_m_s2_rthz": 0.0, **extra})


@pytest.mark.parametrize("thrust_n", [0.1, 0.3777, 0.5, 1.0])
def test_one_rotor_sampled_harmonics_match_the_mean_over_the_step(thrust_n):
    p = harmonics_only()
    a = run(RotorVibration(p, seed=2), (thrust_n, 0.0, 0.0, 0.0))
    f = rotor_hz(p, thrust_n)
    a1 = p.imu_vib_imbalance_at_hover_m_s2 * thrust_n / p.hover_thrust_per_motor_n   # grows with w^2
    a2 = p.imu_vib_blade_pass_at_hover_m_s2 * thrust_n / p.hover_thrust_per_motor_n
    expected_xy = a1 / math.sqrt(2.0) * abs(sinc(f * DT))
    expected_z = a2 / math.sqrt(2.0) * abs(sinc(p.prop_blade_count * f * DT))
    rms = np.sqrt((a ** 2).mean(axis=0))
    assert rms[0] == pytest.approx(expected_xy, rel=0.02, abs=1e-4)
    assert rms[1] == pytest.approx(expected_xy, rel=0.02, abs=1e-4)
    assert rms[2] == pytest.approx(expected_z, rel=0.02, abs=1e-4)
    assert np.abs(a.mean(axis=0)).max() < 0.02 * max(a1, a2) + 1e-4


def test_hover_rotor_frequency_sits_next_to_the_sample_rate():
    """At hover a 2-inch rotor turns at ~506 Hz: one revolution per 2 ms sample plus 1 %, so the mean
    over the sample keeps ~1.1 % of the imbalance (the harmonic aliases to ~6 Hz)."""
    p = load_params()
    f_h = p.hover_rotor_speed_rad_s / (2.0 * math.pi)
    assert f_h == pytest.approx(505.8, abs=0.1)
    assert abs(sinc(f_h * DT)) == pytest.approx(0.0114, abs=0.0002)
    assert abs(f_h - 1.0 / DT) == pytest.approx(5.8, abs=0.1)


def test_imbalance_turns_with_the_rotor():
    """Rotor 1 turns counter-clockwise seen from above (FRD x towards -y): the in-plane vector's angle
    decreases; rotor 3 (clockwise) the other way. A slow rotor so that one step turns 0.1 rad."""
    p = harmonics_only()
    slow_n = (0.1 / DT) ** 2 * p.rotor_thrust_coeff_n_s2_rad2      # w dt = 0.1 rad
    for rotor, sense in ((0, -1.0), (2, +1.0)):
        thrusts = [0.0] * 4
        thrusts[rotor] = slow_n
        a = run(RotorVibration(p, seed=5), thrusts, 50)
        cross = a[:-1, 0] * a[1:, 1] - a[:-1, 1] * a[1:, 0]
        assert np.all(np.sign(cross) == sense)
        angle = np.unwrap(np.arctan2(a[:, 1], a[:, 0]))
        assert np.diff(angle).mean() == pytest.approx(sense * 0.1, rel=1e-6)


def test_broadband_scales_with_thrust_and_stops_with_the_rotors():
    p = load_params(overrides={"imu_vib_imbalance_at_hover_m_s2": 0.0, "imu_vib_blade_pass_at_hover_m_s2": 0.0})
    t_h = p.hover_thrust_per_motor_n
    nb = p.imu_vib_broadband_density_m_s2_rthz
    for scale in (1.0, 1.5):
        a = run(RotorVibration(p, seed=3), (scale * t_h,) * 4)
        assert a.std(axis=0) == pytest.approx([scale * nb / math.sqrt(DT)] * 3, rel=0.03)
    assert run(RotorVibration(p, seed=3), (0.0,) * 4, 10).tolist() == [[0.0, 0.0, 0.0]] * 10


class _Recorder:
    """Wraps the dynamics to keep the true specific force of every step."""

    def __init__(self, quad):
        self._quad = quad
        self.forces: list[tuple] = []
        self.thrusts: list[tuple] = []

    def __getattr__(self, name):
        return getattr(self._quad, name)

    def step(self, t_s, dt_s, cmd):
        info = self._quad.step(t_s, dt_s, cmd)
        self.forces.append(info.specific_force_frd_m_s2)
        self.thrusts.append(info.motor_thrust_mean_n)
        return info


def hover(params, seconds: float, seed: int = 1):
    """Take off in OFFBOARD and hold 1 m with a 50 Hz PD loop; returns (sim, recorder, accel samples of
    the last ``seconds``)."""
    from sitl_vehicle.autopilot.quat import quat_from_thrust_dir_yaw
    rec: list[_Recorder] = []
    sim = Simulator(params, load_world("still", seed=seed), seed=seed,
                    wrap_dynamics=lambda q: rec.append(_Recorder(q)) or rec[0])
    target = (0.0, 0.0, -1.0)

    def setpoint():
        s = sim.snapshot()
        a = [6.0 * (t - x) - 4.0 * v for t, x, v in zip(target, s.pos_ned_m, s.vel_ned_m_s)]
        f = (params.mass_kg * a[0], params.mass_kg * a[1], params.mass_kg * (a[2] - params.gravity_m_s2))
        n = math.sqrt(sum(c * c for c in f))
        sim.set_attitude_target(quat_from_thrust_dir_yaw(tuple(c / n for c in f), 0.0),
                                min(n / params.max_thrust_total_n, 1.0))

    for _ in range(10):                       # the offboard signal PX4 wants before OFFBOARD
        sim.set_attitude_target((1.0, 0.0, 0.0, 0.0), 0.0)
        for _ in range(10):
            sim.step()
    assert sim.set_mode(6).accepted and sim.arm(True).accepted
    accel = []
    settle = 150 * 10
    total = settle + int(round(seconds / DT))
    for k in range(total):
        if k % 10 == 0:
            setpoint()
        sim.step()
        if k >= settle:
            accel.append(sim.snapshot().accel_frd_m_s2)
    return sim, rec[0], np.array(accel)


def test_hover_accelerometer_rms_is_the_configured_level():
    """Closed-loop hover: what the accelerometer adds to the true specific force is the IMU noise
    plus the vibration's closed form (broadband + the four rotors' sampled harmonics at their speeds)."""
    p = load_params(overrides={"imu_vibration_enabled": True})
    seconds = 20.0
    sim, rec, accel = hover(p, seconds)
    n = len(accel)
    f_true = np.array(rec.forces[-n:])
    thrust = np.array(rec.thrusts[-n:]).mean(axis=0)
    resid = accel - f_true
    t_h = p.hover_thrust_per_motor_n
    var_xy = var_z = (p.imu_accel_noise_density_m_s2_rthz ** 2
                      + (p.imu_vib_broadband_density_m_s2_rthz * thrust.sum() / (4 * t_h)) ** 2) / DT
    for t in thrust:
        f = rotor_hz(p, t)
        var_xy += 0.5 * (p.imu_vib_imbalance_at_hover_m_s2 * t / t_h * sinc(f * DT)) ** 2
        var_z += 0.5 * (p.imu_vib_blade_pass_at_hover_m_s2 * t / t_h * sinc(2 * f * DT)) ** 2
    expected = np.sqrt([var_xy, var_xy, var_z])
    assert resid.std(axis=0) == pytest.approx(expected, rel=0.03)
    assert expected[0] == pytest.approx(0.79, abs=0.01)       # the documented hover figure
    assert abs(sim.snapshot().pos_ned_m[2] + 1.0) < 0.05      # and it still hovers


def test_off_is_todays_accelerometer_and_on_leaves_the_imu_noise_alone():
    assert load_params().imu_vibration_enabled is True          # the packaged default
    base = load_params(overrides={"imu_vibration_enabled": False})
    off = load_params(overrides={"imu_vibration_enabled": False, "imu_vib_imbalance_at_hover_m_s2": 3.0,
                                 "imu_vib_broadband_density_m_s2_rthz": 1.0})
    a_base = hover(base, 2.0)[2]
    a_off = hover(off, 2.0)[2]
    assert np.array_equal(a_base, a_off)                        # the amplitudes do nothing while switched off
    # disarmed on the ground the rotors stand still: vibration on reads exactly what off reads
    on = load_params(overrides={"imu_vibration_enabled": True})
    sims = [Simulator(p, load_world("still", seed=4), seed=4) for p in (base, on)]
    reads = [[], []]
    for _ in range(500):
        for sim, out in zip(sims, reads):
            sim.step()
            out.append(sim.snapshot().accel_frd_m_s2)
    assert reads[0] == reads[1]


def test_switch_in_the_parameter_file_and_on_the_command_line(tmp_path):
    f = tmp_path / "vib.yaml"
    f.write_text("imu_vibration_enabled: true\nprop_blade_count: 3\n")
    p = load_params(str(f))
    assert p.imu_vibration_enabled is True and p.prop_blade_count == 3
    parser = build_parser()
    assert vehicle_params(parser.parse_args([])).imu_vibration_enabled is True
    assert vehicle_params(parser.parse_args(["--no-vibration"])).imu_vibration_enabled is False
    assert vehicle_params(parser.parse_args(["--params", str(f), "--no-vibration"])).imu_vibration_enabled is False
    assert vehicle_params(parser.parse_args(["--params", str(f)])).imu_vibration_enabled is True


@pytest.mark.parametrize("text, key", [
    ("imu_vibration_enabled: 1\n", "imu_vibration_enabled"),
    ("imu_vibration_enabled: yes please\n", "imu_vibration_enabled"),
    ("prop_blade_count: 2.5\n", "prop_blade_count"),
    ("prop_blade_count: 0\n", "prop_blade_count"),
    ("imu_vib_imbalance_at_hover_m_s2: -1\n", "imu_vib_imbalance_at_hover_m_s2"),
])
def test_bad_vibration_entries_name_the_key(tmp_path, text, key):
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    with pytest.raises(ParamsError) as ei:
        load_params(str(f))
    assert ei.value.key == key
