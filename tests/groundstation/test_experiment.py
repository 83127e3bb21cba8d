"""gcs experiment without a vehicle: the statistics, the wind-induced RMSE on hand-made logs, the
tick checks, and the whole orchestration with a stand-in for ``flight.fly`` that writes logs whose
figures are known in closed form."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from groundstation.app import experiment, experiment_plots, runlog
from groundstation.app.experiment import (ExperimentError, ExperimentOptions, TickMismatchError, reduction_pct,
                                          run_experiment, summary_stats, wind_rmse_m)
from groundstation.app.mission import load_mission

from synthetic_experiment import OUTBOUND_E_M, WIND_E_M, FakeFly, NonRepeatingFly, expected_return_rmse, table

REPO = Path(__file__).resolve().parents[2]
JET_MISSION = REPO / "missions" / "jet_roundtrip.yaml"


# -- statistics ---------------------------------------------------------------------------------
def test_summary_stats_mean_and_sample_std():
    s = summary_stats([1.0, 2.0, 3.0, 4.0])
    assert s["mean"] == pytest.approx(2.5)
    # sum of squared deviations 2.25 + 0.25 + 0.25 + 2.25 = 5, over n - 1 = 3
    assert s["std"] == pytest.approx(math.sqrt(5.0 / 3.0))
    assert s["values"] == [1.0, 2.0, 3.0, 4.0]


def test_summary_stats_single_and_empty():
    assert summary_stats([0.25]) == {"mean": 0.25, "std": 0.0, "values": [0.25]}
    assert summary_stats([]) == {"mean": None, "std": None, "values": []}


def test_reduction_pct():
    assert reduction_pct(0.57, 1.0) == pytest.approx(43.0)
    assert reduction_pct(0.02, 0.01) == pytest.approx(-100.0)
    assert reduction_pct(None, 1.0) is None
    assert reduction_pct(1.0, 0.0) is None


# -- wind-induced error -------------------------------------------------------------------------
def test_wind_rmse_hand_value(tmp_path):
    # flight: return error (0.03, 0, 0) for 5 ticks then (0, 0.04, 0) for 5; twin: (0.01, 0, 0) throughout.
    # differences: (0.02, 0, 0) -> 0.0004 m^2, and (-0.01, 0.04, 0) -> 0.0017 m^2; mean 0.00105
    flight = table(tmp_path, "w", [("takeoff", [(0, 0, 0.3)] * 4), ("outbound", [(0, 0.01, 0)] * 6),
                                   ("return", [(0.03, 0, 0)] * 5 + [(0, 0.04, 0)] * 5), ("land", [(0, 0, 0.2)] * 3)])
    still = table(tmp_path, "s", [("takeoff", [(0, 0, 0.1)] * 4), ("outbound", [(0, 0.01, 0)] * 6),
                                  ("return", [(0.01, 0, 0)] * 10), ("land", [(0, 0, 0.0)] * 7)])
    assert wind_rmse_m(flight, still, "return") == pytest.approx(math.sqrt(0.00105), rel=1e-12)
    assert wind_rmse_m(flight, still, "outbound") == 0.0
    # the leg RMSE itself (runlog's, as report.json has it): sqrt((5 * 0.03^2 + 5 * 0.04^2) / 10) = sqrt(0.00125)
    legs = runlog.leg_metrics(flight, {})
    assert legs["return"].rmse_m == pytest.approx(math.sqrt(0.00125), rel=1e-12)
    assert "hold" not in legs


def test_wind_rmse_identical_flights_is_exactly_zero(tmp_path):
    legs = [("outbound", [(0.001 * k, -0.002, 0.0005) for k in range(8)]), ("return", [(0.004, 0.001, -0.003)] * 5)]
    assert wind_rmse_m(table(tmp_path, "a", legs), table(tmp_path, "b", legs), "return") == 0.0


def test_wind_rmse_refuses_different_tick_counts(tmp_path):
    flight = table(tmp_path, "w", [("outbound", [(0, 0, 0)] * 6), ("return", [(0.01, 0, 0)] * 10)])
    still = table(tmp_path, "s", [("outbound", [(0, 0, 0)] * 6), ("return", [(0.01, 0, 0)] * 9)])
    with pytest.raises(TickMismatchError, match=r"return leg: flight has 10 ticks, still-air twin has 9.*lockstep"):
        wind_rmse_m(flight, still, "return")


def test_wind_rmse_refuses_shifted_ticks(tmp_path):
    legs = [("outbound", [(0, 0, 0)] * 6), ("return", [(0.01, 0, 0)] * 10)]
    flight = table(tmp_path, "w", legs)
    still = table(tmp_path, "s", legs, t0=0.04)
    with pytest.raises(TickMismatchError, match=r"outbound leg: tick 0 is at t = 0.000 s in A but 0.040 s in B"):
        wind_rmse_m(flight, still, "outbound", ("A", "B"))


def test_wind_rmse_of_a_leg_neither_flew(tmp_path):
    legs = [("outbound", [(0, 0, 0)] * 3)]
    with pytest.raises(ExperimentError, match="return leg: neither"):
        wind_rmse_m(table(tmp_path, "a", legs), table(tmp_path, "b", legs), "return")


def test_time_aligned_twins_pair_the_legs_on_their_own_clocks(tmp_path):
    """Real-time twins tick at other times and may fly a leg a tick longer: paired on the time
    since each leg began, the twin's error interpolated. A twin whose error is the flight's,
    ticking 10 ms later and one tick longer, differs by nothing (a linear error interpolates
    exactly); a constant 1 cm offset on top gives exactly 1 cm."""
    from groundstation.app.experiment_figures import ALIGN_TIME
    ramp = [(0.001 * k, 0.0, 0.0) for k in range(20)]
    flight = table(tmp_path, "w", [("takeoff", [(0, 0, 0)] * 5), ("return", ramp)])
    # the twin: its takeoff 10 ms longer (so its leg starts later), the same ramp, one more tick
    twin_ramp = [(0.001 * k, 0.0, 0.0) for k in range(21)]
    twin = table(tmp_path, "s", [("takeoff", [(0, 0, 0)] * 5), ("return", twin_ramp)], t0=0.01)
    assert wind_rmse_m(flight, twin, "return", align=ALIGN_TIME) == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(TickMismatchError):
        wind_rmse_m(flight, twin, "return")                 # tick by tick they do not line up
    offset = table(tmp_path, "o", [("takeoff", [(0, 0, 0)] * 5),
                                   ("return", [(x, 0.01, 0.0) for x, _, _ in twin_ramp])], t0=0.01)
    assert wind_rmse_m(flight, offset, "return", align=ALIGN_TIME) == pytest.approx(0.01, rel=1e-9)
    with pytest.raises(ExperimentError, match="did not fly"):
        wind_rmse_m(flight, twin, "outbound", align=ALIGN_TIME)


# -- orchestration with a stand-in flight ---------------------------------------------------------
@pytest.fixture(scope="module")
def fake_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("exp")
    fake = FakeFly()
    mission = load_mission(JET_MISSION)
    opts = ExperimentOptions(sitl=True, lockstep=True, repeats=2, out_dir=out, fly=fake, quiet=True,
                             draw_plots=experiment_plots.write_plots)
    result = run_experiment(mission, opts)
    return result, fake, out


def test_every_flight_flown_once_with_its_seed_world_and_directory(fake_run):
    result, fake, out = fake_run
    # 4 variants x 2 seeds x (flight + twin) + 2 slow variants x 2 seeds x 2
    assert len(fake.calls) == 16 + 8
    main = [c for c in fake.calls if c[0] == "jet_roundtrip"]
    assert sorted((c[1], c[2], c[3]) for c in main) == sorted(
        (w, m, s) for w in ("jet", "still") for m in ("pd", "baseline", "map", "oracle") for s in (1, 2))
    for name, world, mode, seed, run_dir, lockstep, display, quiet, plots in main:
        assert run_dir == out / world / mode / f"seed{seed}"
        assert lockstep and quiet and display is not None and plots is False
    slow = [c for c in fake.calls if c[0] == "jet_roundtrip_slow"]
    assert sorted((c[1], c[2], c[3]) for c in slow) == sorted(
        (w, m, s) for w in ("jet", "still") for m in ("pd", "baseline") for s in (1, 2))
    assert all(c[4] == out / "slow" / c[1] / c[2] / f"seed{c[3]}" for c in slow)
    # each twin right after its flight
    for a, b in zip(fake.calls[::2], fake.calls[1::2]):
        assert (a[1], b[1]) == ("jet", "still") and a[2:4] == b[2:4]


def test_experiment_json_has_design_fields_with_hand_values(fake_run):
    result, fake, out = fake_run
    data = json.loads((out / "experiment.json").read_text())
    assert data == result.data
    assert (data["mission"], data["world"], data["repeats"]) == ("jet_roundtrip", "jet", 2)
    assert list(data["variants"]) == ["pd", "baseline", "map", "oracle"]
    for mode, v in data["variants"].items():
        for key in ("return_rmse_m", "outbound_rmse_m", "return_wind_rmse_m", "outbound_wind_rmse_m"):
            assert set(v[key]) == {"mean", "std", "values"} and len(v[key]["values"]) == 2
        want = [expected_return_rmse(mode, s) for s in (1, 2)]
        assert v["return_rmse_m"]["values"] == pytest.approx(want, rel=1e-12)
        assert v["return_rmse_m"]["std"] == pytest.approx(abs(want[1] - want[0]) / math.sqrt(2), rel=1e-9)
        assert v["return_wind_rmse_m"]["values"] == pytest.approx([WIND_E_M[mode] * 1.1, WIND_E_M[mode] * 1.2],
                                                                  rel=1e-12)
        assert v["outbound_rmse_m"]["values"] == pytest.approx([OUTBOUND_E_M + 0.002] * 2, rel=1e-12)
        assert v["outbound_wind_rmse_m"]["values"] == pytest.approx([0.002] * 2, rel=1e-9)
    assert set(data["reduction_pct"]) == {"map_vs_baseline", "oracle_vs_baseline", "wind_map_vs_baseline"}


def test_reductions_agree_with_the_values(fake_run):
    data = fake_run[0].data
    mean = {m: np.mean(v["return_rmse_m"]["values"]) for m, v in data["variants"].items()}
    wind = {m: np.mean(v["return_wind_rmse_m"]["values"]) for m, v in data["variants"].items()}
    red = data["reduction_pct"]
    assert red["map_vs_baseline"] == pytest.approx(100 * (1 - mean["map"] / mean["baseline"]), rel=1e-12)
    assert red["oracle_vs_baseline"] == pytest.approx(100 * (1 - mean["oracle"] / mean["baseline"]), rel=1e-12)
    # wind parts 0.004 vs 0.020 times the same seed factors: exactly 80 % lower
    assert red["wind_map_vs_baseline"] == pytest.approx(80.0, rel=1e-9)
    assert data["checks"]["map_return_wind_le_outbound_wind"] is False  # 4.6 mm vs 2 mm


def test_slow_comparison_pd_against_baseline(fake_run):
    slow = fake_run[0].data["slow_comparison"]
    assert slow["speed_m_s"] == 0.1 and list(slow["variants"]) == ["pd", "baseline"]
    for mode in ("pd", "baseline"):
        assert slow["variants"][mode]["return_rmse_m"]["values"] == pytest.approx(
            [expected_return_rmse(mode, s, slow=True) for s in (1, 2)], rel=1e-12)
    pd_w = np.mean(slow["variants"]["pd"]["return_wind_rmse_m"]["values"])
    bl_w = np.mean(slow["variants"]["baseline"]["return_wind_rmse_m"]["values"])
    assert slow["reduction_pct"]["wind_baseline_vs_pd"] == pytest.approx(100 * (1 - bl_w / pd_w), rel=1e-12)
    # the mission file its commands name exists and flies the return at the outbound's speed
    m = load_mission(slow["mission_file"])
    assert (m.name, m.return_leg.speed_m_s, m.outbound.speed_m_s) == ("jet_roundtrip_slow", 0.1, 0.1)


def test_extras_and_commands(fake_run):
    result, fake, out = fake_run
    data = result.data
    assert data["seeds"] == [1, 2]
    assert data["speeds_m_s"] == {"outbound": 0.1, "return": 1.0}
    jet = load_mission(JET_MISSION)
    assert data["lookahead_s"] == jet.map.lookahead_s
    # every setting that changes the figures is recorded, as in each flight's report.json
    assert data["map"]["vertical_lookahead_s"] == jet.map.vertical_lookahead_s
    assert data["estimator"]["bias_cutoff_hz"] == jet.estimator.bias_cutoff_hz
    assert data["aborted_flights"] == []
    assert data["twins_aligned"] == "ticks"           # lockstep: tick by tick
    f = next(f for f in data["flights"] if f["world"] == "jet" and f["variant"] == "map" and f["seed"] == 2)
    assert f["run_dir"] == "jet/map/seed2"
    assert f["command"].startswith("gcs fly ") and "--world jet --seed 2 --return-mode map" in f["command"]
    assert "--lockstep" in data["command"] and "--repeats 2" in data["command"]


def test_plots_written(fake_run):
    result, _, out = fake_run
    assert sorted(p.name for p in result.plots) == ["error_vs_time.png", "return_rmse.png"]
    for p in result.plots:
        assert p.stat().st_size > 5000 and p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_plot_that_fails_costs_no_figure(tmp_path):
    from rich.console import Console

    def broken(out_dir, data, outcomes):
        raise RuntimeError("no display")

    console = Console(record=True, width=200)
    result = run_experiment(load_mission(JET_MISSION), ExperimentOptions(
        repeats=1, variants=("baseline",), out_dir=tmp_path, fly=FakeFly(), console=console, slow_comparison=False,
        draw_plots=broken))
    assert result.plots == [] and result.exit_code == 0
    assert json.loads((tmp_path / "experiment.json").read_text()) == result.data
    assert "warning: plots not drawn: RuntimeError: no display" in console.export_text()


def test_no_plots_without_a_plotter(tmp_path):
    result = run_experiment(load_mission(JET_MISSION), ExperimentOptions(
        repeats=1, variants=("baseline",), out_dir=tmp_path, fly=FakeFly(), quiet=True, slow_comparison=False))
    assert result.plots == [] and not (tmp_path / "plots").exists()


def test_summary_table_prints_every_variant(fake_run):
    from rich.console import Console

    console = Console(record=True, width=160)
    experiment.print_summary(fake_run[0].data, console)
    text = console.export_text()
    main_table = text.split("first comparison")[0]
    rows = {line.split()[1]: line for line in main_table.splitlines() if line.startswith("│ ")}
    assert set(rows) == {"pd", "baseline", "map", "oracle"}
    # baseline's wind part, seeds 1 and 2: 22 and 24 mm -> 23.0 mean, std 2 / sqrt(2) = 1.4
    assert "23.0±1.4" in rows["baseline"]
    assert "-80 %" in rows["map"] and "+50 %" in rows["pd"]
    assert "its wind-induced part 80 % lower" in text


def test_aborted_flight_is_left_out_and_reported(tmp_path):
    fake = FakeFly(abort=("jet", "map", 2))
    result = run_experiment(load_mission(JET_MISSION), ExperimentOptions(
        repeats=2, variants=("baseline", "map"), out_dir=tmp_path, fly=fake, quiet=True,
        slow_comparison=False))
    assert result.data["aborted_flights"] == ["jet/map/seed2"]
    assert result.exit_code == 4
    assert result.data["variants"]["map"]["seeds"] == [1]
    assert result.data["variants"]["map"]["return_wind_rmse_m"]["values"] == pytest.approx([WIND_E_M["map"] * 1.1])


def test_misaligned_twin_fails_clearly(tmp_path):
    with pytest.raises(TickMismatchError, match=r"return leg: .*jet/baseline/seed1.* has 7 ticks, .*still/baseline/"
                                                 r"seed1.* has 8"):
        run_experiment(load_mission(JET_MISSION), ExperimentOptions(
            repeats=1, variants=("baseline",), out_dir=tmp_path, fly=FakeFly(shift_twin_ticks=True), quiet=True,
            slow_comparison=False))
    data = json.loads((tmp_path / "experiment.json").read_text())
    assert "has 7 ticks" in data["incomplete"] and len(data["flights"]) == 2


def test_ctrl_c_lands_the_flight_and_stops_the_experiment(tmp_path):
    from groundstation.app.experiment import ExperimentInterrupted

    fake = FakeFly(abort=("jet", "map", 1), abort_reason="interrupted by the user (Ctrl-C)")
    with pytest.raises(ExperimentInterrupted, match=r"after 3 of 8 flights"):
        run_experiment(load_mission(JET_MISSION), ExperimentOptions(
            repeats=2, variants=("baseline", "map"), out_dir=tmp_path, fly=fake, quiet=True,
            slow_comparison=False))
    assert len(fake.calls) == 3  # baseline seed 1, its twin, map seed 1 (interrupted): no twin, no more
    data = json.loads((tmp_path / "experiment.json").read_text())
    assert data["incomplete"] == "interrupted by the user (Ctrl-C)"
    assert data["aborted_flights"] == ["jet/map/seed1"]
    assert data["variants"]["baseline"]["seeds"] == [1] and data["variants"]["map"]["seeds"] == []


def test_still_world_mission_twins_get_their_own_directories(tmp_path):
    fake = FakeFly()
    run_experiment(load_mission(REPO / "missions" / "still_roundtrip.yaml"), ExperimentOptions(
        repeats=1, variants=("map",), out_dir=tmp_path, fly=fake, quiet=True, slow_comparison=False))
    assert [c[4] for c in fake.calls] == [tmp_path / "still" / "map" / "seed1", tmp_path / "still_twin" / "map" / "seed1"]


def test_experiment_without_sitl_is_refused():
    with pytest.raises(ExperimentError, match="--sitl is required"):
        run_experiment(load_mission(JET_MISSION), ExperimentOptions(sitl=False, fly=FakeFly()))


@pytest.mark.parametrize("world, expected", [
    ("jet", "jet"),
    ("worlds/gusty_hall.yaml", "gusty_hall"),
    ("/abs/path/to/jet2.yml", "jet2"),
    ("slow", "world_slow"),  # the slow comparison owns DIR/slow/
    ("still_again", "world_still_again"),  # --twins-floor owns DIR/still_again/
])
def test_world_directory_is_a_name_never_a_path(world, expected):
    assert experiment.world_dir_name(world) == expected


def test_flights_of_a_world_file_live_under_its_stem(tmp_path):
    mission = load_mission(JET_MISSION)
    options = ExperimentOptions(repeats=1, variants=("baseline",), world="some/dir/gusty_hall.yaml",
                                slow_comparison=False)
    plans = experiment.plan_flights(mission, options, tmp_path)
    assert [p.run_dir.relative_to(tmp_path).parts[0] for p in plans] == ["gusty_hall", "still"]
    assert plans[0].world == "some/dir/gusty_hall.yaml"  # the SITL still gets the file's path


def test_overwrite_replaces_an_earlier_experiment_and_nothing_else(tmp_path):
    from groundstation.app.rundir import RunDirError

    out = tmp_path / "exp"
    (out / "jet" / "map" / "seed1").mkdir(parents=True)
    (out / "jet" / "map" / "seed1" / "map.png").write_text("old")
    (out / "experiment.json").write_text("{}")
    options = dict(repeats=1, variants=("baseline",), out_dir=out, fly=FakeFly(), quiet=True, slow_comparison=False)
    with pytest.raises(RunDirError, match="not empty"):
        run_experiment(load_mission(JET_MISSION), ExperimentOptions(**options))
    run_experiment(load_mission(JET_MISSION), ExperimentOptions(overwrite=True, **options))
    assert not (out / "jet" / "map").exists()  # nothing of the old experiment is left beside the new
    assert json.loads((out / "experiment.json").read_text())["variants"].keys() == {"baseline"}
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    with pytest.raises(RunDirError, match="holds no experiment.json: nothing removed"):
        run_experiment(load_mission(JET_MISSION), ExperimentOptions(**dict(options, out_dir=other, overwrite=True)))
    assert (other / "notes.txt").exists()


@pytest.mark.parametrize("variants, says, never", [
    (("map",), "no reductions: they are against baseline, which was not flown", "return RMSE -"),
    (("baseline", "oracle"), "oracle against baseline:", "map against baseline"),
])
def test_with_fewer_variants_the_summary_says_only_what_was_compared(tmp_path, variants, says, never):
    from rich.console import Console

    console = Console(record=True, width=200)
    result = run_experiment(load_mission(JET_MISSION), ExperimentOptions(
        repeats=1, variants=variants, out_dir=tmp_path, fly=FakeFly(), console=console, slow_comparison=False))
    experiment.print_summary(result.data, console)
    text = console.export_text()
    assert says in text and never not in text and " -," not in text
    n = len(variants)
    assert f"({n} variant{'s' if n > 1 else ''} x 1 repeat," in text


# -- the twins' floor (--twins-floor) -----------------------------------------------------------
def test_twins_floor_flies_each_twin_again_right_after_it_and_not_in_the_slow_set(tmp_path):
    mission = load_mission(JET_MISSION)
    plans = experiment.plan_flights(mission, ExperimentOptions(repeats=2, variants=("baseline", "map"),
                                                               twins_floor=True), tmp_path)
    main = [p for p in plans if p.group == "main"]
    assert len(main) == 2 * 2 * 3
    for flight, twin, again in zip(main[::3], main[1::3], main[2::3]):
        assert (flight.world, twin.world, again.world) == ("jet", "still", "still")
        assert (flight.variant, flight.seed) == (twin.variant, twin.seed) == (again.variant, again.seed)
        assert (twin.floor, again.floor) == (False, True) and again.twin
        assert again.run_dir == tmp_path / "still_again" / again.variant / f"seed{again.seed}"
        assert again.mission == twin.mission
    assert not any(p.floor for p in plans if p.group == "slow")
    assert not any(p.floor for p in experiment.plan_flights(mission, ExperimentOptions(repeats=2), tmp_path))


def test_twins_floor_figures_in_closed_form(tmp_path):
    fake = NonRepeatingFly()
    data = run_experiment(load_mission(JET_MISSION), ExperimentOptions(
        repeats=2, variants=("baseline", "map"), out_dir=tmp_path, fly=fake, quiet=True,
        slow_comparison=False, twins_floor=True)).data
    assert len(fake.calls) == 2 * 2 * 3
    floor = data["twins_floor"]
    f_ret, f_out = NonRepeatingFly.FLOOR_RETURN_D_M, NonRepeatingFly.FLOOR_OUTBOUND_D_M
    corrected = {}
    for mode in ("baseline", "map"):
        v = floor["variants"][mode]
        assert v["return_rmse_m"]["values"] == pytest.approx([f_ret, f_ret], rel=1e-9)
        assert v["outbound_rmse_m"]["values"] == pytest.approx([f_out, f_out], rel=1e-9)
        assert v["seeds"] == [1, 2]
        # the wind-induced figure is the first twin's, as without the floor: the second is left out
        wind = [WIND_E_M[mode] * 1.1, WIND_E_M[mode] * 1.2]
        assert data["variants"][mode]["return_wind_rmse_m"]["values"] == pytest.approx(wind, rel=1e-12)
        want = [math.sqrt(max(w * w - f_ret * f_ret, 0.0)) for w in wind]
        assert floor["return_wind_rmse_floor_corrected_m"][mode]["values"] == pytest.approx(want, rel=1e-9)
        corrected[mode] = sum(want) / 2
    assert floor["reduction_pct"]["wind_map_vs_baseline"] == pytest.approx(
        100 * (1 - corrected["map"] / corrected["baseline"]), rel=1e-9)
    again = [f for f in data["flights"] if f["floor"]]
    assert sorted(f["run_dir"] for f in again) == sorted(
        f"still_again/{m}/seed{s}" for m in ("baseline", "map") for s in (1, 2))


def test_no_twins_floor_unless_asked(fake_run):
    assert "twins_floor" not in fake_run[0].data
    assert not any(f["floor"] for f in fake_run[0].data["flights"])


def test_twins_floor_option_and_summary(tmp_path):
    from groundstation.app import cli

    args = cli.build_parser().parse_args(["experiment", str(JET_MISSION), "--sitl", "--twins-floor"])
    assert args.twins_floor is True
    assert cli.build_parser().parse_args(["experiment", str(JET_MISSION), "--sitl"]).twins_floor is False
    from io import StringIO

    from rich.console import Console

    data = run_experiment(load_mission(JET_MISSION), ExperimentOptions(
        repeats=1, variants=("baseline", "map"), out_dir=tmp_path, fly=NonRepeatingFly(), quiet=True,
        slow_comparison=False, twins_floor=True)).data
    buf = StringIO()
    experiment.print_summary(data, Console(file=buf, width=200))
    text = buf.getvalue()
    assert "twins' floor (two still-air flights of one seed), mm: baseline return 3.0" in text
    assert "return wind-induced with the floor taken out, mm: baseline" in text
