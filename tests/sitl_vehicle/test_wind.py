"""Wind worlds: jet model against its closed forms, blocked sector, Dryden statistics, time
profiles, validation errors, determinism, and the WindField contract for every component."""

import inspect
import math

import numpy as np
import pytest

from sitl_vehicle.physics import wind as wind_mod
from sitl_vehicle.physics.wind import (DrydenWind, RoundJet, TimeProfile, UniformWind, WindField, WindSum,
                                       WorldError, load_world, world_names)

DT = 0.002
B, S = 5.8, 0.094          # Hussein, Capp & George 1994 (LDA): decay constant, spread rate


def speed(v):
    return math.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2)


def write(tmp_path, text, name="w.yaml"):
    f = tmp_path / name
    f.write_text(text)
    return str(f)


# ---- packaged worlds -----------------------------------------------------------------------------

def test_packaged_worlds_load():
    assert {"still", "jet", "complex", "unsteady_jet"} <= set(world_names())
    for name in world_names():
        w = load_world(name, seed=1)
        assert w.name == name and w.air_density_kg_m3 == pytest.approx(1.204)
        assert speed(w.wind.velocity_ned_m_s(0.0, (0.0, 0.0, -1.0))) < 20.0
    assert load_world("still").wind.velocity_ned_m_s(3.0, (0.0, 0.0, -1.0)) == (0.0, 0.0, 0.0)


def test_jet_world_gives_six_m_s_30_cm_from_the_exit_on_the_default_route():
    w = load_world("jet", seed=0)
    jet = w.wind.components[0]
    # The route A=[0,-1.25,-1] -> B=[0,1.25,-1] crosses the axis at [0, 0, -1], 0.30 m from the exit.
    p = (0.0, 0.0, -1.0)
    x = sum((p[i] - jet.exit_center[i]) * jet.direction[i] for i in range(3))
    assert x == pytest.approx(0.30)
    assert jet.mean_speed_m_s(0.30, 0.0) == pytest.approx(6.0, rel=0.10)
    # The time average of the turbulent wind there is also ~6 m/s, blowing north (across the route).
    acc = [0.0, 0.0, 0.0]
    n = 5000
    for k in range(n):
        v = w.wind.velocity_ned_m_s(k * DT, p)
        acc = [a + b / n for a, b in zip(acc, v)]
        w.wind.advance(k * DT, DT)
    assert acc[0] == pytest.approx(6.0, rel=0.10)
    assert abs(acc[1]) < 0.3 and abs(acc[2]) < 0.3
    # Behind the exit plane there is no jet.
    assert w.wind.velocity_ned_m_s(0.0, (-0.35, 0.0, -1.0)) == (0.0, 0.0, 0.0)


def half_width_numeric(jet, x):
    uc = jet.mean_speed_m_s(x, 0.0)
    lo, hi = 0.0, 2.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if jet.mean_speed_m_s(x, mid) > 0.5 * uc:
            lo = mid
        else:
            hi = mid
    return lo


def test_far_field_decay_and_spread_follow_the_closed_forms():
    D, U0 = 0.15, 6.0
    jet = RoundJet((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), D, U0)
    x0 = 6 * D - B * D                        # virtual origin from continuity at the core end
    for x in (1.2, 2.0, 3.0):
        assert jet.centreline_speed_m_s(x) == pytest.approx(U0 * B * D / (x - x0), rel=1e-9)
        assert half_width_numeric(jet, x) == pytest.approx(S * (x - x0), rel=1e-6)
    # Half-width grows linearly: d r_half / dx = S beyond the core.
    r1, r2 = half_width_numeric(jet, 1.5), half_width_numeric(jet, 3.0)
    assert (r2 - r1) / 1.5 == pytest.approx(S, rel=1e-6)
    # Gaussian profile: at r = r_half the speed is half, at 2 r_half 1/16.
    rh = S * (2.0 - x0)
    assert jet.mean_speed_m_s(2.0, 2 * rh) / jet.centreline_speed_m_s(2.0) == pytest.approx(2.0 ** -4, rel=1e-9)


def test_near_field_core_and_continuity():
    D, U0 = 0.15, 6.0
    jet = RoundJet((0.0, 0.0, 0.0), (0.0, 0.0, -1.0), D, U0)     # vertical jet works too
    xp = 6 * D
    for x in (0.01, 0.3, 0.6, xp - 1e-6):
        assert jet.centreline_speed_m_s(x) == pytest.approx(U0)
    # Top-hat core of radius R (1 - x/x_p) at the exit speed; shear layer outside it.
    assert jet.mean_speed_m_s(0.3, 0.5 * D * (1 - 0.3 / xp) - 1e-6) == U0
    assert jet.mean_speed_m_s(0.3, 0.2) < 0.05 * U0
    # Continuous through the end of the core, at and off the axis.
    for r in (0.0, 0.05, 0.1):
        assert jet.mean_speed_m_s(xp - 1e-9, r) == pytest.approx(jet.mean_speed_m_s(xp + 1e-9, r), rel=1e-6)
    # The shear layer stays centred near the nozzle lip: half speed at r ~ D/2 through the core
    # (the exit edge is sharp, the layer grows into both the core and the ambient air).
    for x in (1e-4, 0.3, 0.6, xp - 1e-6):
        rh = half_width_numeric(jet, x)
        assert rh == pytest.approx(jet.half_width_m(x), rel=1e-6)
        assert rh == pytest.approx(0.5 * D, rel=0.1)
    # ... while the edge thickens: 10 %-90 % width grows with x.
    def edge_width(x):
        lo = next(r for r in np.linspace(0, 0.3, 30001) if jet.mean_speed_m_s(x, r) < 0.9 * U0)
        hi = next(r for r in np.linspace(0, 0.3, 30001) if jet.mean_speed_m_s(x, r) < 0.1 * U0)
        return hi - lo
    assert edge_width(0.05) < edge_width(0.3) < edge_width(0.6)


def test_blocked_sector_lowers_the_speed_there_only():
    w = load_world("complex")
    jet = w.wind.components[0]
    assert jet.blocked_sector_deg == (45.0, 135.0)
    open_jet = RoundJet(jet.exit_center, jet.direction, jet.exit_diameter_m, jet.exit_speed_m_s)
    # For a north-pointing jet the angle reference is down (0 deg); 90 deg = west, 270 deg = east.
    assert jet.angle_ref_e1 == pytest.approx((0.0, 0.0, 1.0))
    assert jet.angle_ref_e2 == pytest.approx((0.0, -1.0, 0.0))
    west, east = (0.0, -0.04, -1.0), (0.0, 0.04, -1.0)
    u_w = speed(jet.velocity_ned_m_s(0.0, west)) / (1 + 0.07 * 3)   # bound out the turbulence
    assert speed(jet.velocity_ned_m_s(0.0, west)) < 0.2 * speed(open_jet.velocity_ned_m_s(0.0, west))
    assert u_w < 0.2 * 6.0
    assert jet.mean_speed_m_s(0.3, 0.04, math.radians(270)) == pytest.approx(6.0)
    assert jet.mean_speed_m_s(0.3, 0.04, math.radians(90)) < 0.2 * 6.0
    # On the axis a quarter of the exit is missing: 3/4 of the open-jet speed.
    assert jet.mean_speed_m_s(0.3, 0.0) == pytest.approx(0.75 * 6.0)
    # Far downstream the jet is axisymmetric again with 3/4 of the momentum: sqrt(3/4) of the speed.
    x = 2.5
    for ang in (0.0, 1.5, 3.0, 4.5):
        assert jet.mean_speed_m_s(x, 0.1, ang) == pytest.approx(math.sqrt(0.75) * open_jet.mean_speed_m_s(x, 0.1))


def test_time_profiles():
    assert TimeProfile().scale(12.0) == 1.0
    step = TimeProfile(kind="step", at_s=36.0, scale_after=0.3)
    assert step.scale(35.999) == 1.0 and step.scale(36.0) == 0.3
    ramp = TimeProfile(kind="ramp", from_s=10.0, to_s=20.0, scale_after=0.5)
    assert (ramp.scale(5.0), ramp.scale(15.0), ramp.scale(25.0)) == (1.0, 0.75, 0.5)
    sine = TimeProfile(kind="sine", period_s=4.0, amplitude=0.2)
    assert sine.scale(1.0) == pytest.approx(1.2) and sine.scale(3.0) == pytest.approx(0.8)
    assert sine.scale(2.0) == pytest.approx(1.0)


def test_time_profile_through_a_world_file(tmp_path):
    f = write(tmp_path, """
air_density_kg_m3: 1.2
wind:
  - type: uniform
    velocity_ned_m_s: [2.0, 0.0, 0.0]
    time_profile: {kind: ramp, from_s: 1.0, to_s: 3.0, scale_after: 0.0}
  - type: uniform
    velocity_ned_m_s: [0.0, 1.0, 0.0]
    time_profile: {kind: sine, period_s: 2.0, amplitude: 0.5}
""")
    w = load_world(f)
    assert w.wind.velocity_ned_m_s(0.5, (0, 0, 0)) == pytest.approx((2.0, 1.0 + 0.5 * math.sin(math.pi * 0.5), 0.0))
    assert w.wind.velocity_ned_m_s(2.0, (0, 0, 0)) == pytest.approx((1.0, 1.0, 0.0), abs=1e-12)
    assert w.wind.velocity_ned_m_s(4.0, (0, 0, 0)) == pytest.approx((0.0, 1.0, 0.0), abs=1e-12)


def test_unsteady_jet_drops_to_thirty_percent_in_the_hold():
    w = load_world("unsteady_jet")
    jet = w.wind.components[0]
    assert jet.time_profile.kind == "step"
    at = jet.time_profile.at_s
    # Default mission spawned below A: takeoff 5.6 s, outbound 2.5 m at 0.1 m/s 25.1 s, hold 2 s
    # -> hold 30.7-32.7 s after arming, plus ~0.56 s of streaming/mode/arm before: 31.3-33.3 s.
    assert 31.3 < at < 33.3
    before = speed(w.wind.velocity_ned_m_s(at - 1.0, (0.0, 0.0, -1.0)))
    after = speed(w.wind.velocity_ned_m_s(at + 1.0, (0.0, 0.0, -1.0)))
    assert after == pytest.approx(0.3 * before)


def dryden_run(w, n):
    comp = w.wind.components[0]
    out = np.empty((n, 3))
    for k in range(n):
        comp.advance(k * DT, DT)
        out[k] = comp.gust_ned_m_s()
    return comp, out


def test_dryden_low_altitude_intensities_and_statistics(tmp_path):
    f = write(tmp_path, """
air_density_kg_m3: 1.2
wind:
  - type: dryden
    mean_wind_ned_m_s: [3.0, 0.0, 0.0]
    intensity_m_s: 0.3
    scale_length_m: 1.0
    reference_speed_m_s: 20.0   # short time constants so a short run holds many correlation times
""")
    w = load_world(f, seed=7)
    comp = w.wind.components[0]
    # MIL-F-8785C low altitude, h = L_w = 1 m = 3.281 ft.
    h_ft = 1.0 / 0.3048
    k = 0.177 + 0.000823 * h_ft
    assert comp.sigma_m_s == pytest.approx((0.3 / k ** 0.4, 0.3 / k ** 0.4, 0.3))
    assert comp.scale_lengths_m[0] == pytest.approx(1.0 / k ** 1.2)
    comp, g = dryden_run(w, 100_000)               # 200 s; T_u = L_u/V = 0.39 s
    std = g.std(axis=0)
    assert std[0] == pytest.approx(comp.sigma_m_s[0], rel=0.08)
    assert std[1] == pytest.approx(comp.sigma_m_s[1], rel=0.08)
    assert std[2] == pytest.approx(comp.sigma_m_s[2], rel=0.08)
    assert abs(g.mean(axis=0)).max() < 0.15 * comp.sigma_m_s[0]
    # u is first order: autocorrelation at lag T_u is exp(-1).
    lag = int(round(comp.time_constants_s[0] / DT))
    u = g[:, 0] - g[:, 0].mean()
    rho = float(np.dot(u[:-lag], u[lag:]) / np.dot(u, u))
    assert rho == pytest.approx(math.exp(-1.0), abs=0.08)
    # The wind the vehicle sees is the mean plus the gust.
    v = w.wind.velocity_ned_m_s(0.0, (0.0, 0.0, -1.0))
    assert v == pytest.approx(tuple(m + x for m, x in zip((3.0, 0.0, 0.0), comp.gust_ned_m_s())))


def test_dryden_hdbk_1797_variant():
    d = DrydenWind((0.0, 2.0, 0.0), 0.2, 0.5, spec="mil_hdbk_1797")
    # L_w = h/2 -> h = 1 m; L_v = L_u / 2.
    assert d.altitude_m == pytest.approx(1.0)
    assert d.scale_lengths_m[1] == pytest.approx(0.5 * d.scale_lengths_m[0])


def test_same_seed_same_turbulence_other_seed_different():
    def trace(name, seed):
        w = load_world(name, seed=seed)
        out = []
        for k in range(300):
            out.append(w.wind.velocity_ned_m_s(k * DT, (0.0, 0.02, -1.0)))
            w.wind.advance(k * DT, DT)
        return out

    for name in ("jet", "complex", "dryden"):
        assert trace(name, 5) == trace(name, 5)
        assert trace(name, 5) != trace(name, 6)


def test_advance_is_idempotent_per_interval():
    a, b = load_world("jet", seed=2), load_world("jet", seed=2)
    p = (0.0, 0.0, -1.0)
    for k in range(100):
        a.wind.advance(k * DT, DT)
        b.wind.advance(k * DT, DT)
        b.wind.advance(k * DT, DT)              # second call for the same interval: no-op
    assert a.wind.velocity_ned_m_s(0.2, p) == b.wind.velocity_ned_m_s(0.2, p)
    # A world reused with a clock that starts again at 0 keeps advancing.
    before = a.wind.velocity_ned_m_s(0.0, p)
    a.wind.advance(0.0, DT)
    assert a.wind.velocity_ned_m_s(0.0, p) != before


def test_jet_turbulence_intensity_is_the_fraction_of_the_local_mean():
    w = load_world("jet", seed=4)
    p = (0.0, 0.0, -1.0)
    xs = []
    for k in range(50_000):                    # 100 s, T = D/U0 = 25 ms
        xs.append(w.wind.velocity_ned_m_s(k * DT, p)[1])
        w.wind.advance(k * DT, DT)
    assert np.std(xs) == pytest.approx(0.07 * 6.0, rel=0.1)


# ---- validation ------------------------------------------------------------------------------

JET = """  - type: jet
    exit_center_ned_m: [0.0, 0.0, -1.0]
    direction_ned: [1.0, 0.0, 0.0]
    exit_diameter_m: 0.15
    exit_speed_m_s: 6.0
    turbulence_intensity: 0.05
"""


@pytest.mark.parametrize(
    "text, key, words",
    [
        ("air_density_kg_m3: 1.2\nwind: []\ncolour: blue\n", "colour", "unknown key"),
        ("wind: []\n", "air_density_kg_m3", "missing"),
        ("air_density_kg_m3: -1\nwind: []\n", "air_density_kg_m3", "must be > 0"),
        ("air_density_kg_m3: 1.2\nwind: {type: uniform}\n", "wind", "must be a list"),
        ("air_density_kg_m3: 1.2\nwind:\n" + JET.replace("6.0", "0.0"), "wind[0].exit_speed_m_s", "must be > 0"),
        ("air_density_kg_m3: 1.2\nwind:\n" + JET.replace("[1.0, 0.0, 0.0]", "[1.0, 1.0, 0.0]"),
         "wind[0].direction_ned", "unit vector"),
        ("air_density_kg_m3: 1.2\nwind:\n" + JET + "    blocked_sector_deg: [10, 370]\n",
         "wind[0].blocked_sector_deg", "360"),
        ("air_density_kg_m3: 1.2\nwind:\n" + JET + "    nozzle: round\n", "wind[0].nozzle", "unknown key"),
        ("air_density_kg_m3: 1.2\nwind:\n  - type: tornado\n", "wind[0].type", "must be one of"),
        ("air_density_kg_m3: 1.2\nwind:\n  - {type: uniform, velocity_ned_m_s: [1, 2]}\n",
         "wind[0].velocity_ned_m_s", "must have 3 components, got 2"),
        ("air_density_kg_m3: 1.2\nwind:\n  - {type: uniform, velocity_ned_m_s: [1, 2, x]}\n",
         "wind[0].velocity_ned_m_s[2]", "must be a number, got a string ('x')"),
        ("air_density_kg_m3: 1.2\nwind:\n  - {type: uniform, velocity_ned_m_s: [1, 2, 3]}\n"
         "  - {type: uniform, velocity_ned_m_s: [1, 2, 3], time_profile: {kind: gust}}\n",
         "wind[1].time_profile.kind", "must be one of"),
        ("air_density_kg_m3: 1.2\nwind:\n  - {type: uniform, velocity_ned_m_s: [1, 2, 3], "
         "time_profile: {kind: ramp, from_s: 5, to_s: 2, scale_after: 0}}\n",
         "wind[0].time_profile.to_s", "must be > 5"),
        ("air_density_kg_m3: 1.2\nwind:\n  - {type: uniform, velocity_ned_m_s: [1, 2, 3], "
         "time_profile: {kind: step, at_s: 5}}\n", "wind[0].time_profile.scale_after", "missing"),
        ("air_density_kg_m3: 1.2\nwind:\n  - {type: dryden, mean_wind_ned_m_s: [1, 0, 0], "
         "intensity_m_s: 0.2, scale_length_m: 0}\n", "wind[0].scale_length_m", "must be > 0"),
        ("air_density_kg_m3: 1.2\nwind:\n  - {type: dryden, mean_wind_ned_m_s: [1, 0, 0], "
         "intensity_m_s: 0.2, scale_length_m: 1, spec: mil_std_1}\n", "wind[0].spec", "must be one of"),
        ("air_density_kg_m3: 1.2\nwind:\n" + JET.replace("0.05", "true"), "wind[0].turbulence_intensity",
         "must be a number, got a boolean (True)"),
        ("air_density_kg_m3: 1.2\ndescription: [1]\nwind: []\n", "description", "string"),
    ],
)
def test_invalid_world_files_name_file_and_key(tmp_path, text, key, words):
    f = write(tmp_path, text, "x.yaml")
    with pytest.raises(WorldError) as ei:
        load_world(f)
    e = ei.value
    assert e.file == f and e.key == key, str(e)
    assert words in e.problem
    assert str(e) == f"{f}: {key}: {e.problem}"


def test_missing_world_and_bad_yaml(tmp_path):
    with pytest.raises(WorldError) as ei:
        load_world("no_such_world")
    assert "packaged worlds" in ei.value.problem and "jet" in ei.value.problem
    f = write(tmp_path, "air_density_kg_m3: [1.2\n", "broken.yaml")
    with pytest.raises(WorldError) as ei:
        load_world(f)
    assert ei.value.key == "<file>"


def test_error_message_format_example(tmp_path):
    f = write(tmp_path, "air_density_kg_m3: 1.2\nwind:\n" + JET.replace("6.0", "-2.0"), "x.yaml")
    with pytest.raises(WorldError, match=r"x\.yaml: wind\[0\]\.exit_speed_m_s: must be > 0"):
        load_world(f)


# ---- the WindField contract, for every implementation ------------------------------------------

def all_components():
    return [
        UniformWind((1.0, -2.0, 0.5)),
        RoundJet((0.0, 0.0, -1.0), (1.0, 0.0, 0.0), 0.15, 6.0, 0.07),
        RoundJet((0.0, 0.0, -1.0), (0.0, 0.6, -0.8), 0.1, 4.0, 0.1, blocked_sector_deg=(300.0, 30.0)),
        DrydenWind((2.0, 1.0, 0.0), 0.2, 1.0),
        WindSum([UniformWind((1.0, 0.0, 0.0)), RoundJet((0.0, 0.0, -1.0), (1.0, 0.0, 0.0), 0.15, 6.0, 0.07)]),
        WindSum([]),
    ]


def test_every_wind_class_is_covered_by_the_contract_test():
    classes = {obj for _, obj in inspect.getmembers(wind_mod, inspect.isclass)
               if obj.__module__ == wind_mod.__name__ and hasattr(obj, "velocity_ned_m_s") and obj is not WindField}
    assert classes == {type(c) for c in all_components()}


@pytest.mark.parametrize("comp", all_components(), ids=lambda c: type(c).__name__)
def test_wind_field_contract(comp):
    assert isinstance(comp, WindField)
    pts = [(0.3, 0.01 * i, -1.0 + 0.01 * i) for i in range(5)]
    for k in range(20):
        t = k * DT
        batch = comp.velocities_ned_m_s(t, pts)
        assert len(batch) == len(pts)
        for p, vb in zip(pts, batch):
            v = comp.velocity_ned_m_s(t, p)
            assert len(v) == 3 and all(isinstance(x, float) and math.isfinite(x) for x in v)
            assert list(v) == pytest.approx(list(vb), abs=1e-12)
        assert comp.advance(t, DT) is None


def test_the_updraft_blows_up_across_the_route_and_nowhere_else_on_it():
    # the route flies east at 1 m (z = -1); the updraft's core is 0.30 m above its exit, so the
    # route's middle meets the exit speed straight up, and A and B meet nothing
    w = load_world("updraft")
    u = w.wind.velocity_ned_m_s(0.0, (0.0, 0.0, -1.0))
    # the exit speed up, give or take the 7 % turbulence (0.42 m/s rms per component)
    assert u[2] == pytest.approx(-6.0, abs=3 * 0.42)
    assert math.hypot(u[0], u[1]) < 3 * 0.42 * math.sqrt(2)
    for east in (-1.25, 1.25):
        assert speed(w.wind.velocity_ned_m_s(0.0, (0.0, east, -1.0))) < 0.05
    assert "updraft" in world_names()
