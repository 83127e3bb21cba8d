"""Disturbance map: lookup against a brute-force scan, idw and max_distance as documented, the
array checks, the record improvements and the look-ahead (the file is test_mapfile.py's)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from groundstation.method.dmap import (
    DisturbanceMap,
    MapFeedForward,
    MapQueryError,
    check_arrays,
)
from groundstation.method.reference import RoundTripReference


def line_map(n=101, speed=0.1, dt=0.02, force=lambda e: (0.1 * e, 0.0, 0.0)):
    """Samples along east at constant speed, force a function of east position."""
    m = DisturbanceMap(meta={"world": "test"})
    for i in range(n):
        e = -1.0 + speed * dt * i
        m.append(i * dt, [0.0, e, -1.0], [0.0, speed, 0.0], force(e), [0.0, 0.0, 0.001 * i])
    return m


# --- nearest vs brute force ---------------------------------------------------------------

coord = st.floats(min_value=-3.0, max_value=3.0, allow_nan=False, width=64)
point = st.tuples(coord, coord, coord)


@settings(max_examples=200, deadline=None)
@given(st.lists(point, min_size=1, max_size=120), point)
def test_nearest_equals_a_brute_force_scan(points, q):
    m = DisturbanceMap()
    for i, p in enumerate(points):
        m.append(0.02 * i, p, (0.0, 0.0, 0.0), (float(i), 2.0 * i, -float(i)), (0.0, 0.0, float(i)))
    got = m.query(q, "nearest", max_distance_m=None)
    d = np.linalg.norm(np.asarray(points) - np.asarray(q), axis=1)
    assert got.distance_m == pytest.approx(d.min(), abs=1e-12)
    # the returned record is that of a sample at the minimal distance (ties: any of them)
    i = int(got.force_ned_n[0])
    assert got.index == i
    assert d[i] == pytest.approx(d.min(), abs=1e-12)
    assert np.allclose(got.force_ned_n, [i, 2 * i, -i]) and got.torque_frd_nm[2] == i


def test_appending_after_a_query_rebuilds_the_index():
    m = line_map(11)
    assert m.query([0.0, 5.0, -1.0], max_distance_m=None).index == 10
    m.append(1.0, [0.0, 5.0, -1.0], [0, 0, 0], [9.0, 0, 0], [0, 0, 0])
    got = m.query([0.0, 5.0, -1.0], max_distance_m=None)
    assert got.index == 11 and got.distance_m == 0.0


# --- idw and max_distance -----------------------------------------------------------------

def test_max_distance_excludes_far_queries():
    m = line_map()
    assert m.query([0.25, 0.0, -1.0], max_distance_m=0.2) is None
    q = m.pos_ned_m[50] + [0.25, 0.0, 0.0]  # 0.25 m off the line, exactly representable
    got = m.query(q, max_distance_m=0.25)  # exactly at the limit: included
    assert got is not None and got.distance_m == 0.25 and got.index == 50
    assert m.query(q, max_distance_m=0.2499) is None
    assert m.query([0.25, 0.0, -1.0], max_distance_m=None) is not None
    assert m.query([0.25, 0.0, -1.0], "idw", max_distance_m=0.2) is None


def test_idw_exact_hit_returns_that_sample():
    m = line_map()
    p = m.pos_ned_m[37]
    got = m.query(p, "idw", k=4)
    assert got.distance_m == 0.0
    assert np.allclose(got.force_ned_n, m.force_ned_n[37])
    assert np.allclose(got.torque_frd_nm, m.torque_frd_nm[37])


def test_idw_weights_by_hand():
    # samples 2 mm apart; query 0.5 mm east of sample i: d = 0.5, 1.5, 2.5, 3.5 mm to the 4 nearest
    m = line_map()
    i = 50
    q = m.pos_ned_m[i] + [0.0, 0.0005, 0.0]
    got = m.query(q, "idw", k=4, power=2.0)
    idx = [i, i + 1, i - 1, i + 2]
    d = np.array([0.0005, 0.0015, 0.0025, 0.0035])
    w = d ** -2.0
    w /= w.sum()
    assert np.allclose(got.force_ned_n, w @ m.force_ned_n[idx])
    assert got.distance_m == pytest.approx(0.0005)
    # a linear field is interpolated to within the weighted spread, and better than nearest here
    exact = 0.1 * q[1]
    near = m.query(q, "nearest").force_ned_n[0]
    assert abs(got.force_ned_n[0] - exact) < 1e-4
    assert abs(near - exact) == pytest.approx(0.1 * 0.0005)


def test_idw_leaves_out_neighbours_beyond_max_distance():
    m = DisturbanceMap()
    m.append(0.0, [0, 0, 0], [0, 0, 0], [1.0, 0, 0], [0, 0, 0])
    m.append(0.02, [0.1, 0, 0], [0, 0, 0], [2.0, 0, 0], [0, 0, 0])
    m.append(0.04, [1.0, 0, 0], [0, 0, 0], [100.0, 0, 0], [0, 0, 0])
    got = m.query([0.02, 0, 0], "idw", k=3, max_distance_m=0.2, power=1.0)
    # d = 0.02 and 0.08: weights 50 and 12.5 -> (50*1 + 12.5*2) / 62.5 = 1.2; the far one excluded
    assert got.force_ned_n[0] == pytest.approx(1.2)
    got_all = m.query([0.02, 0, 0], "idw", k=3, max_distance_m=None, power=1.0)
    assert got_all.force_ned_n[0] > 1.2


def test_query_errors_and_empty_map():
    assert DisturbanceMap().query([0, 0, 0]) is None
    m = line_map(3)
    with pytest.raises(MapQueryError, match="lookup"):
        m.query([0, 0, 0], "linear")
    with pytest.raises(MapQueryError, match="pos_ned_m"):
        m.query([0, math.nan, 0])
    with pytest.raises(MapQueryError, match="force_ned_n"):
        m.append(0.0, [0, 0, 0], [0, 0, 0], [math.inf, 0, 0], [0, 0, 0])


def test_arrays_are_read_only_views_and_grow():
    m = line_map(3000)  # beyond the initial capacity
    assert len(m) == 3000 and m.pos_ned_m.shape == (3000, 3) and m.t_s.shape == (3000,)
    with pytest.raises(ValueError):
        m.force_ned_n[0, 0] = 1.0
    assert m.t_s[-1] == pytest.approx(2999 * 0.02)


# --- whole arrays (what the file module reads and writes through) -------------------------

def test_from_arrays_gives_back_what_arrays_took_out():
    m = line_map(7)
    back = DisturbanceMap.from_arrays(meta=m.meta, **m.arrays())
    assert len(back) == 7 and back.meta == m.meta
    for name, arr in m.arrays().items():
        assert np.array_equal(getattr(back, name), arr)
    back.append(1.0, [0.0, 0.0, -1.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    assert len(back) == 8 and len(m) == 7  # independent buffers


def test_check_arrays_names_the_array_and_the_problem():
    a = line_map(5).arrays()
    assert check_arrays(a) is None
    assert check_arrays(dict(a, pos_ned_m=a["pos_ned_m"][:, :2])) == "array pos_ned_m has shape (5, 2), expected (n, 3)"
    assert check_arrays(dict(a, t_s=a["t_s"][:, None])) == "array t_s has shape (5, 1), expected (n,)"
    assert "same length" in check_arrays(dict(a, torque_frd_nm=a["torque_frd_nm"][:4]))
    bad = a["force_ned_n"].copy()
    bad[2, 1] = math.nan
    assert check_arrays(dict(a, force_ned_n=bad)) == "array force_ned_n contains non-finite values"
    with pytest.raises(MapQueryError, match=r"from_arrays\(\): array vel_ned_m_s has shape"):
        DisturbanceMap.from_arrays(**dict(a, vel_ned_m_s=a["vel_ned_m_s"][:, 0]))


# --- improving the record -----------------------------------------------------------------

def test_lag_compensation_moves_the_record_back_along_the_path():
    # the force steps at e = 0; a causal filter records it late. Moving each sample back by
    # the lag puts the (delayed) step back where it is.
    m = line_map(1001, speed=0.1)
    lagged = m.lag_compensated(0.08)
    # sample 600 (e = 0.2) now sits where the vehicle was 0.08 s earlier: 8 mm back
    assert lagged.pos_ned_m[600, 1] == pytest.approx(m.pos_ned_m[600, 1] - 0.1 * 0.08)
    assert np.array_equal(lagged.force_ned_n, m.force_ned_n)
    assert lagged.pos_ned_m[0, 1] == pytest.approx(m.pos_ned_m[0, 1])  # nothing earlier: kept
    assert lagged.meta["lag_compensated_s"] == 0.08
    assert np.array_equal(m.lag_compensated(0.0).pos_ned_m, m.pos_ned_m)


def test_smoothing_along_the_path_averages_noise_and_keeps_a_linear_field():
    rng = np.random.default_rng(5)
    noise = rng.normal(0.0, 0.05, 1001)
    m = DisturbanceMap()
    for i in range(1001):
        e = -1.0 + 0.002 * i
        m.append(0.02 * i, [0.0, e, -1.0], [0, 0.1, 0], [0.1 * e + noise[i], 0.0, 0.0], [0, 0, 0])
    s = m.smoothed_along_path(0.01)  # sigma 1 cm = 5 samples
    inner = slice(20, -20)
    true = 0.1 * m.pos_ned_m[inner, 1]
    err_raw = np.std(m.force_ned_n[inner, 0] - true)
    err_s = np.std(s.force_ned_n[inner, 0] - true)
    # Gaussian over 5-sample sigma: white noise down by about sqrt(2 sqrt(pi) 5) = 4.2
    assert err_s < err_raw / 3.5
    # a linear field passes unchanged (symmetric weights, no lag)
    clean = line_map(1001).smoothed_along_path(0.01)
    assert np.allclose(clean.force_ned_n[inner, 0], 0.1 * clean.pos_ned_m[inner, 1], atol=1e-9)


# --- look-ahead ---------------------------------------------------------------------------

def test_feed_forward_queries_ahead_along_the_reference():
    ref = RoundTripReference([0, 0, 0], 1.0, [[0, -1.0, -1.0], [0, 1.0, -1.0]], 0.1, 1.0, 1.0)
    m = line_map(1001, force=lambda e: (0.1 * e, 0.0, 0.3 * e))
    t0, t1 = ref.phase_times["return"]
    t = 0.5 * (t0 + t1)  # cruising west at 1 m/s
    pos = ref.position(t) + [0.01, 0.0, 0.0]  # 1 cm off the path, north
    ff = MapFeedForward(m, lookup="nearest", lookahead_s=0.1, vertical_lookahead_s=0.03, max_distance_m=0.2)
    got = ff.lookup_at(t, pos, ref)
    ahead_h = pos[1] - 1.0 * 0.1
    ahead_v = pos[1] - 1.0 * 0.03
    assert got.force_ned_n[0] == pytest.approx(0.1 * ahead_h, abs=0.1 * 0.001)
    assert got.force_ned_n[2] == pytest.approx(0.3 * ahead_v, abs=0.3 * 0.001)
    assert got.distance_m == pytest.approx(0.01, abs=1e-3)
    paper = MapFeedForward(m, lookahead_s=0.0).lookup_at(t, pos, ref)
    assert paper.force_ned_n[0] == pytest.approx(0.1 * pos[1], abs=1e-4)
    with pytest.raises(MapQueryError, match="lookahead_s"):
        MapFeedForward(m, lookahead_s=-0.1)


def test_feed_forward_record_here_is_the_plain_lookup_at_the_vehicle():
    ref = RoundTripReference([0, 0, 0], 1.0, [[0, -1.0, -1.0], [0, 1.0, -1.0]], 0.1, 1.0, 1.0)
    m = line_map(1001, force=lambda e: (0.1 * e, 0.0, 0.3 * e))
    ff = MapFeedForward(m, lookup="idw", k=4, lookahead_s=0.1, max_distance_m=0.05)
    pos = np.array([0.01, 0.37, -1.0])
    here = ff.lookup_here(pos)
    # the record where the vehicle is, not 0.1 s ahead: 0.1 N/m x 0.37 m
    assert here.force_ned_n[0] == pytest.approx(0.1 * 0.37, abs=1e-4)
    want = m.query(pos, "idw", 4, 0.05)
    assert np.array_equal(here.force_ned_n, want.force_ned_n) and here.index == want.index
    assert ff.lookup_here([0.2, 0.37, -1.0]) is None  # beyond max_distance_m: no record here


# --- the speed the record was taken at ----------------------------------------------------

def test_feed_forward_moves_the_record_to_the_vehicles_velocity_by_the_rotor_drag():
    """A record taken at 0.1 m/s east, looked up by a vehicle flying west at 1 m/s: with linear
    rotor drag -m mu v_air, the same place gives f_rec - m mu (v - v_rec) horizontally, whatever
    the flow (the air velocity differs by the vehicle's velocity change only)."""
    ref = RoundTripReference([0, 0, 0], 1.0, [[0, -1.0, -1.0], [0, 1.0, -1.0]], 0.1, 1.0, 1.0)
    f_rec = (0.0, 0.02, 0.01)
    m = line_map(1001, force=lambda e: f_rec)
    mass, mu = 0.154, 0.12
    ff = MapFeedForward(m, lookup="nearest", lookahead_s=0.1, max_distance_m=0.2, rotor_drag_1_s=mu, mass_kg=mass)
    pos = np.array([0.0, 0.3, -1.0])
    vel = np.array([0.003, -1.0, 0.05])
    here = ff.lookup_here(pos, vel)
    want = np.array([-mass * mu * 0.003, 0.02 + mass * mu * 1.1, 0.01])  # vertical untouched
    assert here.force_ned_n == pytest.approx(want, abs=1e-12)
    assert ff.lookup_here(pos).force_ned_n == pytest.approx(f_rec, abs=1e-12)  # no velocity: as recorded
    assert here.vel_ned_m_s == pytest.approx([0.0, 0.1, 0.0])
    # at the look-ahead point: the vehicle's velocity plus the reference's change over L
    t0, _ = ref.phase_times["return"]
    t = t0 + 0.3  # speeding up: v_ref(t + L) differs from v_ref(t)
    dv_ref = ref.kinematics(t + 0.1)[1] - ref.kinematics(t)[1]
    assert abs(dv_ref[1]) > 0.05
    got = ff.lookup_at(t, pos, ref, vel)
    v_ahead = vel + dv_ref
    assert got.force_ned_n[:2] == pytest.approx(np.array(f_rec[:2]) - mass * mu * (v_ahead[:2] - [0.0, 0.1]),
                                                abs=1e-12)
    assert got.force_ned_n[2] == pytest.approx(0.01, abs=1e-12)
    # mu = 0 is the paper's record as it was taken
    plain = MapFeedForward(m, lookup="nearest", lookahead_s=0.1, max_distance_m=0.2)
    assert plain.lookup_at(t, pos, ref, vel).force_ned_n == pytest.approx(f_rec, abs=1e-12)
    with pytest.raises(MapQueryError, match="rotor_drag_1_s"):
        MapFeedForward(m, rotor_drag_1_s=-0.1)
    with pytest.raises(MapQueryError, match="mass_kg"):
        MapFeedForward(m, rotor_drag_1_s=0.1, mass_kg=0.0)


def test_idw_weights_the_recorded_velocity_like_the_force():
    m = DisturbanceMap()
    m.append(0.0, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    m.append(0.02, [0.0, 0.1, 0.0], [0.0, 0.2, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0])
    s = m.query([0.0, 0.025, 0.0], "idw", 2, None)
    # weights 1/d^2: d = 0.025 and 0.075 -> 9:1
    assert s.force_ned_n[1] == pytest.approx(0.1)
    assert s.vel_ned_m_s[1] == pytest.approx(0.02)


# --- lag compensation ------------------------------------------------------------------------

def test_invert_feeds_the_first_order_inverse_of_the_profile_and_shift_the_record_ahead():
    """A profile quadratic along the path, f(e) = a e^2 north, met at constant speed v: one lag
    tau ahead the record is a (e + v tau)^2; its first-order inverse is f + tau df/dt =
    a e^2 + 2 a e v tau (the centred difference is exact for a quadratic). They differ by a v^2 tau^2."""
    a = 0.5
    m = line_map(20001, speed=0.01, force=lambda e: (a * e * e, 0.0, 0.2))   # 0.2 mm spacing
    ref = RoundTripReference([0, 0, 0], 1.0, [[0, -1.0, -1.0], [0, 1.0, -1.0]], 0.1, 1.0, 1.0)
    t0, t1 = ref.phase_times["return"]
    t = 0.5 * (t0 + t1)                                  # mid-return: constant speed
    p, v, _ = ref.kinematics(t)
    tau = 0.25
    v_e = float(v[1])
    assert abs(v_e) > 0.9 and ref.kinematics(t + tau)[1][1] == pytest.approx(v_e)
    shift = MapFeedForward(m, lookup="nearest", lookahead_s=tau, vertical_lookahead_s=0.0, max_distance_m=0.2)
    inv = MapFeedForward(m, lookup="nearest", lookahead_s=tau, vertical_lookahead_s=0.0, max_distance_m=0.2,
                         lag_compensation="invert")
    e = float(p[1])
    got_shift = shift.lookup_at(t, p, ref).force_ned_n
    got_inv = inv.lookup_at(t, p, ref).force_ned_n
    assert got_shift[0] == pytest.approx(a * (e + v_e * tau) ** 2, abs=2e-4)
    assert got_inv[0] == pytest.approx(a * e * e + 2 * a * e * v_e * tau, abs=2e-4)
    assert got_shift[0] - got_inv[0] == pytest.approx(a * v_e ** 2 * tau ** 2, abs=4e-4)
    assert got_inv[2] == pytest.approx(0.2) and got_shift[2] == pytest.approx(0.2)   # vertical as before
    # no lag: both are the record where the vehicle is
    for mode in ("shift", "invert"):
        ff = MapFeedForward(m, lookup="nearest", lookahead_s=0.0, max_distance_m=0.2, lag_compensation=mode)
        assert ff.lookup_at(t, p, ref).force_ned_n[0] == pytest.approx(a * e * e, abs=2e-4)
    with pytest.raises(MapQueryError, match="lag_compensation"):
        MapFeedForward(m, lag_compensation="predict")


def test_the_response_smoothing_halves_the_power_where_the_vehicles_response_does():
    """sigma = sqrt(ln 2) v tau: a record ripple of the wavelength the vehicle passes at half
    power on the return (2 pi v / lambda = 1 / tau) keeps 1/sqrt(2) of its amplitude."""
    from groundstation.method.dmap import response_smoothing_sigma_m
    v, tau = 1.0, 0.11
    sigma = response_smoothing_sigma_m(v, tau)
    assert sigma == pytest.approx(0.0916, abs=1e-4)
    wavelength = 2 * math.pi * v * tau                       # 0.69 m
    m = line_map(20001, speed=0.01, force=lambda e: (math.sin(2 * math.pi * e / wavelength), 0.0, 0.0))
    smooth = m.smoothed_along_path(sigma).arrays()["force_ned_n"][:, 0]
    inner = slice(5000, 15000)                               # away from the record's ends
    assert np.abs(smooth[inner]).max() == pytest.approx(1 / math.sqrt(2), abs=0.01)
    assert response_smoothing_sigma_m(2.0, 0.0) == 0.0
    with pytest.raises(MapQueryError, match="must be >= 0"):
        response_smoothing_sigma_m(-1.0, 0.1)


def test_the_ground_station_starts_without_scipy_spatial_and_imports_it_ahead_of_the_loop():
    """scipy.spatial costs 0.2-0.4 s of the command's start (docs/benchmarks.md): the command
    line does not import it; a flight imports it in a thread while it waits for the vehicle and
    joins that thread before its loop (groundstation.app.flight), so the loop never imports."""
    import subprocess
    import sys
    code = ("import sys, groundstation.app.cli, groundstation.app.flight\n"
            "assert 'scipy.spatial' not in sys.modules, 'imported with the command'\n"
            "from groundstation.method import dmap\n"
            "dmap.prefetch_kdtree().join()\n"
            "assert 'scipy.spatial' in sys.modules\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
