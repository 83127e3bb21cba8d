"""gcs experiment --ray local against the SITL over real UDP: the flights as Ray tasks on a local Ray
instance write the flight.csv files and figures of --jobs 1. Skipped where Ray is not installed
(it is an optional extra, ``pip install -e '.[ray]'``; CI does not need it)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("ray")

pytestmark = pytest.mark.sitl

REPO = Path(__file__).resolve().parents[2]
SHORT = REPO / "missions" / "short_experiment.yaml"
ARGS = ("--sitl", "--lockstep", "--variants", "baseline,map", "--repeats", "1", "--no-slow-comparison", "--no-plots")


def test_ray_tasks_fly_what_one_job_flies(tmp_path, gcs):
    runs = {}
    for name, extra in (("one", ("--jobs", "1")), ("ray", ("--ray", "local", "--jobs", "2"))):
        proc = gcs("experiment", str(SHORT), *ARGS, *extra, "--out", str(tmp_path / name))
        assert proc.returncode == 0, proc.stderr + proc.stdout[-2000:]
        runs[name] = json.loads((tmp_path / name / "experiment.json").read_text())
    assert runs["one"]["variants"] == runs["ray"]["variants"]
    assert runs["one"]["reduction_pct"] == runs["ray"]["reduction_pct"]
    for f in runs["one"]["flights"]:
        for file in ("flight.csv", "map.npz", "report.json", "telemetry.tlog"):
            assert (tmp_path / "ray" / f["run_dir"] / file).is_file()
        assert (tmp_path / "one" / f["run_dir"] / "flight.csv").read_bytes() == \
               (tmp_path / "ray" / f["run_dir"] / "flight.csv").read_bytes()
