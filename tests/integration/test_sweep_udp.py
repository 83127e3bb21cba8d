"""gcs sweep against the SITL over real UDP, in lockstep: a 2-point sweep of the short mission with
one seed, two flights at a time; its table agrees with each point's experiment.json, and a rerun
with the same --out flies nothing."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from groundstation.app.sweep import read_table

pytestmark = pytest.mark.sitl

REPO = Path(__file__).resolve().parents[2]
SHORT = REPO / "missions" / "short_experiment.yaml"


def test_a_two_point_sweep_and_its_resume(tmp_path, gcs):
    path = tmp_path / "two.yaml"
    path.write_text(yaml.safe_dump({"name": "two", "mission": str(SHORT), "world": str(REPO / "sitl_vehicle" /
                                                                                         "worlds" / "jet.yaml"),
                                    "grid": {"jet_exit_speed_m_s": [3.0, 6.0]}, "repeats": 1}))
    out = tmp_path / "out"
    proc = gcs("sweep", str(path), "--out", str(out), "--jobs", "2")
    assert proc.returncode == 0, proc.stderr + proc.stdout[-2000:]
    assert "[8/8 flights, point 2/2]" in proc.stdout and "ETA" in proc.stdout
    rows = read_table(out / "sweep.csv")
    assert [r["jet_exit_speed_m_s"] for r in rows] == [3.0, 6.0]
    for r in rows:
        data = json.loads((out / r["experiment"]).read_text())
        assert data["aborted_flights"] == [] and len(data["flights"]) == 4
        assert r["reduction_pct"] == data["reduction_pct"]["map_vs_baseline"]
        assert r["wind_reduction_pct"] == data["reduction_pct"]["wind_map_vs_baseline"]
        for m in ("baseline", "map"):
            assert r[f"{m}_return_rmse_m"] == data["variants"][m]["return_rmse_m"]["mean"] > 0.0
            assert 0.0 < r[f"{m}_wind_share"] < 1.0
        # every flight in wind flew the point's world (the twin flies still air)
        worlds = {f["world"] for f in data["flights"]}
        assert worlds == {str((out / "worlds" / f"jet_exit{r['jet_exit_speed_m_s']:g}.yaml").resolve()), "still"}
    # a stronger jet makes a larger wind-induced error for baseline
    assert rows[1]["baseline_return_wind_rmse_m"] > rows[0]["baseline_return_wind_rmse_m"]
    assert (out / "plots" / "reduction_vs_jet_exit_speed_m_s.png").is_file()
    table = (out / "sweep.csv").read_text()
    again = gcs("sweep", str(path), "--out", str(out), "--jobs", "2")
    assert again.returncode == 0, again.stderr
    assert "2 finished before, skipped" in again.stdout and "flights, point" not in again.stdout
    assert (out / "sweep.csv").read_text() == table
