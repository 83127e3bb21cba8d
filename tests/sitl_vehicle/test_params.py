"""VehicleParams / load_params: Table I defaults, PX4 quad-X layout, documented derivations, errors."""

import math

import pytest
import yaml

from sitl_vehicle.params import DEFAULT_PARAMS_PATH, ParamsError, VehicleParams, load_params


def test_table_one_defaults():
    p = load_params()
    assert p.mass_kg == 0.154
    assert p.arm_length_m == 0.0585
    assert p.prop_diameter_m == 0.0508
    assert p.max_thrust_total_n == 4.6
    assert p.gravity_m_s2 == 9.81


def test_derived_thrusts():
    p = load_params()
    assert p.max_thrust_per_motor_n == pytest.approx(4.6 / 4)
    assert p.hover_thrust_per_motor_n == pytest.approx(0.154 * 9.81 / 4)
    # Thrust-to-weight about 3: a sane small quadrotor.
    assert 2.5 < p.max_thrust_total_n / p.weight_n < 3.5


def test_px4_quad_x_layout_and_spin():
    p = load_params()
    pos = p.rotor_positions_frd_m
    a = 0.0585 / math.sqrt(2.0)
    # PX4 quad X: 1 front-right, 2 rear-left, 3 front-left, 4 rear-right (x forward, y right).
    expected = [(a, a), (-a, -a), (a, -a), (-a, a)]
    for (x, y, z), (ex, ey) in zip(pos, expected):
        assert x == pytest.approx(ex, abs=1e-12)
        assert y == pytest.approx(ey, abs=1e-12)
        assert z == p.rotor_plane_z_frd_m
        assert math.hypot(x, y) == pytest.approx(0.0585)
    # 1 FR CCW, 2 RL CCW, 3 FL CW, 4 RR CW; +1 = CCW seen from above.
    assert p.rotor_spin_dirs == (1, 1, -1, -1)


def test_every_packaged_entry_has_value_unit_source():
    with open(DEFAULT_PARAMS_PATH) as fh:
        raw = yaml.safe_load(fh)
    fields = set(VehicleParams.__dataclass_fields__)
    assert set(raw) == fields
    for key, entry in raw.items():
        assert set(entry) == {"value", "unit", "source"}, key
        assert entry["unit"] and entry["source"], key


def test_values_follow_their_documented_derivation():
    """docs/physics.md derives these from Crazyflie values; the file must agree with the formula."""
    p = load_params()
    d_cf, d = 0.045, p.prop_diameter_m          # Crazyflie 2.x prop diameter vs ours
    assert p.rotor_thrust_coeff_n_s2_rad2 == pytest.approx(2.3e-8 * (d / d_cf) ** 4, rel=0.01)
    assert p.rotor_drag_coeff_kg_rad == pytest.approx(1.02506e-6 * (d / d_cf) ** 3, rel=0.01)
    assert p.rotor_inflow_coeff_kg_rad == pytest.approx(7.553e-7 * (d / d_cf) ** 3, rel=0.01)
    # Inertia: mean Crazyflie ratio J / (m L^2) (RotorPy 0.258/0.521, RotorS 0.313/0.553).
    ml2 = p.mass_kg * p.arm_length_m ** 2
    assert p.inertia_kg_m2[0] == pytest.approx(0.286 * ml2, rel=0.03)
    assert p.inertia_kg_m2[2] == pytest.approx(0.537 * ml2, rel=0.03)
    # Yaw moment: momentum theory, Q/T = v_h / (FM Omega_h), FM = 0.5.
    t_h = p.hover_thrust_per_motor_n
    v_h = math.sqrt(t_h / (2 * 1.204 * p.prop_disk_area_m2))
    omega_h = math.sqrt(t_h / p.rotor_thrust_coeff_n_s2_rad2)
    assert p.yaw_moment_coeff_m == pytest.approx(v_h / (0.5 * omega_h), rel=0.03)


def test_user_file_overrides_subset_in_both_forms(tmp_path):
    f = tmp_path / "mine.yaml"
    f.write_text("mass_kg: 0.2\nmotor_time_constant_s: {value: 0.03, unit: s, source: bench test}\n"
                 "inertia_kg_m2: [2.0e-4, 2.0e-4, 3.0e-4]\n")
    p = load_params(str(f))
    assert p.mass_kg == 0.2
    assert p.motor_time_constant_s == 0.03
    assert p.inertia_kg_m2 == (2e-4, 2e-4, 3e-4)
    assert p.arm_length_m == 0.0585          # untouched keys keep the packaged value


def test_overrides_dict_and_yaml_exponent_without_dot(tmp_path):
    f = tmp_path / "exp.yaml"
    f.write_text("rotor_drag_coeff_kg_rad: 1e-6\n")
    p = load_params(str(f), overrides={"mass_kg": 0.16})
    assert p.rotor_drag_coeff_kg_rad == 1e-6
    assert p.mass_kg == 0.16


@pytest.mark.parametrize(
    "text, key",
    [
        ("mass_g: 154\n", "mass_g"),                            # unknown key
        ("mass_kg: heavy\n", "mass_kg"),                        # wrong type
        ("mass_kg: true\n", "mass_kg"),                         # bool is not a number
        ("mass_kg: -0.1\n", "mass_kg"),                         # out of range
        ("inertia_kg_m2: [1.0e-4, 1.0e-4]\n", "inertia_kg_m2"),  # wrong length
        ("rotor_drag_coeff_kg_rad: -1.0e-6\n", "rotor_drag_coeff_kg_rad"),
        ("mass_kg: {value: 0.1, units: kg}\n", "mass_kg.units"),  # unknown entry key
        ("max_thrust_total_n: 1.0\n", "max_thrust_total_n"),    # cannot hover
    ],
)
def test_bad_user_file_names_file_and_key(tmp_path, text, key):
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    with pytest.raises(ParamsError) as ei:
        load_params(str(f))
    assert ei.value.file == str(f)
    assert ei.value.key == key
    assert str(ei.value).startswith(f"{f}: {key}: ")


def test_bad_override_and_missing_file(tmp_path):
    with pytest.raises(ParamsError) as ei:
        load_params(overrides={"arm_length_m": float("nan")})
    assert ei.value.file == "overrides" and ei.value.key == "arm_length_m"
    with pytest.raises(ParamsError) as ei:
        load_params(str(tmp_path / "nope.yaml"))
    assert "cannot read" in ei.value.problem
