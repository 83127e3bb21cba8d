"""Crashes (issue 13, items 1 and 2), one try each with real processes; bench/crash.py makes the ten
real-time tries and prints the figures.

- the ground station SIGKILLed mid-return: the vehicle's offboard-loss failsafe lands it and
  disarms, descending no faster than 1.5 m/s;
- the vehicle SIGKILLed mid-flight: gcs exits 4, report.json says why, the run directory is whole;
- the ground station SIGKILLed in the outbound: map.npz reads (``gcs map show``) and lacks at most
  the last second of vehicle time; no partial file under a final name.
"""

from __future__ import annotations

import json
import subprocess
import time

import numpy as np
import pytest

from crash_rig import GCS, ROOT, CrashRig

pytestmark = pytest.mark.sitl

MAX_DESCENT_M_S = 1.5
"""The issue's bound. The failsafe descends at its 0.5 m/s land speed; the bound leaves room for the
transient as it takes over from a return at 0.5 m/s."""
LANDED_WITHIN_S = 15.0
"""Wall seconds for the failsafe to land and disarm after the kill: COM_OF_LOSS_T 0.5 s, 0.8 m at
0.5 m/s, the land detector's trigger time; 15 s leaves a loaded machine three times that."""
LINK_TIMEOUT_S = 0.5
"""CRASH_MISSION's safety.link_timeout_s."""
EXIT_WITHIN_S = LINK_TIMEOUT_S + 1.0
"""The issue's bound on gcs's exit after the vehicle dies. Measured 0.62 s after the kill (the
timeout, report.json 0.52 s, the summary 0.1 s, then ``cli.console_main`` ends the process without
the interpreter's shutdown): 0.9 s of margin for a loaded machine; bench/crash.py times ten tries."""
REPORT_WITHIN_S = EXIT_WITHIN_S
MAP_LOSS_BOUND_S = 1.0 + 0.04
"""map.npz is saved once a second of vehicle time (rundir.MAP_SAVE_PERIOD_S); two 20 ms ticks more
for the sample in flight between the vehicle and the ground station when it died."""


def test_the_failsafe_lands_and_disarms_when_the_ground_station_is_killed_mid_return(tmp_path):
    rig = CrashRig(tmp_path, outbound_speed_m_s=0.5)
    try:
        assert rig.wait_line("phase return"), rig.gcs_lines
        time.sleep(0.5)                                   # mid-return: the return takes 2 s
        killed_s = rig.kill(rig.gcs)
        assert rig.wait_disarmed(LANDED_WITHIN_S), "the vehicle did not disarm after the ground station died"
        after = [s for s in rig.samples if s.wall_s > killed_s]
        assert len(after) > 20
        assert max(s.vel_d_m_s for s in after) <= MAX_DESCENT_M_S
        assert after[-1].pos_d_m > -0.05                  # on the ground
    finally:
        rig.close()


def test_gcs_exits_4_with_the_run_written_when_the_vehicle_is_killed(tmp_path):
    rig = CrashRig(tmp_path, lockstep=True, outbound_speed_m_s=0.1)
    try:
        assert rig.wait_line("phase outbound"), rig.gcs_lines
        time.sleep(0.3)
        killed_s = rig.kill(rig.sitl)
        code = rig.gcs.wait(30)
        exit_s = time.monotonic() - killed_s
        report_path = rig.run_dir / "report.json"
        report_s = report_path.stat().st_mtime - (time.time() - (time.monotonic() - killed_s))
    finally:
        rig.close()
    assert code == 4
    report = json.loads(report_path.read_text())
    assert report["aborted"] and report["abort_reason"].startswith("link lost: no LOCAL_POSITION_NED")
    assert report_s <= REPORT_WITHIN_S and exit_s <= EXIT_WITHIN_S, (report_s, exit_s)
    names = {p.name for p in rig.run_dir.iterdir()}
    assert {"flight.csv", "map.npz", "telemetry.tlog", "report.json"} <= names
    assert not [n for n in names if n.endswith(".tmp")]
    assert any(w.startswith("plots/ not drawn: the link to the vehicle was lost") for w in report["warnings"])


def test_a_ground_station_killed_in_the_outbound_leaves_a_readable_map_missing_at_most_a_second(tmp_path):
    # 0.03 m/s: the 1 m outbound lasts 33 vehicle seconds, over 0.8 s of wall time at the 40x a
    # fast machine flies lockstep at, so the kill 0.5 s after it began falls inside it
    rig = CrashRig(tmp_path, lockstep=True, outbound_speed_m_s=0.03)
    try:
        assert rig.wait_line("phase outbound"), rig.gcs_lines
        time.sleep(0.5)
        rig.kill(rig.gcs)
        rig.gcs.wait(10)
        time.sleep(0.5)      # the lockstep vehicle stopped with the setpoints; its last bundle is on the way
        last_vehicle_ms = max(s.time_ms for s in rig.samples)
    finally:
        rig.close()
    names = sorted(p.name for p in rig.run_dir.iterdir())
    assert "flight.csv" not in names and "report.json" not in names      # never partial under the name
    assert any(n.startswith(".flight.csv.") and n.endswith(".tmp") for n in names)
    shown = subprocess.run(GCS + ["map", "show", str(rig.run_dir / "map.npz")], cwd=ROOT, capture_output=True,
                           text=True, timeout=60)
    assert shown.returncode == 0, shown.stdout + shown.stderr
    npz = np.load(rig.run_dir / "map.npz")
    meta = json.loads(str(npz["meta"]))
    assert meta["complete"] is False and meta["recorded_leg"] == "outbound"
    last_sample_ms = meta["t0_time_boot_ms"] + 1000.0 * float(npz["t_s"][-1])
    assert 0.0 <= (last_vehicle_ms - last_sample_ms) / 1000.0 <= MAP_LOSS_BOUND_S
