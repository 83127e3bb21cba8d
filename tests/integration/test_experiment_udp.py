"""gcs experiment against the SITL over real UDP, in lockstep: a complete short experiment, its
repeatability, the still-air twin identity, and the comparison on the shipped jet mission."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from groundstation.app import runlog
from groundstation.app.experiment import ExperimentOptions, run_experiment
from groundstation.app.mission import RETURN_MODES, load_mission

pytestmark = pytest.mark.sitl

REPO = Path(__file__).resolve().parents[2]
SHORT = REPO / "missions" / "short_experiment.yaml"
JET = REPO / "missions" / "jet_roundtrip.yaml"
FIGURES = ("return_rmse_m", "outbound_rmse_m", "return_wind_rmse_m", "outbound_wind_rmse_m")
RUN_FILES = ("flight.csv", "map.npz", "report.json", "telemetry.tlog")


@pytest.fixture(scope="module")
def short_run(tmp_path_factory, gcs):
    """The short mission, 2 repeats, every variant, with the slow comparison: 24 flights, two at a time."""
    out = tmp_path_factory.mktemp("short_experiment")
    proc = gcs("experiment", str(SHORT), "--sitl", "--lockstep", "--repeats", "2", "--jobs", "2", "--out", str(out))
    assert proc.returncode == 0, proc.stderr + proc.stdout[-2000:]
    return out, json.loads((out / "experiment.json").read_text()), proc.stdout


def test_experiment_json_complete(short_run):
    out, data, _ = short_run
    assert (data["mission"], data["world"], data["repeats"]) == ("short_experiment", "jet", 2)
    assert list(data["variants"]) == list(RETURN_MODES)
    for mode, v in data["variants"].items():
        for key in FIGURES:
            st = v[key]
            assert len(st["values"]) == 2 and all(x > 0.0 for x in st["values"]), (mode, key, st)
            assert st["mean"] == pytest.approx(np.mean(st["values"]), rel=1e-12)
            assert st["std"] == pytest.approx(np.std(st["values"], ddof=1), rel=1e-9, abs=1e-15)
    assert set(data["reduction_pct"]) == {"map_vs_baseline", "oracle_vs_baseline", "wind_map_vs_baseline"}
    assert data["aborted_flights"] == [] and len(data["flights"]) == 24
    assert data["seeds"] == [1, 2]
    slow = data["slow_comparison"]
    assert slow["speed_m_s"] == 0.3 and list(slow["variants"]) == ["pd", "baseline"]


def test_reductions_agree_with_their_values(short_run):
    data = short_run[1]
    mean = {m: float(np.mean(v["return_rmse_m"]["values"])) for m, v in data["variants"].items()}
    wind = {m: float(np.mean(v["return_wind_rmse_m"]["values"])) for m, v in data["variants"].items()}
    red = data["reduction_pct"]
    assert red["map_vs_baseline"] == pytest.approx(100.0 * (1.0 - mean["map"] / mean["baseline"]), rel=1e-12)
    assert red["oracle_vs_baseline"] == pytest.approx(100.0 * (1.0 - mean["oracle"] / mean["baseline"]), rel=1e-12)
    assert red["wind_map_vs_baseline"] == pytest.approx(100.0 * (1.0 - wind["map"] / wind["baseline"]), rel=1e-12)


def test_every_flight_has_its_run_directory_and_its_own_figures(short_run):
    out, data, _ = short_run
    for f in data["flights"]:
        run_dir = out / f["run_dir"]
        for name in RUN_FILES:
            assert (run_dir / name).is_file(), run_dir / name
        report = runlog.read_report(run_dir / "report.json")
        assert (report["world"], report["seed"], report["return_mode"]) == (f["world"], f["seed"], f["variant"])
        # the experiment's leg figures are report.json's, recomputed from flight.csv
        assert f["return_rmse_m"] == pytest.approx(report["legs"]["return"]["rmse_m"], rel=1e-12)
        assert f["outbound_rmse_m"] == pytest.approx(report["legs"]["outbound"]["rmse_m"], rel=1e-12)


def test_wind_figure_recomputed_from_the_two_logs(short_run):
    out, data, _ = short_run
    row = next(r for r in data["per_seed"] if r["variant"] == "map" and r["seed"] == 2)
    wind = runlog.read_flight_csv(out / "jet" / "map" / "seed2" / "flight.csv")
    still = runlog.read_flight_csv(out / "still" / "map" / "seed2" / "flight.csv")
    mw, ms = wind.phase == "return", still.phase == "return"
    np.testing.assert_array_equal(wind.columns["t_s"][mw], still.columns["t_s"][ms])
    d = (wind.vec("pos", "m")[mw] - wind.vec("ref", "m")[mw]) - (still.vec("pos", "m")[ms] - still.vec("ref", "m")[ms])
    assert row["return_wind_rmse_m"] == pytest.approx(float(np.sqrt(np.mean(np.sum(d * d, axis=1)))), rel=1e-12)


def test_summary_table_and_plots(short_run):
    out, _, stdout = short_run
    for mode in RETURN_MODES:
        assert f"│ {mode}" in stdout
    assert "map against baseline: return RMSE" in stdout and "the paper's first comparison" in stdout
    for name in ("return_rmse.png", "error_vs_time.png"):
        p = out / "plots" / name
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 10000


def test_same_command_twice_gives_the_same_figures(short_run, tmp_path, gcs):
    """A seed fixes the whole experiment: twice the same command, the same RMSE values exactly; and
    a repeat's figures do not depend on which other variants flew beside it."""
    runs = []
    for name in ("a", "b"):
        proc = gcs("experiment", str(SHORT), "--sitl", "--lockstep", "--variants", "map", "--repeats", "1",
                   "--no-slow-comparison", "--no-plots", "--out", str(tmp_path / name))
        assert proc.returncode == 0, proc.stderr
        runs.append(json.loads((tmp_path / name / "experiment.json").read_text())["variants"]["map"])
    for key in FIGURES:
        assert runs[0][key]["values"] == runs[1][key]["values"]
        assert runs[0][key]["values"][0] == short_run[1]["variants"]["map"][key]["values"][0]


def test_one_job_flies_what_two_jobs_flew(short_run, tmp_path, gcs):
    """--jobs 1 and --jobs 2 fly the same flights: byte-identical flight.csv, the same figures."""
    out2, data2, _ = short_run
    out1 = tmp_path / "one"
    proc = gcs("experiment", str(SHORT), "--sitl", "--lockstep", "--variants", "baseline,map", "--repeats", "1",
               "--no-slow-comparison", "--no-plots", "--jobs", "1", "--out", str(out1))
    assert proc.returncode == 0, proc.stderr
    data1 = json.loads((out1 / "experiment.json").read_text())
    assert len(data1["flights"]) == 4
    for f in data1["flights"]:
        assert (out1 / f["run_dir"] / "flight.csv").read_bytes() == (out2 / f["run_dir"] / "flight.csv").read_bytes()
        twin = next(g for g in data2["flights"] if g["run_dir"] == f["run_dir"])
        assert (f["return_rmse_m"], f["outbound_rmse_m"]) == (twin["return_rmse_m"], twin["outbound_rmse_m"])
    for mode in ("baseline", "map"):
        for key in FIGURES:
            assert data1["variants"][mode][key]["values"][0] == data2["variants"][mode][key]["values"][0]


def test_still_air_flight_and_its_twin_differ_by_exactly_zero(tmp_path):
    result = run_experiment(load_mission(SHORT), ExperimentOptions(
        lockstep=True, variants=("baseline",), repeats=1, world="still", out_dir=tmp_path, slow_comparison=False,
        quiet=True))
    v = result.data["variants"]["baseline"]
    assert v["return_wind_rmse_m"]["values"] == [0.0] and v["outbound_wind_rmse_m"]["values"] == [0.0]
    assert v["return_rmse_m"]["values"][0] > 0.0  # the flights did fly: their own error is not zero
    a = (tmp_path / "still" / "baseline" / "seed1" / "flight.csv").read_text()
    b = (tmp_path / "still_twin" / "baseline" / "seed1" / "flight.csv").read_text()
    assert a == b


def test_map_beats_baseline_and_oracle_beats_pd_on_the_jet_mission(tmp_path):
    result = run_experiment(load_mission(JET), ExperimentOptions(
        lockstep=True, repeats=1, out_dir=tmp_path, slow_comparison=False, quiet=True))
    v = {m: result.data["variants"][m]["return_rmse_m"]["mean"] for m in RETURN_MODES}
    assert v["map"] < v["baseline"], v
    assert v["oracle"] < v["pd"], v
    w = {m: result.data["variants"][m]["return_wind_rmse_m"]["mean"] for m in RETURN_MODES}
    assert w["map"] < w["baseline"] < w["pd"], w


def test_in_lockstep_the_twins_floor_is_exactly_zero(tmp_path):
    """--twins-floor on the simulated vehicle in lockstep: the twin flown again repeats itself
    byte for byte, so the floor is 0 and taking it out leaves the wind-induced figure as it was."""
    result = run_experiment(load_mission(SHORT), ExperimentOptions(
        lockstep=True, variants=("baseline",), repeats=1, out_dir=tmp_path, slow_comparison=False, quiet=True,
        twins_floor=True))
    floor = result.data["twins_floor"]
    assert floor["variants"]["baseline"]["return_rmse_m"]["values"] == [0.0]
    assert floor["variants"]["baseline"]["outbound_rmse_m"]["values"] == [0.0]
    wind = result.data["variants"]["baseline"]["return_wind_rmse_m"]["values"]
    assert wind[0] > 0.0 and floor["return_wind_rmse_floor_corrected_m"]["baseline"]["values"] == wind
    a = (tmp_path / "still" / "baseline" / "seed1" / "flight.csv").read_bytes()
    assert (tmp_path / "still_again" / "baseline" / "seed1" / "flight.csv").read_bytes() == a
