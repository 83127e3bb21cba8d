"""--ray: without Ray it is bad input saying how to install it; with Ray (skipped where it is not
installed: neither windback nor its tests depend on it) an experiment of stand-in flights as tasks
on a local Ray instance writes what a serial run writes."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from groundstation.app import cli
from groundstation.app.experiment import ExperimentOptions, run_experiment
from groundstation.app.mission import load_mission

from synthetic_experiment import FakeFly

REPO = Path(__file__).resolve().parents[2]
JET_MISSION = REPO / "missions" / "jet_roundtrip.yaml"
RUN_SPECIFIC = ("wall_time_s", "finished_utc")


@pytest.mark.parametrize("command", [["experiment", str(JET_MISSION), "--sitl"],
                                     ["sweep", str(REPO / "missions" / "sweeps" / "return_speed.yaml")]])
def test_ray_without_ray_exits_2_saying_how_to_install_it(monkeypatch, capsys, tmp_path, command):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    out = tmp_path / "out"
    assert cli.main(command + ["--ray", "auto", "--out", str(out)]) == 2
    assert "--ray: Ray is not installed: pip install -e '.[ray]' in windback's source directory" in capsys.readouterr().err
    assert not out.exists()


def figures_of(out: Path) -> dict:
    data = json.loads((out / "experiment.json").read_text().replace(str(out), "<OUT>"))
    return {k: v for k, v in data.items() if k not in RUN_SPECIFIC}


@pytest.fixture(scope="module")
def ray_pool():
    ray = pytest.importorskip("ray")
    import synthetic_experiment

    from groundstation.app.experiment_ray import make_ray_pool

    ray.cloudpickle.register_pickle_by_value(synthetic_experiment)  # the workers do not have tests/ on their path
    pool = make_ray_pool("local", 2)
    yield pool
    pool.close()


def test_ray_tasks_write_what_a_serial_run_writes(ray_pool, tmp_path):
    mission = load_mission(JET_MISSION)
    opts = dict(repeats=1, variants=("baseline", "map"), fly=FakeFly(), quiet=True, slow_comparison=False)
    run_experiment(mission, ExperimentOptions(out_dir=tmp_path / "serial", **opts))
    run_experiment(mission, ExperimentOptions(out_dir=tmp_path / "ray", pool=ray_pool, **opts))
    one, ray = figures_of(tmp_path / "serial"), figures_of(tmp_path / "ray")
    assert one == ray and len(one["flights"]) == 4
    for f in one["flights"]:  # the tasks' files came back under --out
        assert (tmp_path / "ray" / f["run_dir"] / "flight.csv").read_bytes() == \
               (tmp_path / "serial" / f["run_dir"] / "flight.csv").read_bytes()


def test_a_sweep_on_ray_gives_the_table_of_a_local_one(ray_pool, tmp_path):
    import yaml

    from groundstation.app.sweep import SweepOptions, load_sweep, read_table, run_sweep

    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump({"mission": str(JET_MISSION), "grid": {"return_speed_m_s": [0.5, 2.0]},
                                    "repeats": 1}))
    sweep = load_sweep(path)
    run_sweep(sweep, SweepOptions(out_dir=tmp_path / "local", fly=FakeFly(), quiet=True))
    run_sweep(sweep, SweepOptions(out_dir=tmp_path / "ray", fly=FakeFly(), quiet=True, pool=ray_pool))
    strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_time_s"} for r in rows]  # noqa: E731
    assert strip(read_table(tmp_path / "local" / "sweep.csv")) == strip(read_table(tmp_path / "ray" / "sweep.csv"))
