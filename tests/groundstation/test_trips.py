"""Merging a trip's record with the map of earlier trips (method.trips) and carrying it in map.npz."""

import numpy as np
import pytest

from groundstation.app.mapfile import MapFileError, load_map, save_map
from groundstation.method.dmap import DisturbanceMap
from groundstation.method.trips import CHANGE_CHI2, MAX_TRIPS, merge_trips

ROUTE_E = np.linspace(-1.0, 1.0, 201)  # a sample every centimetre along east


def jet(e, strength=0.2):
    return strength * np.exp(-0.5 * (e / 0.05) ** 2)  # a 5 cm jet blowing north


def record(strength=0.2, noise=0.0, seed=1, speed=0.1, std=0.01):
    rng = np.random.default_rng(seed)
    m = DisturbanceMap(meta={"estimate_std_n": [std, std, std]})
    for i, e in enumerate(ROUTE_E):
        f = (jet(e, strength) + rng.normal(0.0, noise), rng.normal(0.0, noise), rng.normal(0.0, noise))
        m.append(0.1 * i, (0.0, e, -1.0), (0.0, speed, 0.0), f, (0.0, 0.0, 0.0))
    return m


def merge(prior, trip, **kw):
    args = dict(k=4, max_distance_m=0.2, rotor_drag_1_s=0.0, mass_kg=0.154)
    args.update(kw)
    return merge_trips(prior, trip, **args)


def test_two_trips_of_a_steady_flow_average_and_count_two():
    a, b = record(noise=0.01, seed=1), record(noise=0.01, seed=2)
    merged, fig = merge(a, b)
    assert fig["forgotten"] == 0 and fig["mean_trips"] == pytest.approx(2.0)
    truth = jet(ROUTE_E)
    err_one = np.sqrt(np.mean((b.force_ned_n[:, 0] - truth) ** 2))
    err_two = np.sqrt(np.mean((merged.force_ned_n[:, 0] - truth) ** 2))
    assert err_two < 0.85 * err_one  # two trips' noise averages (1/sqrt(2) with k = 4 neighbours smoothing)
    assert merged.extra["force_std_ned_n"].mean() > 0.0 and merged.extra["trips"].max() == 2.0


def test_a_changed_flow_is_forgotten_where_it_changed_and_kept_elsewhere():
    a, b = record(strength=0.2), record(strength=0.1)  # the jet halved between the trips
    merged, fig = merge(a, b)
    core = np.abs(ROUTE_E) < 0.05
    # in the core the difference (up to 0.1 N) is far beyond the records' 0.01 N: this trip alone
    assert np.all(merged.extra["trips"][core] == 1.0)
    assert merged.force_ned_n[core, 0] == pytest.approx(b.force_ned_n[core, 0])
    # away from the jet nothing changed: two trips
    far = np.abs(ROUTE_E) > 0.3
    assert np.all(merged.extra["trips"][far] == 2.0)
    assert 0 < fig["forgotten"] < len(ROUTE_E)
    # the rule's edge: a difference of sqrt(CHANGE_CHI2) records' errors is the threshold
    assert CHANGE_CHI2 == pytest.approx(11.34, abs=0.01)


def test_the_prior_counts_for_at_most_max_trips():
    merged = record(seed=1)
    for seed in range(2, MAX_TRIPS + 5):
        merged, _ = merge(merged, record(seed=seed))
    assert merged.extra["trips"].max() == MAX_TRIPS + 1


def test_the_prior_is_moved_to_this_trips_speed():
    # the prior flown at 0.3 m/s east, this trip at 0.1: with rotor drag mu the prior's still-air
    # drag -m mu v differs by m mu 0.2 east, which the merge removes before comparing
    mu, m = 0.12, 0.154
    prior = DisturbanceMap(meta={"estimate_std_n": [0.0005] * 3})
    trip = DisturbanceMap(meta={"estimate_std_n": [0.0005] * 3})
    for i, e in enumerate(ROUTE_E):
        prior.append(0.1 * i, (0.0, e, -1.0), (0.0, 0.3, 0.0), (0.0, -m * mu * 0.3, 0.0), (0.0, 0.0, 0.0))
        trip.append(0.1 * i, (0.0, e, -1.0), (0.0, 0.1, 0.0), (0.0, -m * mu * 0.1, 0.0), (0.0, 0.0, 0.0))
    merged, fig = merge(prior, trip, rotor_drag_1_s=mu, mass_kg=m)
    assert fig["forgotten"] == 0
    assert merged.force_ned_n[:, 1] == pytest.approx(-m * mu * 0.1, abs=1e-12)
    unmoved, fig0 = merge(prior, trip, rotor_drag_1_s=0.0, mass_kg=m)
    # 3.7 mN apart: beyond sqrt(11.34 x 2 x 0.5^2) = 2.4 mN, what two records of 0.5 mN allow
    assert fig0["forgotten"] == len(ROUTE_E)


def test_a_merged_map_keeps_its_trips_in_the_file_and_a_bad_one_is_refused(tmp_path):
    merged, _ = merge(record(seed=1), record(seed=2))
    path = tmp_path / "map.npz"
    save_map(path, merged)
    back = load_map(path)
    assert back.extra["trips"] == pytest.approx(merged.extra["trips"])
    assert back.extra["force_std_ned_n"] == pytest.approx(merged.extra["force_std_ned_n"])
    plain = tmp_path / "plain.npz"
    save_map(plain, record())
    assert load_map(plain).extra == {}  # a single trip's record: no trip arrays
    bad = tmp_path / "bad.npz"
    arrays = merged.arrays()
    np.savez(bad, trips=np.ones(3), force_std_ned_n=merged.extra["force_std_ned_n"], **arrays)
    with pytest.raises(MapFileError, match="trips"):
        load_map(bad)
