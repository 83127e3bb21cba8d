"""The run directory: where it is made, and how the record is kept on disk while flying."""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.app import rundir
from groundstation.app.runlog import FlightRow, read_flight_csv
from groundstation.app.mapfile import load_map


def test_out_dir_is_used_and_default_dirs_never_collide(tmp_path):
    assert rundir.make_run_dir("m", tmp_path / "given" / "deep") == tmp_path / "given" / "deep"
    a = rundir.make_run_dir("m", None, tmp_path / "runs")
    b = rundir.make_run_dir("m", None, tmp_path / "runs")
    assert a != b and a.parent == b.parent == tmp_path / "runs"
    assert a.name.endswith("-m") and b.name.endswith("-m-2")


def _a_used_run(run_dir):
    (run_dir / "plots").mkdir(parents=True)
    for name in ("flight.csv", "map.npz", "map.png", "report.json", "telemetry.tlog", ".report.json.x1.tmp"):
        (run_dir / name).write_text("old")
    (run_dir / "plots" / "error.png").write_text("old")


def test_a_used_out_dir_is_refused_and_left_as_it_was(tmp_path):
    run_dir = tmp_path / "run"
    _a_used_run(run_dir)
    before = sorted(p.relative_to(run_dir) for p in run_dir.rglob("*"))
    with pytest.raises(rundir.RunDirError, match=r"run: not empty \(holds \.report\.json\.x1\.tmp, flight\.csv, "
                                                  r"map\.npz, map\.png and 3 more\).*--overwrite"):
        rundir.make_run_dir("m", run_dir)
    assert sorted(p.relative_to(run_dir) for p in run_dir.rglob("*")) == before
    (tmp_path / "file").write_text("x")
    with pytest.raises(rundir.RunDirError, match="exists and is not a directory"):
        rundir.make_run_dir("m", tmp_path / "file")
    (tmp_path / "empty").mkdir()
    assert rundir.make_run_dir("m", tmp_path / "empty") == tmp_path / "empty"  # an empty one is fine


def test_overwrite_removes_the_old_run_so_none_of_its_files_is_left(tmp_path):
    run_dir = tmp_path / "run"
    _a_used_run(run_dir)
    assert rundir.make_run_dir("m", run_dir, overwrite=True) == run_dir
    assert list(run_dir.iterdir()) == []


def test_overwrite_never_removes_what_is_not_a_runs(tmp_path):
    run_dir = tmp_path / "run"
    _a_used_run(run_dir)
    (run_dir / "notes.txt").write_text("mine")
    (run_dir / "plots" / "mine.svg").write_text("mine")
    with pytest.raises(rundir.RunDirError, match="notes.txt, plots are not a run's: nothing removed"):
        rundir.make_run_dir("m", run_dir, overwrite=True)
    assert (run_dir / "flight.csv").read_text() == "old" and (run_dir / "notes.txt").exists()


def test_utc_stamp_is_sortable_text():
    import datetime as dt

    assert rundir.utc_stamp(dt.datetime(2026, 3, 4, 5, 6, 7, tzinfo=dt.timezone.utc)) == "20260304T050607Z"


def sample(recorder, t_s):
    recorder.record(t_s, [0.0, t_s, -1.0], [0.0, 0.1, 0.0], [0.1, 0.0, 0.0], [0.0, 0.0, 0.0])


def saved_samples(rec):
    rec.refresher.wait()   # the refreshes are written by a thread of their own
    return len(load_map(rec.run_dir / rundir.MAP_FILE))


def test_the_record_is_saved_once_a_vehicle_second(tmp_path, monkeypatch):
    clock = [0.0]  # a wall clock that stands still: only vehicle time moves (lockstep)
    monkeypatch.setattr(rundir.time, "monotonic", lambda: clock[0])
    rec = rundir.RunRecorder(tmp_path)
    rec.start_map({"mission": "m"})
    sample(rec, 0.0)
    assert saved_samples(rec) == 1  # the first sample is saved at once
    for k in range(1, 50):  # 0.98 s of vehicle time later: not yet
        sample(rec, 0.02 * k)
    assert saved_samples(rec) == 1
    sample(rec, 1.0)
    assert saved_samples(rec) == 51


def test_the_record_is_saved_once_a_wall_second(tmp_path, monkeypatch):
    clock = [0.0]
    monkeypatch.setattr(rundir.time, "monotonic", lambda: clock[0])
    rec = rundir.RunRecorder(tmp_path)
    rec.start_map({})
    sample(rec, 0.0)
    clock[0] = 1.0  # a second of wall time, 20 ms of vehicle time (a slow real-time link)
    sample(rec, 0.02)
    assert saved_samples(rec) == 2


def test_a_refresh_does_not_hold_the_loop_and_none_is_lost_or_reordered(tmp_path, monkeypatch):
    """The loop hands each refresh over and goes on while it is written; a refresh asked for
    while the previous one is still being written waits for it, so every vehicle second's record
    reaches the disk, and a save made in the loop (the outbound's end) lands after them all."""
    import threading
    from groundstation.app import mapfile
    clock = [0.0]
    monkeypatch.setattr(rundir.time, "monotonic", lambda: clock[0])
    gate = threading.Event()
    written = []
    real_save = mapfile.save_map

    def slow_save(path, dmap, meta=None):
        gate.wait(5.0)
        written.append((len(dmap), (meta or {}).get("complete")))
        return real_save(path, dmap, meta)

    monkeypatch.setattr(mapfile, "save_map", slow_save)
    rec = rundir.RunRecorder(tmp_path)
    rec.start_map({"mission": "m"})
    sample(rec, 0.0)            # handed over; its write waits at the gate
    assert written == []        # ... and the loop went on
    releaser = threading.Timer(0.2, gate.set)
    releaser.start()
    for k in range(1, 51):      # the refresh at 1.0 s waits for the first write to finish
        sample(rec, 0.02 * k)
    rec.complete_map()
    releaser.join()
    assert written == [(1, False), (51, False), (51, True)]
    assert load_map(tmp_path / rundir.MAP_FILE).meta["complete"] is True


def test_a_refresh_that_fails_is_a_warning_and_the_flight_goes_on(tmp_path, monkeypatch):
    from groundstation.app import mapfile

    def failing_save(path, dmap, meta=None):
        raise mapfile.MapFileError(path, "disk full")

    rec = rundir.RunRecorder(tmp_path)
    rec.start_map({})
    monkeypatch.setattr(mapfile, "save_map", failing_save)
    sample(rec, 0.0)
    sample(rec, 1.0)
    monkeypatch.undo()
    warnings = rec.close()
    assert len(warnings) == 1 and "not refreshed while recording" in warnings[0] and "disk full" in warnings[0]
    assert len(load_map(tmp_path / rundir.MAP_FILE)) == 2   # the last save, in the loop, wrote it


def test_completing_the_map_marks_it_complete_once(tmp_path):
    rec = rundir.RunRecorder(tmp_path)
    rec.start_map({"mission": "m"})
    assert not rec.map_complete
    rec.complete_map()  # nothing recorded: nothing to complete
    assert not rec.map_complete
    sample(rec, 0.0)
    rec.complete_map()
    assert rec.map_complete
    assert load_map(tmp_path / rundir.MAP_FILE).meta["complete"] is True


def test_close_keeps_the_log_when_the_map_cannot_be_written(tmp_path):
    rec = rundir.RunRecorder(tmp_path)
    rec.start_map({"unserialisable": object()})
    rec.log(FlightRow(0.0, "outbound", (0, 0, -1), (0, 0, -1), (0, 0, 0), (1, 0, 0, 0), 1.5, (0, 0, 0), (0, 0, 0),
                      (0, 0, 0), None))
    rec.dmap.append(0.0, [0.0, 0.0, -1.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    warnings = rec.close()
    assert len(warnings) == 1 and warnings[0].startswith("map.npz not written")
    table = read_flight_csv(tmp_path / rundir.FLIGHT_FILE)
    assert len(table) == 1 and np.isnan(table.columns["fd_true_n_n"][0])


def test_the_report_holds_the_flights_facts(tmp_path):
    from groundstation.app.mission import mission_from_dict

    m = mission_from_dict({"name": "r", "route": {"a_ned_m": [0, 0, -1], "b_ned_m": [0, 1, -1]}}, "r.yaml")
    facts = rundir.FlightFacts(map_samples=7, motor_time_constant_s=0.02, ticks=9, vehicle_time_s=0.16,
                               wall_time_s=0.5, cpu_time_s=0.1, setpoint_resends=2, warnings=("w",))
    report = rundir.write_report(tmp_path, m, True, "why", facts, sitl_flown=False, lockstep=False)
    assert report["aborted"] is True and report["abort_reason"] == "why" and report["legs"] == {}
    assert report["map"]["samples"] == 7 and report["vehicle"]["motor_time_constant_s"] == 0.02
    assert report["ticks"] == 9 and report["link"]["setpoint_resends"] == 2 and report["warnings"] == ["w"]
    assert report["world"] is None and report["lockstep"] is False
    assert (tmp_path / rundir.REPORT_FILE).exists()
