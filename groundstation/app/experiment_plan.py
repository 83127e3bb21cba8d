"""The flights of a ``gcs experiment``: its options, the plan of every flight beside its
still-air twin, and what each flight gave (``experiment`` flies them)."""

from __future__ import annotations

import os
import shlex
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import yaml

from groundstation.app import runlog
from groundstation.app.atomic import write_text_atomic
from groundstation.app.mission import RETURN_MODES, Mission

STILL_WORLD = "still"
"""The world of the still-air twins."""
TWINS_FLOOR_DIR = "still_again"
"""Where ``--twins-floor`` puts each still-air twin's second flight, beside the twins' tree."""
DEFAULT_VARIANTS = RETURN_MODES
"""Return modes flown by default, in this order (DESIGN's table)."""
DEFAULT_REPEATS = 5
DEFAULT_FIRST_SEED = 1
"""Repeat i (0-based) flies seed DEFAULT_FIRST_SEED + i, so the issue's 'repeat i uses seed i'."""
SLOW_VARIANTS = ("pd", "baseline")
"""The paper's first comparison: the PD controller against PD + the live estimate."""


class ExperimentError(Exception):
    """An experiment cannot go on; the message names the flight(s) and the problem."""


class ExperimentInterrupted(ExperimentError):
    """Ctrl-C: the flight in progress landed, no more flights; experiment.json holds what was flown."""


class TickMismatchError(ExperimentError):
    """A flight and its still-air twin do not have the same ticks on a leg (no lockstep?)."""


# -- the plan ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class FlightPlan:
    """One flight of an experiment."""

    group: str  # "main" (the comparison) or "slow" (the paper's first comparison)
    variant: str  # return mode
    seed: int
    world: str
    twin: bool  # the still-air twin of the flight before it
    run_dir: Path
    mission: Mission
    mission_file: str  # the file the flight's command names
    floor: bool = False  # the twin flown again (--twins-floor): what two still-air flights differ by

    def command(self, lockstep: bool) -> str:
        """The ``gcs fly`` command that flies this flight alone."""
        args = ["gcs", "fly", self.mission_file, "--sitl"] + (["--lockstep"] if lockstep else []) + [
            "--world", self.world, "--seed", str(self.seed), "--return-mode", self.variant,
            "--out", str(self.run_dir), "--no-dashboard"]
        return " ".join(shlex.quote(a) for a in args)


@dataclass(frozen=True)
class ExperimentOptions:
    """How to run an experiment (the command line's options)."""

    sitl: bool = True
    lockstep: bool = True
    variants: tuple[str, ...] = DEFAULT_VARIANTS
    repeats: int = DEFAULT_REPEATS
    first_seed: int = DEFAULT_FIRST_SEED
    out_dir: str | os.PathLike | None = None
    overwrite: bool = False  # an out_dir that holds an experiment: replace it (else rundir.RunDirError)
    runs_root: str | os.PathLike = "runs"
    world: str | None = None  # override the mission's sitl.world
    slow_comparison: bool = True  # the paper's first comparison (pd and baseline on a slow return)
    flight_plots: bool = False  # each flight's own plots/ (about a second each)
    draw_plots: Callable[[Path, Mapping, Sequence[FlightOutcome]], list[Path]] | None = None
    """Draws the experiment's plots from (out_dir, experiment.json, the outcomes) and returns the
    files; ``gcs experiment`` passes ``experiment_plots.write_plots``. None: no plots."""
    console: Any = None
    quiet: bool = False
    fly: Callable | None = None  # flight.fly by default; tests may pass another with the same signature
    sitl_command: tuple[str, ...] | None = None
    jobs: int = 1
    """Flights in the air at once (``gcs experiment --jobs``): 1 flies them one after another in
    this process, more in as many worker processes (``experiment_pool``); the figures are the same."""
    pool: Any = None
    """A pool to fly in (``experiment_pool``; a sweep hands one to all its points), made and closed
    by ``run_experiment`` when None."""
    extra: Mapping[str, Any] | None = None
    """Written into experiment.json as they are (a sweep records its point under ``sweep``)."""
    on_flight: Callable[[int, int, "FlightOutcome"], None] | None = None
    """Called after each flight as ``on_flight(done, total, outcome)`` (a sweep's progress)."""
    twins_floor: bool = False
    """Fly every still-air twin of the comparison a second time (``gcs experiment --twins-floor``):
    the wind-induced figure between the two is the floor that the vehicle's own non-repeatability
    puts under every wind-induced figure (0 in lockstep; experiment.json ``twins_floor``)."""


def slow_mission(mission: Mission) -> Mission:
    """The mission with its return flown at the outbound's speed (the paper's first comparison)."""
    return replace(mission, name=f"{mission.name}_slow",
                   return_leg=replace(mission.return_leg, speed_m_s=mission.outbound.speed_m_s))


def write_slow_mission_file(mission: Mission, path: Path) -> str:
    """Write the slow mission as YAML beside its flights (so their commands can be rerun): the
    original file with ``name`` and ``return.speed_m_s`` changed. Returns the path written."""
    try:
        data = yaml.safe_load(Path(mission.path).read_text())
    except (OSError, yaml.YAMLError):
        data = None
    if not isinstance(data, dict):
        return mission.path
    slow = slow_mission(mission)
    data["name"] = slow.name
    ret = dict(data.get("return") or {})
    ret["speed_m_s"] = slow.return_leg.speed_m_s
    data["return"] = ret
    if data.get("signing_key_file"):
        data["signing_key_file"] = mission.signing_key_file  # absolute: the copy lives elsewhere
    path.parent.mkdir(parents=True, exist_ok=True)
    header = (f"# {mission.name} with the return at the outbound's speed ({slow.return_leg.speed_m_s:g} m/s): the "
              f"paper's first comparison (pd against baseline on a slow leg), written by gcs experiment\n")
    write_text_atomic(path, header + yaml.safe_dump(data, sort_keys=False))
    return str(path)


def world_dir_name(world: str) -> str:
    """The run-directory name of a world: its name, or a world file's stem (``my/gusts.yaml`` ->
    ``gusts``), never a path; ``slow`` (the slow comparison's tree) and :data:`TWINS_FLOOR_DIR`
    are reserved."""
    name = Path(world).stem if ("/" in world or "\\" in world or world.endswith((".yaml", ".yml"))) else world
    return f"world_{name}" if name in ("slow", TWINS_FLOOR_DIR) else name


def plan_flights(mission: Mission, options: ExperimentOptions, out_dir: Path) -> list[FlightPlan]:
    """Every flight of the experiment, in flying order: per seed, per variant, the flight and
    then its twin (so an interrupted experiment leaves complete pairs), with ``twins_floor`` the
    twin once more, then the slow set."""
    world = options.world or mission.sitl.world
    seeds = [options.first_seed + i for i in range(options.repeats)]
    plans: list[FlightPlan] = []

    world_dir = world_dir_name(world)
    twin_dir = STILL_WORLD if world_dir != STILL_WORLD else f"{STILL_WORLD}_twin"

    def add(group: str, m: Mission, mission_file: str, base: Path, variants: Sequence[str], floor: bool) -> None:
        for seed in seeds:
            for variant in variants:
                mv = m.with_return_mode(variant).with_sitl(world, seed)
                plans.append(FlightPlan(group, variant, seed, world, False, base / world_dir / variant / f"seed{seed}",
                                        mv, mission_file))
                still = mv.with_sitl(STILL_WORLD, seed)
                plans.append(FlightPlan(group, variant, seed, STILL_WORLD, True,
                                        base / twin_dir / variant / f"seed{seed}", still, mission_file))
                if floor:
                    plans.append(FlightPlan(group, variant, seed, STILL_WORLD, True,
                                            base / TWINS_FLOOR_DIR / variant / f"seed{seed}", still, mission_file,
                                            floor=True))

    add("main", mission, mission.path, out_dir, options.variants, options.twins_floor)
    if options.slow_comparison:
        slow = slow_mission(mission)
        add("slow", slow, str(out_dir / "slow" / f"{slow.name}.yaml"), out_dir / "slow", SLOW_VARIANTS, False)
    return plans


@dataclass
class FlightOutcome:
    """What one flight gave: how it ended, its leg RMSEs, its times and its flight.csv."""

    plan: FlightPlan
    aborted: bool
    abort_reason: str | None
    legs_rmse_m: dict  # leg -> RMSE (m) from flight.csv (runlog.leg_metrics; a leg not flown is absent)
    vehicle_time_s: float
    wall_time_s: float
    table: runlog.FlightTable | None = field(default=None, repr=False)
    rotor_drag_1_s: float | None = None  # what the flight's map lookup used (report.json vehicle)
