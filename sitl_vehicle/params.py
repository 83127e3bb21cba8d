"""Physical parameters of the simulated quadrotor, loaded from one YAML file with unit and source.

The packaged file ``sitl_vehicle/vehicle_params.yaml`` holds every constant (paper Table I plus
the values derived in docs/physics.md). A user file (``sitl --params FILE``) and an ``overrides``
dict may replace any subset of them. Rotor layout and numbering follow PX4's quad X.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
from dataclasses import dataclass
from typing import Any, Mapping

import yaml

from windback_schema import FILE_KEY, SchemaError

DEFAULT_PARAMS_PATH = os.path.join(os.path.dirname(os.path.abspath(__file__)), "vehicle_params.yaml")
AIRFRAMES_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "airframes")


def airframe_names() -> list[str]:
    """The packaged airframe files (``sitl_vehicle/airframes/*.yaml``) by name."""
    try:
        return sorted(f[:-5] for f in os.listdir(AIRFRAMES_DIR) if f.endswith(".yaml"))
    except OSError:
        return []


def resolve_params_path(name_or_path: str) -> str:
    """A packaged airframe name (``iris``) to its file; anything else is a path, unchanged."""
    if os.sep not in name_or_path and not name_or_path.endswith((".yaml", ".yml")) \
            and name_or_path in airframe_names():
        return os.path.join(AIRFRAMES_DIR, name_or_path + ".yaml")
    return name_or_path

# PX4 quad X (ROTOR_CONFIG / CA_ROTOR*): motor i at (cos a, sin a) * arm in body FRD (x forward,
# y right), a = 45 deg, 225 deg, -45 deg, 135 deg for motors 1..4 (front-right, rear-left,
# front-left, rear-right). +1 = counter-clockwise seen from above (PX4 "CCW"), -1 = clockwise.
_ROTOR_ANGLES_DEG = (45.0, -135.0, -45.0, 135.0)
ROTOR_SPIN_DIRS = (1, 1, -1, -1)
ROTOR_NAMES = ("front_right", "rear_left", "front_left", "rear_right")


class ParamsError(SchemaError):
    """A parameter file or override is invalid. ``str()`` reads ``FILE: KEY: problem``
    (``FILE: problem`` for the whole file's, key :data:`FILE_KEY`), as every file's error does."""

    @property
    def file(self) -> str:
        """The parameter file, as the message names it."""
        return self.path


@dataclass(frozen=True)
class VehicleParams:
    """Constants of the simulated vehicle. SI units; the unit is part of each name.

    Frames: body FRD (x forward, y right, z down). Rotor numbering and spin directions as PX4
    quad X. See docs/physics.md for the source or derivation of every value.
    """

    mass_kg: float                      # paper Table I: 0.154
    arm_length_m: float                 # paper Table I: 0.0585, centre of mass to rotor axis
    prop_diameter_m: float              # paper Table I: 0.0508
    max_thrust_total_n: float           # paper Table I: 4.6, sum of the four motors' limits
    inertia_kg_m2: tuple[float, float, float]   # principal Jxx, Jyy, Jzz, FRD
    motor_time_constant_s: float        # first-order lag of each motor's thrust
    yaw_moment_coeff_m: float           # reaction torque per newton of thrust, N m / N
    rotor_thrust_coeff_n_s2_rad2: float  # thrust = k * rotor_speed^2 (only used for rotor speed)
    rotor_drag_coeff_kg_rad: float      # in-plane rotor drag = -k * rotor_speed * in-plane air speed
    rotor_inflow_coeff_kg_rad: float    # axial force = -k * rotor_speed * axial air speed
    rotor_plane_z_frd_m: float          # rotor plane height vs centre of mass (FRD z, < 0 above)
    body_drag_coeff: float              # parasitic drag coefficient Cd (dimensionless)
    body_area_frd_m2: tuple[float, float, float]  # projected area normal to body x, y, z
    imu_accel_noise_density_m_s2_rthz: float
    imu_accel_bias_random_walk_m_s3_rthz: float
    imu_accel_bias_correlation_time_s: float
    imu_gyro_noise_density_rad_s_rthz: float
    imu_gyro_bias_random_walk_rad_s2_rthz: float
    imu_gyro_bias_correlation_time_s: float
    mocap_pos_noise_m: float            # standard deviation per axis
    mocap_att_noise_deg: float          # standard deviation per axis of a small rotation
    mocap_rate_hz: float
    prop_blade_count: int               # blades per propeller: the blade-pass harmonic is this x the rotor frequency
    imu_vibration_enabled: bool         # rotor vibration in the accelerometer on/off (docs/physics.md "Vibration")
    imu_vib_imbalance_at_hover_m_s2: float    # per rotor: once-per-revolution in-plane acceleration amplitude at hover
    imu_vib_blade_pass_at_hover_m_s2: float   # per rotor: blade-pass axial acceleration amplitude at hover
    imu_vib_broadband_density_m_s2_rthz: float  # broadband vibration per axis at hover thrust (scales with thrust)
    gravity_m_s2: float = 9.81
    # Explicit rotor hub positions (x, y) in body FRD, m, PX4 order; empty: the symmetric quad X
    # of arm_length_m (an airframe whose arms are not at 45 degrees, e.g. the 3DR Iris, sets it).
    rotor_layout_xy_frd_m: tuple[tuple[float, float], ...] = ()
    # How a firmware's normalized motor output u (0..1) becomes a rotor speed (sitl --firmware only,
    # docs/physics.md "Firmware actuator outputs"): w = u * motor_cmd_speed_scale_rad_s +
    # motor_armed_idle_speed_rad_s while armed, clipped to the speed of max thrust; 0 disarmed.
    # A scale of 0 means "the speed of max thrust", sqrt(T_max / 4 / k_eta).
    motor_cmd_speed_scale_rad_s: float = 0.0
    motor_armed_idle_speed_rad_s: float = 0.0
    # Sensors a firmware needs besides the IMU (sitl --firmware only): white noise on the
    # barometer's pressure and on each magnetometer axis. A firmware rejects a sensor whose
    # readings repeat exactly (PX4: "STALE"), so neither may be zero there.
    baro_noise_pa: float = 1.0
    mag_noise_density_gauss_rthz: float = 4.0e-4

    # ---- derived -------------------------------------------------------------------------
    @property
    def max_thrust_per_motor_n(self) -> float:
        """Thrust limit of one motor, N: max_thrust_total_n / 4."""
        return self.max_thrust_total_n / 4.0

    @property
    def hover_thrust_per_motor_n(self) -> float:
        """Thrust per motor that balances the weight, N: m g / 4."""
        return self.mass_kg * self.gravity_m_s2 / 4.0

    @property
    def weight_n(self) -> float:
        """m g, N."""
        return self.mass_kg * self.gravity_m_s2

    @property
    def rotor_positions_frd_m(self) -> tuple[tuple[float, float, float], ...]:
        """Rotor hub positions (x, y, z) in body FRD relative to the centre of mass, PX4 order 1..4:
        ``rotor_layout_xy_frd_m`` where given, else the symmetric quad X of ``arm_length_m``."""
        if self.rotor_layout_xy_frd_m:
            return tuple((float(x), float(y), self.rotor_plane_z_frd_m) for x, y in self.rotor_layout_xy_frd_m)
        return tuple(
            (
                self.arm_length_m * math.cos(math.radians(a)),
                self.arm_length_m * math.sin(math.radians(a)),
                self.rotor_plane_z_frd_m,
            )
            for a in _ROTOR_ANGLES_DEG
        )

    @property
    def rotor_spin_dirs(self) -> tuple[int, int, int, int]:
        """+1 = counter-clockwise seen from above (PX4 CCW), -1 = clockwise; PX4 quad X: 1 FR CCW,
        2 RL CCW, 3 FL CW, 4 RR CW. A CCW rotor's reaction yaws the body clockwise seen from above,
        i.e. +z FRD: yaw torque_i = spin_dir_i * yaw_moment_coeff_m * thrust_i."""
        return ROTOR_SPIN_DIRS

    @property
    def hover_rotor_speed_rad_s(self) -> float:
        """Rotor speed at hover, rad/s: sqrt((m g / 4) / k_eta) (docs/physics.md "Rotor speed")."""
        return math.sqrt(self.hover_thrust_per_motor_n / self.rotor_thrust_coeff_n_s2_rad2)

    @property
    def max_rotor_speed_rad_s(self) -> float:
        """Rotor speed of a motor's maximum thrust, rad/s: sqrt((T_max / 4) / k_eta)."""
        return math.sqrt(self.max_thrust_per_motor_n / self.rotor_thrust_coeff_n_s2_rad2)

    @property
    def prop_disk_area_m2(self) -> float:
        """Area of one rotor disk, m^2."""
        return math.pi * 0.25 * self.prop_diameter_m ** 2

    def as_dict(self) -> dict[str, Any]:
        """Field name -> value (tuples kept), for parameter listings."""
        return dataclasses.asdict(self)


# ---- loading ---------------------------------------------------------------------------------

_FIELDS = {f.name: f for f in dataclasses.fields(VehicleParams)}
_VECTOR_KEYS = {"inertia_kg_m2", "body_area_frd_m2"}
_LAYOUT_KEYS = {"rotor_layout_xy_frd_m"}
_BOOL_KEYS = {"imu_vibration_enabled"}
_INT_KEYS = {"prop_blade_count"}
# Keys that must be strictly positive; everything else only finite (rotor_plane_z_frd_m may be < 0,
# drag/inflow/noise coefficients may be 0 to switch an effect off).
_POSITIVE_KEYS = {
    "mass_kg", "arm_length_m", "prop_diameter_m", "max_thrust_total_n", "motor_time_constant_s",
    "rotor_thrust_coeff_n_s2_rad2", "gravity_m_s2", "inertia_kg_m2", "mocap_rate_hz",
    "imu_accel_bias_correlation_time_s", "imu_gyro_bias_correlation_time_s", "prop_blade_count",
}
_NONNEGATIVE_KEYS = set(_FIELDS) - _POSITIVE_KEYS - _BOOL_KEYS - _LAYOUT_KEYS - {"rotor_plane_z_frd_m"}
_ENTRY_KEYS = {"value", "unit", "source"}


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _check_value(file: str, key: str, raw: Any) -> Any:
    """Validate one value for ``key``; return float, tuple of 3 floats, bool or int."""
    if key in _BOOL_KEYS:
        if not isinstance(raw, bool):
            raise ParamsError(file, key, f"must be true or false, got {raw!r}")
        return raw
    if key in _LAYOUT_KEYS:
        return _check_layout(file, key, raw)
    if key in _INT_KEYS:
        if not (_is_number(raw) and float(raw).is_integer() and raw >= 1):
            raise ParamsError(file, key, f"must be a whole number >= 1, got {raw!r}")
        return int(raw)
    if key in _VECTOR_KEYS:
        if not isinstance(raw, (list, tuple)) or len(raw) != 3 or not all(_is_number(v) for v in raw):
            raise ParamsError(file, key, f"must be a list of 3 numbers, got {raw!r}")
        values = tuple(float(v) for v in raw)
    else:
        if not _is_number(raw):
            raise ParamsError(file, key, f"must be a number, got {raw!r}")
        values = (float(raw),)
    for v in values:
        if not math.isfinite(v):
            raise ParamsError(file, key, f"must be finite, got {raw!r}")
        if key in _POSITIVE_KEYS and v <= 0.0:
            raise ParamsError(file, key, f"must be > 0, got {raw!r}")
        if key in _NONNEGATIVE_KEYS and v < 0.0:
            raise ParamsError(file, key, f"must be >= 0, got {raw!r}")
    return values if key in _VECTOR_KEYS else values[0]


def _check_layout(file: str, key: str, raw: Any) -> tuple[tuple[float, float], ...]:
    """Four finite (x, y) pairs, or an empty list (the symmetric layout)."""
    if isinstance(raw, (list, tuple)) and len(raw) == 0:
        return ()
    ok = (isinstance(raw, (list, tuple)) and len(raw) == 4
          and all(isinstance(r, (list, tuple)) and len(r) == 2 and all(_is_number(v) for v in r) for r in raw))
    if not ok:
        raise ParamsError(file, key, f"must be 4 [x, y] pairs (m, body FRD, PX4 order) or [], got {raw!r}")
    pairs = tuple((float(r[0]), float(r[1])) for r in raw)
    if not all(math.isfinite(v) for r in pairs for v in r):
        raise ParamsError(file, key, f"must be finite, got {raw!r}")
    if any(math.hypot(x, y) <= 0.0 for x, y in pairs):
        raise ParamsError(file, key, f"a rotor cannot sit on the centre of mass, got {raw!r}")
    return pairs


def _read_entries(file: str, data: Any, require_form: bool) -> dict[str, Any]:
    """Parse a mapping of key -> {value, unit, source} (or key -> value unless ``require_form``)."""
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ParamsError(file, "<top level>", "must be a mapping of parameter name to entry")
    out: dict[str, Any] = {}
    for key, entry in data.items():
        if not isinstance(key, str) or key not in _FIELDS:
            raise ParamsError(file, str(key), "unknown parameter (known: " + ", ".join(sorted(_FIELDS)) + ")")
        if isinstance(entry, Mapping):
            extra = set(entry) - _ENTRY_KEYS
            if extra:
                raise ParamsError(file, f"{key}.{sorted(map(str, extra))[0]}", "unknown entry key (allowed: value, unit, source)")
            if "value" not in entry:
                raise ParamsError(file, f"{key}.value", "missing")
            if require_form:
                for k in ("unit", "source"):
                    if not isinstance(entry.get(k), str) or not entry.get(k):
                        raise ParamsError(file, f"{key}.{k}", "missing (every packaged parameter has a unit and a source)")
            raw = entry["value"]
        else:
            if require_form:
                raise ParamsError(file, key, "must be a mapping {value, unit, source}")
            raw = entry
        out[key] = _check_value(file, key, raw)
    return out


class YamlLoader(yaml.SafeLoader):
    """SafeLoader that also reads ``1e-4`` as a float (YAML 1.2; PyYAML's 1.1 rules need ``1.0e-4``)."""


YamlLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                    |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
                    |[-+]?\.(?:inf|Inf|INF)
                    |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."),
)


def _load_yaml(file: str) -> Any:
    try:
        with open(file, "r", encoding="utf-8") as fh:
            return yaml.load(fh, Loader=YamlLoader)
    except OSError as exc:
        raise ParamsError(file, FILE_KEY, f"cannot read: {exc.strerror or exc}") from exc
    except yaml.YAMLError as exc:
        raise ParamsError(file, FILE_KEY, f"not valid YAML: {exc}") from exc


def load_params(path: str | None = None, overrides: Mapping[str, Any] | None = None) -> VehicleParams:
    """Load the vehicle parameters.

    Reads the packaged ``vehicle_params.yaml`` (every field required, each entry
    ``{value, unit, source}``), then applies the user file ``path`` (any subset of the keys, as
    ``{value, unit, source}`` entries or plain ``key: value``), then ``overrides``
    (key -> value). Unknown keys, wrong types, non-finite or out-of-range values raise
    ``ParamsError(file, key, problem)``; ``file`` is ``"overrides"`` for the dict.
    """
    values = _read_entries(DEFAULT_PARAMS_PATH, _load_yaml(DEFAULT_PARAMS_PATH), require_form=True)
    for name, field in _FIELDS.items():
        if name not in values and field.default is dataclasses.MISSING:
            raise ParamsError(DEFAULT_PARAMS_PATH, name, "missing")
    if path is not None:
        values.update(_read_entries(path, _load_yaml(path), require_form=False))
    if overrides:
        values.update(_read_entries("overrides", dict(overrides), require_form=False))
    params = VehicleParams(**values)
    _check_consistency(path or DEFAULT_PARAMS_PATH, params)
    return params


def _check_consistency(file: str, p: VehicleParams) -> None:
    """Cross-field checks: the vehicle must be able to hover."""
    if p.max_thrust_total_n <= p.weight_n:
        raise ParamsError(file, "max_thrust_total_n",
                          f"must exceed the weight m g = {p.weight_n:.3f} N to hover, got {p.max_thrust_total_n}")
