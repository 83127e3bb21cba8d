"""Lockstep flight benchmark: the whole stack (gcs + sitl, two processes, MAVLink 2 over real UDP on
127.0.0.1) flies a mission's round trip in lockstep; prints simulated seconds, wall seconds and
their ratio.

    python bench/lockstep_flight.py [--mission missions/jet_roundtrip.yaml] [--repeats N] [--profile]

"wall" is the flight loop, first control tick to last (what the ratio is about); "total" adds
starting the SITL process, the connection and the writing of the run directory. CPU seconds of
each process say where the wall time goes (the two processes take turns in lockstep, so their
CPU times add up to about the wall time). The target is a ratio of at least 10 on a 2-core
machine (docs/benchmarks.md, "Lockstep flight").
"""

from __future__ import annotations

import argparse
import cProfile
import os
import platform
import pstats
import resource
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from groundstation.app.flight import FlyOptions, fly  # noqa: E402
from groundstation.app.mission import load_mission  # noqa: E402


def _cpu_model() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", default=str(ROOT / "missions" / "jet_roundtrip.yaml"))
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--return-mode", default=None)
    ap.add_argument("--profile", action="store_true", help="cProfile the ground station's side, print the top 25")
    args = ap.parse_args()
    mission = load_mission(args.mission)
    print(f"machine: {_cpu_model()}, {os.cpu_count()} cores, Python {platform.python_version()} "
          f"({platform.python_implementation()})")
    print(f"mission: {mission.name} (world {mission.sitl.world}, seed {mission.sitl.seed}), lockstep over UDP")
    ratios = []
    for i in range(args.repeats):
        with tempfile.TemporaryDirectory(prefix="windback-bench-") as tmp:
            options = FlyOptions(sitl=True, lockstep=True, out_dir=Path(tmp) / "run", dashboard=False, quiet=True,
                                 write_plots=False, return_mode=args.return_mode, display=_Silent())
            cpu0 = time.process_time()
            child0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            prof = cProfile.Profile() if args.profile else None
            if prof:
                prof.enable()
            result = fly(mission, options)
            if prof:
                prof.disable()
            total = time.perf_counter() - t0
            cpu_gcs = time.process_time() - cpu0
            child1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpu_sitl = (child1.ru_utime - child0.ru_utime) + (child1.ru_stime - child0.ru_stime)
        sim, wall = result.vehicle_time_s, result.wall_time_s
        ratio = sim / wall if wall > 0 else float("nan")
        ratios.append(ratio)
        legs = result.report.get("legs", {})
        rmse = ", ".join(f"{k} RMSE {v['rmse_m'] * 100:.1f} cm" for k, v in legs.items())
        loop_cpu = result.report.get("gcs_cpu_time_s") or 0.0
        print(f"run {i + 1}: simulated {sim:.2f} s, wall {wall:.2f} s, ratio {ratio:.1f}x real time "
              f"({result.ticks} ticks, {wall / max(1, result.ticks) * 1e3:.2f} ms per tick); total {total:.2f} s; "
              f"CPU gcs {cpu_gcs:.2f} s ({loop_cpu / max(1, result.ticks) * 1e6:.0f} us per tick in the loop), "
              f"sitl {cpu_sitl:.2f} s (incl. its start-up); {'ABORTED: ' + result.abort_reason if result.aborted else rmse}")
        if prof:
            pstats.Stats(prof).sort_stats("tottime").print_stats(25)
    if len(ratios) > 1:
        print(f"ratio over {len(ratios)} runs: min {min(ratios):.1f}x, max {max(ratios):.1f}x")
    return 0


class _Silent:
    def start(self) -> None: ...
    def update(self, status) -> None: ...
    def stop(self, final=None) -> None: ...


if __name__ == "__main__":
    sys.exit(main())
