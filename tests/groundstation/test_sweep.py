"""gcs sweep without a vehicle: the sweep file's checks, the grid, the table with hand values from
stand-in flights, resuming, the jet world it writes, an interrupted sweep, and the plots."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import pytest
import yaml

from groundstation.app import cli, sweep_plots
from groundstation.app.sweep import (SweepError, SweepInterrupted, SweepOptions, load_sweep, read_table, run_sweep)

from synthetic_experiment import STILL_X_M, WIND_E_M, FakeFly

REPO = Path(__file__).resolve().parents[2]
JET_MISSION = REPO / "missions" / "jet_roundtrip.yaml"
JET_WORLD = REPO / "sitl_vehicle" / "worlds" / "jet.yaml"
STILL_WORLD_FILE = REPO / "sitl_vehicle" / "worlds" / "still.yaml"


def write_sweep(tmp_path: Path, body: dict, name: str = "s.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(body, sort_keys=False))
    return path


def two_points(tmp_path: Path, **extra) -> Path:
    return write_sweep(tmp_path, {"mission": str(JET_MISSION), "grid": {"return_speed_m_s": [0.5, 2.0]},
                                  "repeats": 1, **extra})


# -- the file -----------------------------------------------------------------------------------
def test_the_grid_is_every_combination_in_the_table_order(tmp_path):
    s = load_sweep(write_sweep(tmp_path, {"mission": str(JET_MISSION), "world": str(JET_WORLD),
                                          "grid": {"jet_exit_speed_m_s": [2, 4, 8], "return_speed_m_s": [0.5, 1]}}))
    assert s.keys == ("return_speed_m_s", "jet_exit_speed_m_s")  # GRID_KEYS order, whatever the file's
    assert [tuple(p.values.values()) for p in s.points()] == [(0.5, 2.0), (0.5, 4.0), (0.5, 8.0), (1.0, 2.0),
                                                            (1.0, 4.0), (1.0, 8.0)]
    assert s.points()[0].name == "return_speed_m_s-0.5_jet_exit_speed_m_s-2"
    assert (s.repeats, s.variants, s.slow_comparison, s.name) == (3, ("baseline", "map"), False, "s")
    assert s.flights_per_point() == 2 * 3 * 2


def test_the_shipped_sweeps_load():
    for path in sorted((REPO / "missions" / "sweeps").glob("*.yaml")):
        s = load_sweep(path)
        assert s.name == path.stem and len(s.points()) > 1


@pytest.mark.parametrize("body, key, problem", [
    ({"grid": {"return_speed_m_s": [1]}}, "mission", "missing"),
    ({"mission": "M", "grid": {"return_speed_m_s": [1]}, "speed": 1}, "speed", "unknown key"),
    ({"mission": "M"}, "grid", "missing"),
    ({"mission": "M", "grid": {}}, "grid", "must give at least one parameter"),
    ({"mission": "M", "grid": {"wind_speed": [1]}}, "grid.wind_speed", "unknown key (expected one of: return_speed_m_s"),
    ({"mission": "M", "grid": {"return_speed_m_s": [1, "fast"]}}, "grid.return_speed_m_s[1]", "must be a finite number"),
    ({"mission": "M", "grid": {"return_speed_m_s": []}}, "grid.return_speed_m_s", "must list at least one value"),
    ({"mission": "M", "grid": {"return_speed_m_s": [1, 1.0]}}, "grid.return_speed_m_s", "a value is repeated"),
    ({"mission": "M", "grid": {"return_speed_m_s": [1, -1]}}, "grid.return_speed_m_s", "must be > 0, got -1"),
    ({"mission": "M", "grid": {"lookahead_s": [0.1, 9]}}, "grid.lookahead_s", "must be in 0 .. 5 s, got 9"),
    ({"mission": "M", "grid": {"link_loss": [0, 1.5]}}, "grid.link_loss", "1.5: must be in [0, 1), got 1.5"),
    ({"mission": "M", "grid": {"link_delay_ms": [20], "link_jitter_ms": [10, 30]}}, "grid.link_jitter_ms",
     "30: must not exceed link_delay_ms 20"),
    ({"mission": "M", "grid": {"jet_exit_speed_m_s": [4]}}, "grid.jet_exit_speed_m_s",
     "needs the world as a YAML file to change, but the world is 'jet'"),
    ({"mission": "M", "world": str(STILL_WORLD_FILE), "grid": {"jet_exit_speed_m_s": [4]}},
     "grid.jet_exit_speed_m_s", "has no jet component to change"),
    ({"mission": "M", "world": "nowhere/jet.yaml", "grid": {"return_speed_m_s": [1]}}, "world", "no such world file"),
    ({"mission": "nowhere/m.yaml", "grid": {"return_speed_m_s": [1]}}, "mission", "no such mission file: "),
    ({"mission": "M", "grid": {"return_speed_m_s": [1]}, "variants": ["pd", "map"]}, "variants",
     "must include baseline and map"),
    ({"mission": "M", "grid": {"return_speed_m_s": [1]}, "variants": ["baseline", "fast"]}, "variants[1]",
     "must be one of pd, baseline, map, oracle"),
    ({"mission": "M", "grid": {"return_speed_m_s": [1]}, "repeats": 0}, "repeats", "must be >= 1, got 0"),
    ({"mission": "M", "grid": {"return_speed_m_s": [1]}, "slow_comparison": "yes"}, "slow_comparison",
     "must be true or false"),
    ({"mission": "M", "grid": {"return_speed_m_s": list(range(1, 102)), "link_delay_ms": list(range(101))}},
     "grid", "10201 points: more than 10000"),
])
def test_a_bad_sweep_file_names_the_file_the_key_and_the_problem(tmp_path, body, key, problem):
    body = {k: (str(JET_MISSION) if v == "M" else v) for k, v in body.items()}
    path = write_sweep(tmp_path, body)
    with pytest.raises(SweepError) as err:
        load_sweep(path)
    assert str(err.value).startswith(f"{path}: {key}: ") and problem in str(err.value), str(err.value)


def test_a_bad_sweep_file_exits_2_before_anything_flies(tmp_path, capsys):
    path = write_sweep(tmp_path, {"mission": str(JET_MISSION), "grid": {"return_speed_m_s": [0]}})
    assert cli.main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 2
    assert f"gcs sweep: {path}: grid.return_speed_m_s: must be > 0, got 0" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_a_sweep_whose_mission_is_bad_names_the_mission(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nroute: {a_ned_m: [0, 0, -1], b_ned_m: [0, 1, -1]}\nreturn: {speed_m_s: -1}\n")
    path = write_sweep(tmp_path, {"mission": "bad.yaml", "grid": {"return_speed_m_s": [1]}})
    assert cli.main(["sweep", str(path)]) == 2
    assert f"{bad}: return.speed_m_s: must be > 0" in capsys.readouterr().err


def test_cli_sweep_refuses_bad_jobs(tmp_path, capsys):
    assert cli.main(["sweep", str(two_points(tmp_path)), "--jobs", "0"]) == 2
    assert "argument --jobs: must be >= 1, got 0" in capsys.readouterr().err


# -- running with stand-in flights ---------------------------------------------------------------
def test_two_points_give_a_table_with_hand_values(tmp_path):
    fake = FakeFly()
    out = tmp_path / "out"
    result = run_sweep(load_sweep(two_points(tmp_path)), SweepOptions(out_dir=out, fly=fake, quiet=True,
                                                                      draw_plots=sweep_plots.write_plots))
    # 2 points x (baseline, map) x seed 1 x (flight, twin); the return speed reaches each flight's mission
    assert sorted((c[1], c[2]) for c in fake.calls) == sorted([("jet", "baseline"), ("still", "baseline"),
                                                                ("jet", "map"), ("still", "map")] * 2)
    assert [c[4].relative_to(out).parts[:2] for c in fake.calls[:1]] == [("points", "return_speed_m_s-0.5")]
    rows = read_table(out / "sweep.csv")
    assert [r["point"] for r in rows] == ["return_speed_m_s-0.5", "return_speed_m_s-2"]
    assert [r["return_speed_m_s"] for r in rows] == [0.5, 2.0]
    # FakeFly: return error (STILL_X, WIND_E (1 + seed/10), 0) in wind, (STILL_X, 0, 0) in still air; seed 1
    wind = {m: WIND_E_M[m] * 1.1 for m in ("baseline", "map")}
    ret = {m: math.hypot(STILL_X_M[m], wind[m]) for m in ("baseline", "map")}
    for r in rows:
        for m in ("baseline", "map"):
            assert r[f"{m}_return_rmse_m"] == pytest.approx(ret[m], rel=1e-12)
            assert r[f"{m}_return_wind_rmse_m"] == pytest.approx(wind[m], rel=1e-9)
            assert r[f"{m}_wind_share"] == pytest.approx(wind[m] / ret[m], rel=1e-9)
        assert r["reduction_pct"] == pytest.approx(100 * (1 - ret["map"] / ret["baseline"]), rel=1e-9)
        assert r["wind_reduction_pct"] == pytest.approx(80.0, rel=1e-9)
        assert (r["flights"], r["aborted_flights"], r["repeats"]) == (4, 0, 1)
        data = json.loads((out / r["experiment"]).read_text())
        assert data["reduction_pct"]["map_vs_baseline"] == r["reduction_pct"]
        assert data["speeds_m_s"]["return"] == r["return_speed_m_s"]
    assert [r["point"] for r in result.rows] == [r["point"] for r in rows] and result.skipped == []
    assert [p.name for p in result.files if p.suffix == ".png"] == ["reduction_vs_return_speed_m_s.png"]
    png = out / "plots" / "reduction_vs_return_speed_m_s.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000


def test_parquet_only_where_pyarrow_is_importable(tmp_path):
    try:
        import pyarrow  # noqa: F401
        have = True
    except ImportError:
        have = False
    out = tmp_path / "out"
    run_sweep(load_sweep(two_points(tmp_path)), SweepOptions(out_dir=out, fly=FakeFly(), quiet=True))
    assert (out / "sweep.parquet").is_file() == have and (out / "sweep.csv").is_file()


class NoFlights:
    def __call__(self, mission, options):
        raise AssertionError(f"flew {options.out_dir}, which was finished")


def test_a_rerun_skips_the_finished_points_and_flies_an_unfinished_one_again(tmp_path):
    out = tmp_path / "out"
    sweep = load_sweep(two_points(tmp_path))
    first = run_sweep(sweep, SweepOptions(out_dir=out, fly=FakeFly(), quiet=True))
    table = (out / "sweep.csv").read_text()
    again = run_sweep(sweep, SweepOptions(out_dir=out, fly=NoFlights(), quiet=True))
    assert again.skipped == ["return_speed_m_s-0.5", "return_speed_m_s-2"]
    assert [r["reduction_pct"] for r in again.rows] == [r["reduction_pct"] for r in first.rows]
    # columns other than the wall time are unchanged
    assert [line.split(",")[:-2] for line in (out / "sweep.csv").read_text().splitlines()] == \
           [line.split(",")[:-2] for line in table.splitlines()]
    # a point whose experiment stopped early is flown again, and only that one
    exp = out / "points" / "return_speed_m_s-2" / "experiment.json"
    data = json.loads(exp.read_text())
    data["incomplete"] = "interrupted by the user (Ctrl-C)"
    exp.write_text(json.dumps(data))
    (exp.parent / "leftover.txt").write_text("from the interrupted run")
    fake = FakeFly()
    third = run_sweep(sweep, SweepOptions(out_dir=out, fly=fake, quiet=True))
    assert third.skipped == ["return_speed_m_s-0.5"] and len(fake.calls) == 4
    assert all(c[4].relative_to(out).parts[1] == "return_speed_m_s-2" for c in fake.calls)
    assert not (exp.parent / "leftover.txt").exists()
    assert "incomplete" not in json.loads(exp.read_text())


def test_a_point_finished_with_other_settings_is_refused(tmp_path):
    out = tmp_path / "out"
    run_sweep(load_sweep(two_points(tmp_path)), SweepOptions(out_dir=out, fly=FakeFly(), quiet=True))
    changed = load_sweep(two_points(tmp_path, repeats=2))
    with pytest.raises(SweepError, match=r"experiment.json: sweep.key: this point was finished with other settings"):
        run_sweep(changed, SweepOptions(out_dir=out, fly=NoFlights(), quiet=True))


def test_an_out_dir_that_is_not_a_sweeps_is_refused(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    assert cli.main(["sweep", str(two_points(tmp_path)), "--out", str(out)]) == 2
    assert "not empty and holds no sweep.json" in capsys.readouterr().err
    assert [p.name for p in out.iterdir()] == ["notes.txt"]


def test_jet_exit_speed_writes_the_points_world(tmp_path):
    fake = FakeFly()
    out = tmp_path / "out"
    sweep = load_sweep(write_sweep(tmp_path, {"mission": str(JET_MISSION), "world": str(JET_WORLD),
                                              "grid": {"jet_exit_speed_m_s": [3.5]}, "repeats": 1}))
    run_sweep(sweep, SweepOptions(out_dir=out, fly=fake, quiet=True))
    world = out / "worlds" / "jet_exit3.5.yaml"
    data = yaml.safe_load(world.read_text())
    original = yaml.safe_load(JET_WORLD.read_text())
    assert [c["exit_speed_m_s"] for c in data["wind"] if c["type"] == "jet"] == [3.5]
    original["wind"][0]["exit_speed_m_s"] = 3.5
    assert data == original  # nothing else changed
    assert sorted({c[1] for c in fake.calls}) == sorted({str(world.resolve()), "still"})


def test_an_interrupted_sweep_keeps_the_finished_points_and_resumes(tmp_path):
    out = tmp_path / "out"
    sweep = load_sweep(two_points(tmp_path))
    fake = FakeFly(abort=("jet", "map", 1), abort_reason="interrupted by SIGTERM")

    class SecondPointInterrupted(FakeFly):
        def __call__(self, mission, options):
            if mission.return_leg.speed_m_s == 2.0:
                return fake(mission, options)
            return super().__call__(mission, options)

    with pytest.raises(SweepInterrupted, match=r"interrupted by SIGTERM after 3 of 4 flights.*1 of 2 points finished"
                                               rf".*resume with: gcs sweep {re.escape(str(sweep.path))} --out {re.escape(str(out))}$"):
        run_sweep(sweep, SweepOptions(out_dir=out, fly=SecondPointInterrupted(), quiet=True))
    assert [r["point"] for r in read_table(out / "sweep.csv")] == ["return_speed_m_s-0.5"]
    again = FakeFly()
    result = run_sweep(sweep, SweepOptions(out_dir=out, fly=again, quiet=True))
    assert result.skipped == ["return_speed_m_s-0.5"] and len(again.calls) == 4
    assert [r["point"] for r in read_table(out / "sweep.csv")] == ["return_speed_m_s-0.5", "return_speed_m_s-2"]


def test_progress_lines_count_flights_and_give_an_eta(tmp_path):
    from rich.console import Console

    console = Console(record=True, width=200)
    run_sweep(load_sweep(two_points(tmp_path)), SweepOptions(out_dir=tmp_path / "out", fly=FakeFly(),
                                                             console=console))
    lines = [line for line in console.export_text().splitlines() if "flights, point" in line]
    assert [line.split("]")[0] for line in lines] == [f"[{k}/8 flights, point {1 + (k - 1) // 4}/2" for k in
                                                      range(1, 9)]
    assert all("ETA " in line for line in lines) and lines[-1].endswith("ETA 0m00s")
