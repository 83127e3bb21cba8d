"""Experiments in a process pool without a vehicle: the same experiment.json as one after another,
errors and stops of flights in worker processes, and ``--jobs`` on the command line."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from groundstation.app import cli
from groundstation.app.experiment import ExperimentOptions, run_experiment
from groundstation.app.experiment_pool import ProcessPool
from groundstation.app.mission import load_mission
from groundstation.link.session import NoLinkError

from synthetic_experiment import FailingFly, FakeFly

REPO = Path(__file__).resolve().parents[2]
JET_MISSION = REPO / "missions" / "jet_roundtrip.yaml"
HERE = Path(__file__).resolve().parent
WAIT_S = 60.0
"""Wall seconds a test waits for a program's step before it fails (bounded polling, no timing)."""
RUN_SPECIFIC = ("wall_time_s", "finished_utc")
"""experiment.json's keys that say when and how fast it ran, not what was flown."""


def figures_of(out: Path) -> dict:
    """experiment.json of ``out`` without the run-specific keys, its own directory written ``<OUT>``."""
    data = json.loads((out / "experiment.json").read_text().replace(str(out), "<OUT>"))
    return {k: v for k, v in data.items() if k not in RUN_SPECIFIC}


def test_two_jobs_write_the_experiment_json_of_one(tmp_path):
    mission = load_mission(JET_MISSION)
    for jobs in (1, 2):
        run_experiment(mission, ExperimentOptions(repeats=2, variants=("baseline", "map"), out_dir=tmp_path / f"j{jobs}",
                                                  fly=FakeFly(), quiet=True, jobs=jobs))
    one, two = figures_of(tmp_path / "j1"), figures_of(tmp_path / "j2")
    assert len(one["flights"]) == 16 and one["variants"]["map"]["return_rmse_m"]["values"]
    assert one == two  # the flights in the plan's order, whichever finished first
    for f in one["flights"]:
        a = (tmp_path / "j1" / f["run_dir"] / "flight.csv").read_bytes()
        assert a == (tmp_path / "j2" / f["run_dir"] / "flight.csv").read_bytes()


def test_a_flight_that_cannot_start_in_a_worker_raises_its_own_error(tmp_path):
    with pytest.raises(NoLinkError, match="no heartbeat from a vehicle on udpin:127.0.0.1:1 within 0.5 s"):
        run_experiment(load_mission(JET_MISSION), ExperimentOptions(
            repeats=1, variants=("baseline", "map"), out_dir=tmp_path, fly=FailingFly(("still", "map", 1)),
            quiet=True, slow_comparison=False, jobs=2))
    data = json.loads((tmp_path / "experiment.json").read_text())
    assert data["incomplete"].startswith("NoLinkError: no heartbeat")
    assert "still/map/seed1" not in [f["run_dir"] for f in data["flights"]]


def test_a_closed_pool_leaves_no_semaphore_behind():
    """The pool's Event and Queue are named semaphores shared with the workers; a pool that is
    closed frees them, so multiprocessing's resource tracker has nothing to warn about at exit
    (it did: "There appear to be 8 leaked semaphore objects", on every gcs sweep). ``gcs`` ends
    with os._exit (cli.console_main), where no finalizer runs: the pool must free them itself."""
    code = ("import os\nfrom groundstation.app.experiment_pool import ProcessPool\n"
            "pool = ProcessPool(2)\npool.close()\npool.close()\npool.interrupt(2)\nos._exit(0)\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                          cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    assert "leaked" not in proc.stderr, proc.stderr


def test_pool_refuses_zero_jobs():
    with pytest.raises(ValueError, match="jobs: must be >= 1, got 0"):
        ProcessPool(0)


@pytest.mark.parametrize("jobs", [0, -1, 1.5, "2", True])
def test_experiment_refuses_bad_jobs(tmp_path, jobs):
    from groundstation.app.experiment import ExperimentError

    with pytest.raises(ExperimentError, match=r"--jobs: must be an integer >= 1"):
        run_experiment(load_mission(JET_MISSION), ExperimentOptions(repeats=1, out_dir=tmp_path, fly=FakeFly(),
                                                                    quiet=True, jobs=jobs))
    assert not any(tmp_path.iterdir())  # refused before anything was written


@pytest.mark.parametrize("value, message", [
    ("0", "argument --jobs: must be >= 1, got 0"),
    ("-2", "argument --jobs: must be >= 1, got -2"),
    ("1.5", "argument --jobs: must be an integer, got '1.5'"),
    ("many", "argument --jobs: must be an integer, got 'many'"),
])
def test_cli_bad_jobs_exit_2(capsys, value, message):
    assert cli.main(["experiment", str(JET_MISSION), "--sitl", "--jobs", value]) == 2
    assert message in capsys.readouterr().err


def test_cli_jobs_default_is_the_number_of_cores():
    import os

    from rich.console import Console

    args = cli.build_parser().parse_args(["experiment", str(JET_MISSION), "--sitl"])
    pool, code = cli._make_pool("gcs experiment", args, Console())
    try:
        assert code is None and pool.jobs == (os.cpu_count() or 1) == cli.default_jobs()
    finally:
        pool.close()


def default_sigint() -> None:
    """In the child before it starts: Ctrl-C's default action. A shell that starts the tests in the
    background without job control has the child inherit SIGINT ignored, and a Python started so
    never raises KeyboardInterrupt: the Ctrl-C tests would test nothing."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.parametrize("signum, reason", [(signal.SIGTERM, "interrupted by SIGTERM"),
                                            (signal.SIGINT, "interrupted by the user (Ctrl-C)")])
def test_a_stop_lands_the_flights_in_the_air_and_starts_no_other(tmp_path, signum, reason):
    """The signal goes to gcs alone (the workers have process groups of their own): gcs passes it
    on, both flights in the air land with its reason, none of the six others starts, and the
    partial experiment.json holds the two."""
    out, markers = tmp_path / "exp", tmp_path / "markers"
    markers.mkdir()
    proc = subprocess.Popen([sys.executable, str(HERE / "pool_rig.py"), str(out), str(markers)], cwd=REPO,
                            preexec_fn=default_sigint,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + WAIT_S
        while len(list(markers.iterdir())) < 2 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.02)
        assert proc.poll() is None and len(list(markers.iterdir())) == 2, proc.communicate()
        proc.send_signal(signum)
        stdout, stderr = proc.communicate(timeout=WAIT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 5, stdout + stderr
    assert f"{reason} after 2 of 8 flights" in stdout
    data = json.loads((out / "experiment.json").read_text())
    assert data["incomplete"] == reason
    assert sorted((f["run_dir"], f["abort_reason"]) for f in data["flights"]) == [
        ("jet/baseline/seed1", reason), ("still/baseline/seed1", reason)]
    flown = sorted(str(p.parent.relative_to(out)) for p in out.rglob("flight.csv"))
    assert flown == ["jet/baseline/seed1", "still/baseline/seed1"]
