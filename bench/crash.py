"""Crashes in real time (issue 13, items 1 and 2): ``sitl`` and ``gcs fly --connect`` as two
processes, one of them SIGKILLed, a watcher on the vehicle's GCS link. Prints per try and in sum:

1. the ground station killed mid-return (0.5 s into the 2 s return): did the vehicle's failsafe
   land and disarm, its fastest descent (m/s, from LOCAL_POSITION_NED at 50 Hz), the wall time
   from the kill to the disarm;
2. the vehicle killed in the outbound: gcs's exit code, the wall time from the kill to report.json
   and to the exit (the issue's bound: link_timeout_s + 1 s = 1.5 s), the abort reason;
3. the ground station killed in the outbound: whether ``gcs map show`` reads map.npz, how much of
   the vehicle's time the record lacks (bound: 1 s), whether any final name holds a partial file.

    python bench/crash.py [--tries N]      (default 10 of each)
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import random
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "reliability"))

from crash_rig import GCS, CrashRig  # noqa: E402

LINK_TIMEOUT_S = 0.5


def gcs_killed_mid_return(work: Path) -> dict:
    rig = CrashRig(work, outbound_speed_m_s=0.5)
    try:
        if not rig.wait_line("phase return"):
            return {"error": "flight did not reach the return"}
        time.sleep(0.5)
        killed = rig.kill(rig.gcs)
        disarmed = rig.wait_disarmed(30.0)
        after = [s for s in rig.samples if s.wall_s > killed]
        return {"disarmed": disarmed, "max_descent_m_s": max(s.vel_d_m_s for s in after) if after else None,
                "to_disarm_s": (rig.disarmed_wall_s - killed) if disarmed else None,
                "final_down_m": after[-1].pos_d_m if after else None}
    finally:
        rig.close()


def vehicle_killed(work: Path, delay_s: float) -> dict:
    rig = CrashRig(work, outbound_speed_m_s=0.2)
    try:
        if not rig.wait_line("phase outbound"):
            return {"error": "flight did not reach the outbound"}
        time.sleep(delay_s)
        killed = rig.kill(rig.sitl)
        code = rig.gcs.wait(60)
        exit_s = time.monotonic() - killed
        report_path = rig.run_dir / "report.json"
        report_s = report_path.stat().st_mtime - (time.time() - (time.monotonic() - killed))
        report = json.loads(report_path.read_text())
        names = {p.name for p in rig.run_dir.iterdir()}
        return {"exit_code": code, "report_s": report_s, "exit_s": exit_s, "reason": report["abort_reason"],
                "files": {"flight.csv", "map.npz", "telemetry.tlog", "report.json"} <= names}
    finally:
        rig.close()


def gcs_killed_in_outbound(work: Path, delay_s: float) -> dict:
    rig = CrashRig(work, outbound_speed_m_s=0.2)
    try:
        if not rig.wait_line("phase outbound"):
            return {"error": "flight did not reach the outbound"}
        time.sleep(delay_s)
        killed = rig.kill(rig.gcs)
        rig.gcs.wait(10)
        at_kill = [s.time_ms for s in rig.samples if s.wall_s <= killed]
    finally:
        rig.close()
    shown = subprocess.run(GCS + ["map", "show", str(rig.run_dir / "map.npz")], cwd=ROOT, capture_output=True,
                           text=True, timeout=60)
    npz = np.load(rig.run_dir / "map.npz")
    meta = json.loads(str(npz["meta"]))
    last_ms = meta["t0_time_boot_ms"] + 1000.0 * float(npz["t_s"][-1])
    names = {p.name for p in rig.run_dir.iterdir()}
    return {"map_show": shown.returncode == 0, "lacks_s": (max(at_kill) - last_ms) / 1000.0,
            "samples": len(npz["t_s"]), "partial_under_final_name": bool({"flight.csv", "report.json"} & names)}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tries", type=int, default=10)
    args = p.parse_args()
    rng = random.Random(13)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
          f"Python {platform.python_version()}")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        r1 = [gcs_killed_mid_return(tmp / f"return{i}") for i in range(args.tries)]
        for i, r in enumerate(r1):
            print(f"1.{i + 1} gcs killed mid-return: {r}")
        ok = [r for r in r1 if r.get("disarmed")]
        print(f"1. landed and disarmed {len(ok)}/{len(r1)}; fastest descent "
              f"{max(r['max_descent_m_s'] for r in ok):.2f} m/s (bound 1.5); disarmed "
              f"{min(r['to_disarm_s'] for r in ok):.1f}-{max(r['to_disarm_s'] for r in ok):.1f} s after the kill")
        r2 = [vehicle_killed(tmp / f"vehicle{i}", rng.uniform(0.2, 4.0)) for i in range(args.tries)]
        for i, r in enumerate(r2):
            print(f"2.{i + 1} vehicle killed: {r}")
        print(f"2. exit 4 in {sum(r.get('exit_code') == 4 for r in r2)}/{len(r2)}; report.json "
              f"{max(r['report_s'] for r in r2):.2f} s and exit {min(r['exit_s'] for r in r2):.2f}-"
              f"{max(r['exit_s'] for r in r2):.2f} s after the kill (bound {LINK_TIMEOUT_S + 1.0:g} s); run "
              f"directory whole {sum(r['files'] for r in r2)}/{len(r2)}")
        r3 = [gcs_killed_in_outbound(tmp / f"outbound{i}", rng.uniform(0.2, 4.5)) for i in range(args.tries)]
        for i, r in enumerate(r3):
            print(f"3.{i + 1} gcs killed in the outbound: {r}")
        print(f"3. map show read it {sum(r['map_show'] for r in r3)}/{len(r3)}; the record lacks at most "
              f"{max(r['lacks_s'] for r in r3):.2f} s of vehicle time (bound 1 s); a partial file under a final "
              f"name {sum(r['partial_under_final_name'] for r in r3)}/{len(r3)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
