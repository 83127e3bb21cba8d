"""The whole ``gcs fly MISSION --sitl --lockstep`` command, as a user runs it: wall seconds from
the shell's start of ``gcs`` to its exit, with the plots and without (``--no-plots``), the two
alternating so that a machine that slows down or speeds up meanwhile affects both alike.

    python bench/fly_command.py [--mission missions/jet_roundtrip.yaml] [--repeats 5]

Prints each run and the median of each kind. The target (issue 15) is 2.5 s with the plots on
the jet mission on a 2-core machine (docs/benchmarks.md, "Issue 15's targets").
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from experiment_jobs import machine  # noqa: E402 - bench/ is this script's own folder

ROOT = Path(__file__).resolve().parents[1]
KINDS = {"plots": [], "no-plots": ["--no-plots"]}


def _gcs() -> list[str]:
    """The installed ``gcs`` beside this Python, else the module."""
    exe = Path(sys.executable).with_name("gcs")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "groundstation.app.cli"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", default=str(ROOT / "missions" / "jet_roundtrip.yaml"))
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    times: dict[str, list[float]] = {k: [] for k in KINDS}
    print(f"machine: {machine()}; mission {args.mission}")
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeats):
            for kind, extra in KINDS.items():
                out = Path(tmp) / f"{kind}-{i}"
                cmd = _gcs() + ["fly", args.mission, "--sitl", "--lockstep", "--no-dashboard", "--out", str(out)] + extra
                t0 = time.perf_counter()
                done = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
                wall = time.perf_counter() - t0
                if done.returncode != 0:
                    print(f"{kind}: exit {done.returncode}: {done.stderr.strip()[-300:]}", file=sys.stderr)
                    return 1
                if kind == "plots" and not (out / "plots" / "topview.png").exists():
                    print(f"{kind}: no plots/topview.png in {out}", file=sys.stderr)
                    return 1
                times[kind].append(wall)
                print(f"run {i + 1} {kind:9s} {wall:.2f} s")
                shutil.rmtree(out, ignore_errors=True)
    for kind, t in times.items():
        print(f"{kind:9s} median {statistics.median(t):.2f} s (min {min(t):.2f}, max {max(t):.2f}, {len(t)} runs)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
