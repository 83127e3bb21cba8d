"""An experiment with stand-in flights in a process pool, as a program a test can signal:
``python pool_rig.py OUT MARKER_DIR``. The first two flights (baseline seed 1 and its twin) fly
until interrupted (``synthetic_experiment.BlockingFly``), so both workers are in the air when the
test sends its signal. Prints the ExperimentInterrupted message and exits 5 when interrupted, 0
when the experiment finished."""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from groundstation.app.experiment import ExperimentInterrupted, ExperimentOptions, run_experiment  # noqa: E402
from groundstation.app.mission import load_mission  # noqa: E402
from groundstation.app.stop_signals import stop_signals_interrupt  # noqa: E402

from synthetic_experiment import BlockingFly  # noqa: E402

BLOCKED = {("jet", "baseline", 1), ("still", "baseline", 1)}


def main(out: str, marker_dir: str) -> int:
    fly = BlockingFly(BLOCKED, marker_dir)
    options = ExperimentOptions(repeats=2, variants=("baseline", "map"), out_dir=out, fly=fly, quiet=True,
                                slow_comparison=False, jobs=2)
    try:
        with stop_signals_interrupt():
            run_experiment(load_mission(HERE.parents[1] / "missions" / "jet_roundtrip.yaml"), options)
    except ExperimentInterrupted as exc:
        print(exc)
        return 5
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2]))
