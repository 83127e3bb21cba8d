"""The end-of-flight summary, `gcs report RUN_DIR` and `gcs map show MAP.npz` on a synthetic run."""

import io
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import matplotlib.figure
from matplotlib import image as mpimg
from rich.console import Console

from groundstation.app import plots, report, runlog
from groundstation.app.atomic import write_json_atomic
from synthetic_run import OUTBOUND_RMSE_M, RETURN_MAX_M, RETURN_RMSE_M, make_run


def _console():
    buf = io.StringIO()
    return Console(file=buf, width=160), buf


def test_summary_has_leg_figures_durations_and_files(tmp_path):
    run = make_run(tmp_path / "run")
    console, buf = _console()
    report.print_summary(run, console)
    out = buf.getvalue()
    assert f"{OUTBOUND_RMSE_M:.4f}" in out and "0.0300" in out  # outbound RMSE and max: 0.03 m
    assert f"{RETURN_RMSE_M:.4f}" == "0.0316" and "0.0316" in out  # sqrt(0.001) = 0.0316
    assert f"{RETURN_MAX_M:.4f}" in out
    assert "1.02" in out and "0.20" in out  # 51 and 10 ticks of 20 ms
    assert "outbound 1.02 s" in out and "hold 0.20 s" in out and "flight 1.82 s (91 ticks)" in out
    assert "not aborted" in out
    for name in ("flight.csv", "report.json", "map.npz"):
        assert str(run / name) in out


def test_summary_shows_abort_reason(tmp_path):
    run = make_run(tmp_path / "run", aborted=True)
    console, buf = _console()
    report.print_summary(run, console)
    assert "ABORTED: tracking error 0.7 m > 0.6 m" in buf.getvalue()


def test_summary_shows_optional_report_keys(tmp_path):
    run = make_run(tmp_path / "run")
    data = runlog.read_report(run / "report.json")
    data.update(vehicle_time_s=40.0, wall_time_s=8.0, world="jet", seed=1, warnings=["map.npz not written: disk full"])
    write_json_atomic(run / "report.json", data)
    console, buf = _console()
    report.print_summary(run, console)
    out = buf.getvalue()
    assert "40.00 s of vehicle time in 8.00 s of wall time (5.0x real time) on world jet, seed 1" in out
    assert "warning: map.npz not written: disk full" in out
    assert "vehicle:" not in out   # no response_lag in the report


def test_summary_shows_the_vehicles_response_and_skips_what_it_cannot_read(tmp_path):
    run = make_run(tmp_path / "run")
    data = runlog.read_report(run / "report.json")
    data["response_lag"] = {"identified_lag_s": 0.2191, "return_response": {
        "ticks": 225, "r2_ne": [0.905, 0.982], "residual_ne": [0.0145, 0.0121], "residual_force_ne_n": [0.2183, 0.1822]}}
    write_json_atomic(run / "report.json", data)
    console, buf = _console()
    report.print_summary(run, console)
    assert ("vehicle: response lag 0.219 s identified in flight; on the return its thrust direction departed from "
            "that response by 0.218/0.182 N rms (N/E at hover thrust; R^2 0.91/0.98)") in buf.getvalue()
    for damaged in ({"identified_lag_s": None, "return_response": None}, {"return_response": {"r2_ne": "x"}}, "x"):
        data["response_lag"] = damaged
        write_json_atomic(run / "report.json", data)
        console, buf = _console()
        report.print_summary(run, console)
        assert "vehicle:" not in buf.getvalue()


def test_report_command_rebuilds_plots(tmp_path):
    run = make_run(tmp_path / "run")
    console, buf = _console()
    assert report.report_command(run, console) == 0
    for name in ("error.png", "force.png", "topview.png"):
        assert (run / "plots" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert str(run / "plots" / name) in buf.getvalue()


def test_report_command_notes_what_it_skipped(tmp_path):
    run = make_run(tmp_path / "run", with_true=False, with_map=False)
    console, buf = _console()
    assert report.report_command(run, console) == 0
    assert "note: topview.png: no map.npz" in buf.getvalue()


@pytest.mark.parametrize("damage, needle", [
    (lambda run: (run / "report.json").unlink(), "report.json: no such file"),
    (lambda run: (run / "report.json").write_text("{not json"), "report.json: not valid JSON"),
    (lambda run: (run / "flight.csv").unlink(), "flight.csv: no such file"),
    (lambda run: (run / "flight.csv").write_text("t_s,phase\n0,outbound\n"), "flight.csv: missing column"),
    (lambda run: (run / "map.npz").write_bytes(b"garbage"), "map.npz: not a .npz map"),
])
def test_report_command_exits_2_naming_the_file(tmp_path, capsys, damage, needle):
    run = make_run(tmp_path / "run")
    damage(run)
    console, _ = _console()
    assert report.report_command(run, console) == 2
    assert needle in capsys.readouterr().err


@pytest.mark.parametrize("holder, what", [("experiment.json", "an experiment's"), ("sweep.json", "a sweep's")])
def test_report_command_on_an_experiment_names_it_and_one_of_its_flights(tmp_path, capsys, holder, what):
    exp = tmp_path / "exp"
    run = make_run(exp / "jet" / "map" / "seed1")
    (exp / holder).write_text("{}")
    assert report.report_command(exp) == 2
    err = capsys.readouterr().err
    assert f"{exp}: {what} directory ({holder}), not a flight's" in err
    assert f"e.g. gcs report {run}" in err


def test_report_command_on_a_run_that_never_flew_draws_nothing_and_says_so(tmp_path):
    run = make_run(tmp_path / "run")
    (run / "flight.csv").unlink()
    shutil.rmtree(run / "plots", ignore_errors=True)
    data = json.loads((run / "report.json").read_text())
    data.update(legs={}, aborted=True, abort_reason="did not start: no heartbeat")
    (run / "report.json").write_text(json.dumps(data))
    console, buf = _console()
    assert report.report_command(run, console) == 0
    out = buf.getvalue()
    assert "the flight never started: no plots drawn" in out
    assert "plots rebuilt: none\n" in out and not (run / "plots").exists()


def test_report_command_on_missing_directory(tmp_path, capsys):
    assert report.report_command(tmp_path / "nope") == 2
    assert "nope: no such run directory" in capsys.readouterr().err


def test_map_show_prints_contents_and_draws_beside_the_map(tmp_path):
    run = make_run(tmp_path / "run")
    console, buf = _console()
    assert report.map_show_command(run / "map.npz", console) == 0
    out = buf.getvalue()
    assert "51 samples" in out
    assert "time 0.20 .. 1.20 s" in out  # 0.2 s + 50 * 20 ms
    assert "-1.000" in out and "+1.000" in out  # east extent
    assert "+0.100" in out and "+0.300" in out and "+0.200" in out  # force north min, max, mean
    torque_z = next(line for line in out.splitlines() if "torque z" in line)
    assert torque_z.split()[2:] == ["+1.000", "+1.000", "+1.000", "mN", "m"]  # 0.001 N m, shown in mN m
    assert "rate_hz=50" in out
    png = run / "map.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert f"drawn to {png}" in out


def test_map_show_prints_the_trips_and_spread_of_a_merged_map(tmp_path):
    from groundstation.app.mapfile import load_map, save_map

    run = make_run(tmp_path / "run")
    dmap = load_map(run / "map.npz")
    n = len(dmap)
    dmap.extra = {"trips": np.full(n, 3.0), "force_std_ned_n": np.full((n, 3), 0.004)}
    save_map(run / "merged.npz", dmap)
    console, buf = _console()
    assert report.map_show_command(run / "merged.npz", console) == 0
    out = buf.getvalue()
    spread_n = next(line for line in out.splitlines() if "spread over trips N" in line)
    assert spread_n.split()[-4:] == ["+0.004", "+0.004", "+0.004", "N"]
    trips = next(line for line in out.splitlines() if line.split()[:1] == ["trips"])
    assert trips.split()[1:] == ["3", "3", "3.0"]


@pytest.mark.parametrize("content, needle", [
    (None, "no such file"),
    (b"garbage", "not a .npz map"),
    ("no_force", "force_ned_n"),
])
def test_map_show_exits_2_naming_the_file(tmp_path, capsys, content, needle):
    path = tmp_path / "map.npz"
    if content == "no_force":
        np.savez(path, pos_ned_m=np.zeros((2, 3)))
    elif content is not None:
        path.write_bytes(content)
    assert report.map_show_command(path) == 2
    err = capsys.readouterr().err
    assert str(path) in err and needle in err


def test_a_picture_that_cannot_be_written_is_named_and_exits_2(tmp_path, capsys, monkeypatch):
    run = make_run(tmp_path / "run")

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", full_disk)
    assert report.map_show_command(run / "map.npz", _console()[0]) == 2
    err = capsys.readouterr().err
    assert f"{run / 'map.png'}: cannot write the picture (cannot write: [Errno 28] No space left" in err
    assert report.report_command(run, _console()[0]) == 2
    assert f"{run / 'plots' / 'error.png'}: cannot write: [Errno 28] No space left" in capsys.readouterr().err
    assert not [p for p in run.rglob(".*.tmp")]  # the temporaries went with the failed writes


# -- on a real flight: `gcs fly --sitl --lockstep` of the short jet mission, as a user runs it ------

ROOT = Path(__file__).resolve().parents[2]
GCS_TIMEOUT_S = 300


def _gcs(*args, cwd=ROOT):
    exe = Path(sys.executable).parent / "gcs"
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "groundstation.app.cli"]
    env = {k: v for k, v in os.environ.items() if k != "COLUMNS"}  # piped, as in CI: no width given
    return subprocess.run(cmd + [str(a) for a in args], cwd=cwd, capture_output=True, text=True,
                          timeout=GCS_TIMEOUT_S, env=env)


@pytest.fixture(scope="module")
def flown_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("short_jet") / "run"
    proc = _gcs("fly", ROOT / "missions" / "short_jet.yaml", "--sitl", "--lockstep", "--no-dashboard", "--out", out)
    assert proc.returncode == 0, proc.stderr
    return out, proc


@pytest.mark.sitl
def test_flight_prints_plain_progress_and_the_summary(flown_run):
    out, proc = flown_run
    for phase in ("takeoff", "outbound", "hold", "return", "land"):
        assert f"phase {phase} (planned" in proc.stdout
    assert "Flight done at t" in proc.stdout
    table = runlog.read_report(out / "report.json")
    assert f"{table['legs']['return']['rmse_m']:.4f}" in proc.stdout  # the summary's table
    # piped: no line broken at 80 columns, none ending in spaces
    lines = proc.stdout.splitlines()
    assert any(line.startswith("map: the record is moved") and line.endswith("(vehicle EKF2_MCOEF)")
               for line in lines), proc.stdout
    assert [line for line in lines if line != line.rstrip()] == []


@pytest.mark.sitl
def test_report_and_map_show_on_a_flight(flown_run, tmp_path):
    out, _ = flown_run
    run = tmp_path / "copy"
    shutil.copytree(out, run)
    for png in (run / "plots").glob("*.png"):
        png.unlink()
    proc = _gcs("report", run)
    assert proc.returncode == 0, proc.stderr
    for name in ("error.png", "force.png", "topview.png"):
        path = run / "plots" / name
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert mpimg.imread(path).shape[0] > 200
    proc = _gcs("map", "show", run / "map.npz")
    assert proc.returncode == 0, proc.stderr
    samples = len(np.load(run / "map.npz")["t_s"])
    assert f"{samples} samples" in proc.stdout
    assert (run / "map.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    (run / "report.json").write_text('{"mission": ')
    proc = _gcs("report", run)
    assert proc.returncode == 2 and f"{run / 'report.json'}: not valid JSON" in proc.stderr
    data = (run / "map.npz").read_bytes()
    (run / "map.npz").write_bytes(data[: len(data) // 2])  # a crash mid-write, without the atomic rename
    proc = _gcs("map", "show", run / "map.npz")
    assert proc.returncode == 2 and str(run / "map.npz") in proc.stderr
