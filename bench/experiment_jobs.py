"""Throughput of ``gcs experiment --jobs 1`` against ``--jobs N``: flights per minute, and whether
the two flew the same flights (byte-identical flight.csv, the same figures).

    python bench/experiment_jobs.py [--mission missions/short_experiment.yaml] [--repeats 2]
                                    [--jobs 2] [--rounds 2] [--keep DIR]

Each round runs the whole command (``gcs experiment MISSION --sitl --lockstep --repeats R
--no-plots --out DIR``, start-up, pool and summary included) once with ``--jobs 1`` and once with
``--jobs N``, alternating so both see the same background load; the ratio is that of the
throughputs in the same round. Run under ``nice`` on a shared machine, and read the spread.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
RUN_SPECIFIC = ("wall_time_s", "finished_utc")


def gcs_command() -> list[str]:
    exe = Path(sys.executable).with_name("gcs")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "groundstation.app.cli"]


def run(mission: str, repeats: int, jobs: int, out: Path) -> tuple[float, dict]:
    cmd = gcs_command() + ["experiment", mission, "--sitl", "--lockstep", "--repeats", str(repeats), "--no-plots",
                           "--jobs", str(jobs), "--out", str(out)]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    wall_s = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} exited {proc.returncode}: {proc.stderr.strip()}")
    data = json.loads((out / "experiment.json").read_text().replace(str(out), "<OUT>"))
    return wall_s, data


def same_flights(a: Path, da: dict, b: Path, db: dict) -> bool:
    strip = lambda d: {k: v for k, v in d.items() if k not in RUN_SPECIFIC}  # noqa: E731
    csv_same = all((a / f["run_dir"] / "flight.csv").read_bytes() == (b / f["run_dir"] / "flight.csv").read_bytes()
                   for f in da["flights"])
    # the flights' own wall times differ from run to run; everything else must not
    for d in (da, db):
        for f in d["flights"]:
            f.pop("wall_time_s", None)
    return csv_same and strip(da) == strip(db)


def machine() -> str:
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = ", load average %.2f %.2f %.2f" % os.getloadavg() if hasattr(os, "getloadavg") else ""
    return f"{model}, {os.cpu_count()} CPUs, Python {platform.python_version()}{load}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--mission", default="missions/short_experiment.yaml")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--jobs", type=int, default=2, help="the parallel run's --jobs (default 2)")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--keep", metavar="DIR", help="keep the experiments here (default: a temporary directory)")
    args = ap.parse_args()
    root = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="windback-bench-jobs-"))
    print(f"machine: {machine()}")
    print(f"experiment: {args.mission}, {args.repeats} repeats, every variant with twins and the slow comparison")
    ratios = []
    for r in range(1, args.rounds + 1):
        wall1, d1 = run(args.mission, args.repeats, 1, root / f"r{r}-jobs1")
        walln, dn = run(args.mission, args.repeats, args.jobs, root / f"r{r}-jobs{args.jobs}")
        flights = len(d1["flights"])
        t1, tn = flights / wall1 * 60.0, flights / walln * 60.0
        same = same_flights(root / f"r{r}-jobs1", d1, root / f"r{r}-jobs{args.jobs}", dn)
        ratios.append(tn / t1)
        print(f"round {r}: {flights} flights; --jobs 1 {wall1:.1f} s ({t1:.1f} flights/min), --jobs {args.jobs} "
              f"{walln:.1f} s ({tn:.1f} flights/min): {tn / t1:.2f}x; same flights and figures: "
              f"{'yes' if same else 'NO'}")
        if not same:
            return 1
    print(f"throughput ratio --jobs {args.jobs} / --jobs 1: {min(ratios):.2f}-{max(ratios):.2f}x over {len(ratios)} "
          f"round(s)")
    if not args.keep:
        import shutil
        shutil.rmtree(root, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
