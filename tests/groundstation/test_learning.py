"""Learning the return over trips (method.learning): the design from the loop, the fold, the
shrinkage, the correction's ramps, the learner, and map.npz carrying the learnt return."""

import math

import numpy as np
import pytest

from groundstation.app.mapfile import MapFileError, load_map, save_map
from groundstation.method import control
from groundstation.method.dmap import DisturbanceMap
from groundstation.method.learning import (LEARNING_GAIN, MAX_TRIPS, MIN_TRIPS, RAMP_S, RELEASE, STEP_GAIN_RANGE, REFERENCE_TOLERANCE_M, LearningDesign,
                                           ReturnLearner, ReturnLearning, fold, learning_design, needed_force,
                                           ramp_in, smooth)

TICK = 0.02
T = np.arange(0.0, 2.5 + 1e-9, TICK)   # a 2.5 s return, one sample a tick
FLAT = LearningDesign(lead_s=0.0, smoothing_s=0.0, band_hz=1.0, contraction=0.0, limit_hz=1.0)


def ref_at(t):
    return (0.0, 1.25 - float(t), -1.0)   # 1 m/s west along the route


def closed_loop(kp, kd, inner, f_hz):
    s = 2j * math.pi * f_hz
    L = (kd * s + kp) / (s * s) * inner(s)
    return L / (1 + L)


def test_the_design_lead_contracts_the_repeating_error_over_the_loops_band_and_the_filter_stops_where_it_would_not():
    kp, kd = control.DEFAULT_KP_1_S2[0], control.DEFAULT_KD_1_S[0]
    inner = control.DEFAULT_INNER_LOOP.horizontal
    d = learning_design(kp, kd, inner)
    # |T| falls below 1/sqrt(2) at the band's edge (checked at the loop's formula, not the function's grid)
    assert abs(closed_loop(kp, kd, inner, d.band_hz)) == pytest.approx(2 ** -0.5, abs=0.01)
    # the error a trip leaves is below the contraction everywhere in the band, and with no lead it is worse
    for f in np.linspace(0.01, d.band_hz, 50):
        t = closed_loop(kp, kd, inner, f)
        assert abs(1 - t * np.exp(2j * math.pi * f * d.lead_s)) <= d.contraction + 1e-6
    assert max(abs(1 - closed_loop(kp, kd, inner, f)) for f in np.linspace(0.01, d.band_hz, 50)) > d.contraction
    assert d.contraction < 1.0
    # at the limit the learning stops contracting, and the Q filter passes a tenth there
    t = closed_loop(kp, kd, inner, d.limit_hz)
    assert abs(1 - t * np.exp(2j * math.pi * d.limit_hz * d.lead_s)) == pytest.approx(1.0, abs=0.01)
    assert math.exp(-0.5 * (2 * math.pi * d.limit_hz * d.smoothing_s) ** 2) == pytest.approx(0.1, rel=1e-6)


def test_smoothing_keeps_a_constant_and_a_pulses_centre_and_attenuates_a_sine_as_a_gaussian_does():
    assert np.allclose(smooth(np.full((100, 3), 0.3), 0.1, TICK), 0.3)
    pulse = np.zeros(201)
    pulse[100] = 1.0
    out = smooth(pulse, 0.1, TICK)
    assert int(np.argmax(out)) == 100 and np.allclose(out, out[::-1])   # zero phase
    t = np.arange(0, 20, TICK)
    f, sigma = 1.0, 0.1
    out = smooth(np.sin(2 * math.pi * f * t), sigma, TICK)
    inner = slice(200, 800)   # away from the held edges
    gain = np.max(np.abs(out[inner]))
    assert gain == pytest.approx(math.exp(-0.5 * (2 * math.pi * f * sigma) ** 2), rel=0.01)


def test_the_needed_force_is_the_correction_flown_plus_the_feedback_one_lead_later():
    lead = LearningDesign(lead_s=0.1, smoothing_s=0.0, band_hz=1.0, contraction=0.0, limit_hz=1.0)
    t_fb = np.arange(0.0, 2.8, TICK)   # the feedback runs on past the return, for the lead
    fb = np.stack([t_fb, 2 * t_fb, np.zeros_like(t_fb)], axis=1)
    applied = np.full((len(T), 3), 0.05)
    need = needed_force(T, (t_fb, fb), applied, (lead, lead, lead), TICK)
    assert np.allclose(need[:, 0], 0.05 + T + 0.1) and np.allclose(need[:, 1], 0.05 + 2 * (T + 0.1))
    assert np.allclose(need[:, 2], 0.05)


def needs(trips, repeat, noise, seed=1):
    """``trips`` needed forces: a repeating profile ``repeat`` N plus white noise ``noise`` N."""
    rng = np.random.default_rng(seed)
    base = repeat * np.stack([np.sin(2 * math.pi * T / 2.5), np.cos(2 * math.pi * T / 2.5), np.zeros_like(T)], axis=1)
    return base, [base + rng.normal(0.0, noise, base.shape) for _ in range(trips)]


def folded(xs):
    learnt = None
    for x in xs:
        learnt = fold(learnt, T, [ref_at(t) for t in T], x)
    return learnt


def test_folding_trips_keeps_their_mean_and_spread_per_sample():
    _, xs = needs(5, 0.1, 0.02)
    learnt = folded(xs)
    assert np.all(learnt.trips == 5)
    assert np.allclose(learnt.mean_ned_n, np.mean(xs, axis=0))
    assert np.allclose(learnt.m2_ned_n2 / 4, np.var(xs, axis=0, ddof=1))


def test_the_mean_counts_at_most_max_trips_so_a_drift_is_followed():
    xs = [np.full((len(T), 3), 0.0)] * (MAX_TRIPS + 5) + [np.full((len(T), 3), 1.0)]
    learnt = folded(xs)
    assert np.all(learnt.trips == MAX_TRIPS)
    assert learnt.mean_ned_n[0, 0] == pytest.approx(1.0 / MAX_TRIPS)   # the last trip weighs 1/MAX_TRIPS


def test_the_weight_is_the_repeating_share_of_the_mean():
    # a profile that repeats exactly is fed whole; a pure noise is not fed; in between the
    # weight is R / (R + N / n): R the profile's power, N the noise's variance
    _, xs = needs(4, 0.1, 0.0)
    assert np.allclose(folded(xs).weights()[:2], 1.0)
    _, xs = needs(4, 0.0, 0.05)
    # the repeating power estimated from len(T) samples of noise alone scatters by sqrt(2 / len(T))
    # of the mean's noise: the weight stays within three of that
    assert np.all(folded(xs).weights() < 3 * math.sqrt(2 / len(T)))
    # one return's weight scatters by 0.04 (its R from len(T) noisy samples): the mean over 40
    # draws is within 0.02 of the formula (three of its standard errors)
    n, noise = 4, 0.05
    ws = []
    for seed in range(40):
        base, xs = needs(n, 0.05, noise, seed=seed)
        ws.append(folded(xs).weights()[:2])
    power = np.mean(base ** 2, axis=0)[:2]
    expect = power / (power + noise ** 2 / n)
    assert np.mean(ws, axis=0) == pytest.approx(expect, abs=0.02)


def test_nothing_is_fed_before_two_trips_and_the_correction_ramps_in_and_out():
    _, xs = needs(2, 0.1, 0.0)
    one = folded(xs[:1])
    assert np.all(one.weights() == 0.0) and not np.any(one.correction(TICK)[1]) and np.all(one.steps == 0)
    two = folded(xs)
    assert np.all(two.steps == 1)
    t, f = two.correction(TICK)
    ramp = int(round(RAMP_S / TICK))
    # the first step: the gain times the two trips' mean (their spread is 0: weight 1)
    assert np.allclose(f[ramp:-ramp, :2], LEARNING_GAIN * xs[0][ramp:-ramp, :2])
    assert np.allclose(np.linalg.norm(f[0]), LEARNING_GAIN * np.linalg.norm(xs[0][0]) / ramp)   # a fifth at the first tick
    assert np.max(np.abs(np.diff(f, axis=0))) < LEARNING_GAIN * 0.1 / ramp + 0.01   # no jump: a ramp of RAMP_S
    assert list(ramp_in(np.array([1, 1, 0, 1, 1, 1, 1, 1], dtype=bool), 2)) == [0.5, 0.5, 0, 0.5, 1, 1, 1, 0.5]


@pytest.mark.parametrize("k", [0.5, 1.0, 2.0, 3.0, 5.0])
def test_on_a_loop_that_answers_a_fed_force_with_k_times_it_the_learning_measures_k_and_steps_by_1_over_k(k):
    # a repeating vehicle whose feedback is k (need - fed): the needed force a trip measures is
    # fed + k (need - fed). The first step takes LEARNING_GAIN of the two unlearnt trips' mean
    # (k need), leaving |1 - gain k|; each later one measures k from what the feedback did against
    # the unlearnt trips and steps by 1/k within STEP_GAIN_RANGE, leaving |1 - k g| each time
    need, _ = needs(1, 0.1, 0.0)
    learnt, fed = None, np.zeros_like(need)
    lo, hi = STEP_GAIN_RANGE
    g = min(max(1.0 / k, lo), hi)
    for trip in range(6):
        measured = fed + k * (need - fed)
        learnt = fold(learnt, T, [ref_at(t) for t in T], measured, fed if trip >= 2 else None)
        fed = learnt.correction_ned_n
        if trip >= 2:
            assert learnt.loop_gain[:2] == pytest.approx([k, k])
            assert learnt.step_gain[:2] == pytest.approx([g, g])
        if trip >= 1:
            left = np.abs(need[:, :2] - fed[:, :2]).max()
            expect = abs(1 - LEARNING_GAIN * k) * abs(1 - k * g) ** (trip - 1) * np.abs(need[:, :2]).max()
            assert left == pytest.approx(expect, abs=1e-9)


def test_an_axis_whose_feedback_does_not_answer_the_fed_force_lets_go_of_it():
    # k = -1: what the feedback does moves with the fed force instead of against it; stepping
    # would add it up trip after trip, so the learnt force there halves each trip instead
    need, _ = needs(1, 0.1, 0.0)
    learnt, fed = None, np.zeros_like(need)
    for trip in range(5):
        measured = fed + (-1.0) * (need - fed)
        learnt = fold(learnt, T, [ref_at(t) for t in T], measured, fed if trip >= 2 else None)
        if trip >= 2:
            assert np.all(learnt.loop_gain[:2] < 0) and np.all(learnt.step_gain[:2] == 0.0)
            assert np.allclose(learnt.correction_ned_n, RELEASE * fed)
        fed = learnt.correction_ned_n
    assert np.abs(fed).max() == pytest.approx(LEARNING_GAIN * 0.1 * RELEASE ** 3)


def test_the_learner_feeds_a_learnt_return_only_on_the_same_reference():
    _, xs = needs(2, 0.1, 0.0)
    learnt = folded(xs)
    designs = (FLAT, FLAT, FLAT)
    same = ReturnLearner(learnt, designs, ref_at, 2.5, TICK)
    assert same.used and same.facts["prior_trips"] == 2 and same.facts["weights"][0] == pytest.approx(1.0)
    assert same.correction_at(1.0) == pytest.approx(learnt.correction(TICK)[1][50])
    moved = ReturnLearner(learnt, designs, lambda t: (0.0, 1.25 - 0.9 * float(t), -1.0), 2.5 / 0.9, TICK)
    assert not moved.used and "differs" in moved.facts["reason"]
    assert moved.correction_at(1.0) is None
    shifted = ReturnLearner(learnt, designs, lambda t: (REFERENCE_TOLERANCE_M / 2, 1.25 - float(t), -1.0), 2.5, TICK)
    assert shifted.used   # within the tolerance
    first = ReturnLearner(folded(xs[:1]), designs, ref_at, 2.5, TICK)
    assert not first.used and f"fewer than {MIN_TRIPS}" in first.facts["reason"]


def test_the_learner_folds_a_return_flown_to_its_end_and_nothing_else():
    designs = (FLAT, FLAT, FLAT)
    lr = ReturnLearner(None, designs, ref_at, 2.5, TICK)
    for t in T:
        lr.add(t, (0.1, 0.0, 0.0), None)
    result = lr.finish()
    assert result is not None and np.all(result.trips == 1) and np.allclose(result.mean_ned_n[:, 0], 0.1)
    assert np.allclose(result.ref_ned_m, [ref_at(t) for t in T])
    cut = ReturnLearner(None, designs, ref_at, 2.5, TICK)
    for t in T[:60]:
        cut.add(t, (0.1, 0.0, 0.0), None)
    assert cut.finish() is None and not cut.facts["learnt"] and "end" in cut.facts["not_learnt"]


def test_a_map_file_carries_the_learnt_return(tmp_path):
    _, xs = needs(3, 0.1, 0.01)
    learnt = folded(xs)
    m = DisturbanceMap()
    for i in range(5):
        m.append(0.1 * i, (0.0, 0.1 * i, -1.0), (0.0, 0.1, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    m.learning = learnt
    save_map(tmp_path / "map.npz", m)
    back = load_map(tmp_path / "map.npz").learning
    for name, values in learnt.arrays().items():
        assert np.array_equal(back.arrays()[name], values), name
    m.learning = None
    save_map(tmp_path / "plain.npz", m)
    assert load_map(tmp_path / "plain.npz").learning is None


def test_a_map_file_with_a_broken_learnt_return_is_refused_naming_the_array(tmp_path):
    _, xs = needs(2, 0.1, 0.01)
    arrays = folded(xs).arrays()
    base = {"t_s": np.zeros(2), "pos_ned_m": np.zeros((2, 3)), "vel_ned_m_s": np.zeros((2, 3)),
            "force_ned_n": np.zeros((2, 3)), "torque_frd_nm": np.zeros((2, 3)), "meta": np.array("{}")}
    short = dict(arrays, return_trips=arrays["return_trips"][:-1])
    np.savez(tmp_path / "short.npz", **base, **short)
    with pytest.raises(MapFileError, match="return_trips"):
        load_map(tmp_path / "short.npz")
    partial = {k: v for k, v in arrays.items() if k != "return_need_m2_ned_n2"}
    np.savez(tmp_path / "partial.npz", **base, **partial)
    with pytest.raises(MapFileError, match="missing return_need_m2_ned_n2"):
        load_map(tmp_path / "partial.npz")
    bad = dict(arrays, return_need_mean_ned_n=np.full_like(arrays["return_need_mean_ned_n"], np.nan))
    np.savez(tmp_path / "nan.npz", **base, **bad)
    with pytest.raises(MapFileError, match="return_need_mean_ned_n"):
        load_map(tmp_path / "nan.npz")


def test_map_show_says_what_the_next_trip_would_be_fed(tmp_path):
    import io

    from rich.console import Console

    from groundstation.app.report import map_show_command

    _, xs = needs(2, 0.1, 0.0)
    m = DisturbanceMap()
    for i in range(5):
        m.append(0.1 * i, (0.0, 0.1 * i, -1.0), (0.0, 0.1, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    m.learning = folded(xs)
    save_map(tmp_path / "map.npz", m)
    out = io.StringIO()
    assert map_show_command(tmp_path / "map.npz", Console(file=out, width=200)) == 0
    assert (tmp_path / "map.png").stat().st_size > 0   # drawn with the learnt return's panel
    line = next(x for x in out.getvalue().splitlines() if x.startswith("learnt return"))
    assert f"{len(T)} samples over 2.50 s" in line and "measured on 2 trips without" in line and "1.00/1.00/0.00" in line
    assert "1 learning step;" in line and "up to 0.050 N" in line   # the gain 0.5 of the profile's amplitude, 0.1 N
