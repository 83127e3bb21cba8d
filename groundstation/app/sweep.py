"""``gcs sweep SWEEP.yaml``: a grid over mission and world parameters, each point an experiment, one table of the gains.

A sweep file (docs/guide.md "gcs sweep") names a mission and a grid: for each parameter a list
of values; the points are every combination. Each point is ``run_experiment`` on the mission
with the point's values (by default ``baseline`` and ``map``, each flight with its still-air
twin), into ``OUT/points/<point>/``. Afterwards, and after every point, the table
``OUT/sweep.csv`` (and ``OUT/sweep.parquet`` where pyarrow is importable; it is not a
dependency) has one row per point: the values, the return RMSE and its wind-induced part per
variant, the reductions of ``map`` against ``baseline``, and the wind's share of the return
error. ``OUT/plots/reduction_vs_<parameter>.png`` draws the reductions against each parameter
that takes more than one value (``sweep_plots``).

Resuming: a point is finished when its experiment.json is complete (no ``incomplete``) and was
flown with the same settings (``sweep.key`` in it: a digest of the mission file, the world file,
the point's values and the experiment settings). A rerun with the same ``--out`` skips the
finished points and flies the rest again from the start; a point finished with other settings
is refused (use another ``--out``), so no table mixes two sweeps.

Parameters and where they go (``GRID_KEYS``): ``return_speed_m_s`` (return.speed_m_s),
``outbound_speed_m_s`` (outbound.speed_m_s), ``lookahead_s`` (map.lookahead_s), ``link_loss``,
``link_delay_ms``, ``link_jitter_ms`` (the sitl block's radio), ``jet_exit_speed_m_s`` (every
``jet`` component's ``exit_speed_m_s`` in the world: the sweep writes the point's world file,
``OUT/worlds/<world>_exit<v>.yaml``, from the sweep's world file).
"""

from __future__ import annotations

import csv
import hashlib
import io
import itertools
import json
import math
import os
import shutil
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import yaml

from groundstation.app.atomic import write_bytes_atomic, write_json_atomic, write_text_atomic
from groundstation.app.experiment_plan import (DEFAULT_FIRST_SEED, SLOW_VARIANTS, ExperimentInterrupted,
                                               ExperimentOptions, world_dir_name)
from groundstation.app.mission import RETURN_MODES, Mission, MissionError, load_mission
from windback_schema import Checker, Integer, SchemaError, Text, kind, read_yaml

GRID_KEYS = ("return_speed_m_s", "outbound_speed_m_s", "jet_exit_speed_m_s", "lookahead_s", "link_loss",
             "link_delay_ms", "link_jitter_ms")
"""The parameters a grid may sweep, in the order the table lists them."""
SWEEP_KEYS = ("name", "mission", "world", "grid", "repeats", "first_seed", "variants", "slow_comparison")
DEFAULT_SWEEP_VARIANTS = ("baseline", "map")
"""The variants a point flies by default: the two that the reduction compares."""
DEFAULT_SWEEP_REPEATS = 3
MAX_POINTS = 10000
"""Largest grid accepted: a sweep of more points is almost certainly a mistake in the file."""
SWEEP_FILE = "sweep.json"
TABLE_FILE = "sweep.csv"
PARQUET_FILE = "sweep.parquet"
POINTS_DIR = "points"
WORLDS_DIR = "worlds"
EXPERIMENT_FILE = "experiment.json"


class SweepError(SchemaError):
    """A bad sweep file (``FILE: KEY: PROBLEM``) or a sweep that cannot go on (exit 2)."""


class SweepInterrupted(Exception):
    """Ctrl-C, SIGTERM or SIGHUP: the flights in the air landed; the finished points are in the
    table, and a rerun with the same ``--out`` resumes."""


# -- the file ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Sweep:
    """A checked sweep file: the mission, the world (None: the mission's), the grid in
    ``GRID_KEYS`` order, and the experiment settings of every point."""

    name: str
    path: str
    mission: Mission
    world: str | None
    grid: tuple[tuple[str, tuple[float, ...]], ...]
    repeats: int = DEFAULT_SWEEP_REPEATS
    first_seed: int = DEFAULT_FIRST_SEED
    variants: tuple[str, ...] = DEFAULT_SWEEP_VARIANTS
    slow_comparison: bool = False

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(k for k, _ in self.grid)

    def points(self) -> list["SweepPoint"]:
        """Every combination of the grid's values, the last key varying fastest."""
        return [SweepPoint(dict(zip(self.keys, values))) for values in itertools.product(*(v for _, v in self.grid))]

    def flights_per_point(self) -> int:
        n = len(self.variants) * self.repeats * 2
        return n + (len(SLOW_VARIANTS) * self.repeats * 2 if self.slow_comparison else 0)


@dataclass(frozen=True)
class SweepPoint:
    values: Mapping[str, float] = field(default_factory=dict)

    @property
    def name(self) -> str:
        """The point's directory: ``key-value`` pairs joined by ``_`` (``return_speed_m_s-0.5``)."""
        return "_".join(f"{k}-{_fmt(v)}" for k, v in self.values.items()) or "point"

    def label(self) -> str:
        return ", ".join(f"{k} {_fmt(v)}" for k, v in self.values.items())


def _fmt(value: float) -> str:
    return f"{value:g}"


def _resolve(base: Path, text: str) -> str:
    """A path relative to the sweep file (as it is when it is absolute)."""
    p = Path(os.path.expanduser(text))
    return str(p if p.is_absolute() else (base / p))


def _looks_like_path(world: str) -> bool:
    return "/" in world or "\\" in world or world.endswith((".yaml", ".yml"))


def load_sweep(path: str | os.PathLike) -> Sweep:
    """Read and check a sweep file and its mission; raises SweepError naming the file and key
    (a bad mission raises its own MissionError)."""
    path_s = str(path)
    data = read_yaml(path, SweepError, what="sweep YAML file")
    c = Checker(path_s, SweepError)
    if not isinstance(data, dict):
        raise c.fail(None, f"a sweep must be a mapping of keys, got {kind(data)}")
    c.only(data, None, SWEEP_KEYS)
    c.require(data, None, ("mission", "grid"))
    base = Path(path_s).resolve().parent
    name = Text()(c, data["name"], "name") if "name" in data else Path(path_s).stem
    if not all(ch.isalnum() or ch in "_.-" for ch in name):
        raise c.fail("name", f"must be letters, digits, '_', '.' or '-', got {name!r}")
    mission_path = _resolve(base, Text()(c, data["mission"], "mission"))
    if not Path(mission_path).is_file():  # named here, with the key that gave it
        raise c.fail("mission", f"no such mission file: {mission_path}")
    mission = load_mission(mission_path)
    world = None
    if "world" in data:
        w = Text()(c, data["world"], "world")
        world = _resolve(base, w) if _looks_like_path(w) else w
        if _looks_like_path(w) and not Path(world).is_file():
            raise c.fail("world", f"no such world file: {world}")
    grid_raw = c.mapping(data["grid"], "grid")
    if not grid_raw:
        raise c.fail("grid", f"must give at least one parameter (one of: {', '.join(GRID_KEYS)})")
    c.only(grid_raw, "grid", GRID_KEYS)
    grid = []
    for k in GRID_KEYS:
        if k not in grid_raw:
            continue
        values = grid_raw[k]
        if not isinstance(values, list):
            values = [values]
        if not values:
            raise c.fail(f"grid.{k}", "must list at least one value")
        checked = []
        for i, v in enumerate(values):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
                raise c.fail(f"grid.{k}[{i}]", f"must be a finite number, got {v!r}")
            checked.append(float(v))
        if len(set(checked)) != len(checked):
            raise c.fail(f"grid.{k}", f"a value is repeated in {values}")
        grid.append((k, tuple(checked)))
    n_points = math.prod(len(v) for _, v in grid)
    if n_points > MAX_POINTS:
        raise c.fail("grid", f"{n_points} points: more than {MAX_POINTS}")
    repeats = Integer(ge=1)(c, data["repeats"], "repeats") if "repeats" in data else DEFAULT_SWEEP_REPEATS
    first_seed = Integer(ge=0)(c, data["first_seed"], "first_seed") if "first_seed" in data else DEFAULT_FIRST_SEED
    variants = DEFAULT_SWEEP_VARIANTS
    if "variants" in data:
        raw = data["variants"]
        if not isinstance(raw, list) or not raw:
            raise c.fail("variants", f"must be a list of return modes, got {kind(raw)}")
        for i, v in enumerate(raw):
            if v not in RETURN_MODES:
                raise c.fail(f"variants[{i}]", f"must be one of {', '.join(RETURN_MODES)}, got {v!r}")
        if len(set(raw)) != len(raw):
            raise c.fail("variants", f"a variant is repeated in {raw}")
        if "baseline" not in raw or "map" not in raw:
            raise c.fail("variants", f"must include baseline and map (the reduction compares them), got {raw}")
        variants = tuple(raw)
    slow = data.get("slow_comparison", False)
    if not isinstance(slow, bool):
        raise c.fail("slow_comparison", f"must be true or false, got {kind(slow)}")
    sweep = Sweep(name, path_s, mission, world, tuple(grid), repeats, first_seed, variants, slow)
    for point in sweep.points():  # every point's mission must be valid before anything flies
        point_mission(sweep, point, None)
    return sweep


# -- a point ------------------------------------------------------------------------------------
def base_world(sweep: Sweep) -> str:
    return sweep.world or sweep.mission.sitl.world


def point_mission(sweep: Sweep, point: SweepPoint, worlds_dir: Path | None) -> tuple[Mission, str]:
    """The mission and world (name or file) that ``point`` flies; with ``worlds_dir`` None only
    checks (no world file is written). Raises SweepError naming the sweep file and grid key."""
    c = Checker(sweep.path, SweepError)
    m, v = sweep.mission, point.values
    world = base_world(sweep)

    def bad(key: str, exc: SchemaError) -> SweepError:
        return c.fail(f"grid.{key}", f"{_fmt(v[key])}: {exc.problem}")

    if "return_speed_m_s" in v:
        if not v["return_speed_m_s"] > 0:
            raise c.fail("grid.return_speed_m_s", f"must be > 0, got {_fmt(v['return_speed_m_s'])}")
        m = replace(m, return_leg=replace(m.return_leg, speed_m_s=v["return_speed_m_s"]))
    if "outbound_speed_m_s" in v:
        if not v["outbound_speed_m_s"] > 0:
            raise c.fail("grid.outbound_speed_m_s", f"must be > 0, got {_fmt(v['outbound_speed_m_s'])}")
        m = replace(m, outbound=replace(m.outbound, speed_m_s=v["outbound_speed_m_s"]))
    if "lookahead_s" in v:
        from groundstation.app.mission import MAX_LOOKAHEAD_S

        if not 0.0 <= v["lookahead_s"] <= MAX_LOOKAHEAD_S:
            raise c.fail("grid.lookahead_s", f"must be in 0 .. {MAX_LOOKAHEAD_S:g} s, got {_fmt(v['lookahead_s'])}")
        m = replace(m, map=replace(m.map, lookahead_s=v["lookahead_s"]))
    link = {k: v.get(k) for k in ("link_loss", "link_delay_ms", "link_jitter_ms")}
    if any(x is not None for x in link.values()):
        try:
            m = m.with_link(link["link_loss"], link["link_delay_ms"], link["link_jitter_ms"], origin=sweep.path)
        except MissionError as exc:
            key = (exc.key or "").split(".")[-1]
            raise (bad(key, exc) if key in v else c.fail("grid", f"{point.label()}: {exc.key}: {exc.problem}")) \
                from None
    if "jet_exit_speed_m_s" in v:
        world = jet_world(sweep, v["jet_exit_speed_m_s"], worlds_dir)
    return m, world


def jet_world(sweep: Sweep, exit_speed_m_s: float, worlds_dir: Path | None) -> str:
    """The sweep's world file with every ``jet`` component's ``exit_speed_m_s`` set, written as
    ``worlds_dir/<stem>_exit<v>.yaml`` (absolute path returned); with ``worlds_dir`` None only checked."""
    c = Checker(sweep.path, SweepError)
    key = "grid.jet_exit_speed_m_s"
    world = base_world(sweep)
    if not _looks_like_path(world) or not Path(world).is_file():
        raise c.fail(key, f"needs the world as a YAML file to change, but the world is {world!r}: give the sweep's "
                          "world: as a file (the packaged worlds are sitl_vehicle/worlds/*.yaml)")
    if not exit_speed_m_s > 0:
        raise c.fail(key, f"must be > 0, got {_fmt(exit_speed_m_s)}")
    data = read_yaml(world, SweepError, what="world YAML file")
    jets = [comp for comp in (data.get("wind") or []) if isinstance(comp, dict) and comp.get("type") == "jet"] \
        if isinstance(data, dict) else []
    if not jets:
        raise c.fail(key, f"the world {world} has no jet component to change")
    for comp in jets:
        comp["exit_speed_m_s"] = float(exit_speed_m_s)
    path = Path(worlds_dir or ".") / f"{Path(world).stem}_exit{_fmt(exit_speed_m_s)}.yaml"
    if worlds_dir is not None:
        header = (f"# {world} with every jet's exit_speed_m_s = {_fmt(exit_speed_m_s)} m/s, written by gcs sweep "
                  f"{sweep.path}\n")
        worlds_dir.mkdir(parents=True, exist_ok=True)
        write_text_atomic(path, header + yaml.safe_dump(data, sort_keys=False))
    return str(path.resolve())


def _digest_file(path: str) -> str | None:
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return None


def point_key(sweep: Sweep, point: SweepPoint) -> str:
    """What a finished point must have been flown with to be skipped (module docstring)."""
    world = base_world(sweep)
    settings = {"mission": _digest_file(sweep.mission.path), "world": world,
                "world_file": _digest_file(world) if _looks_like_path(world) else None,
                "values": dict(point.values), "repeats": sweep.repeats, "first_seed": sweep.first_seed,
                "variants": list(sweep.variants), "slow_comparison": sweep.slow_comparison}
    return hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:16]


def finished_point(point_dir: Path, key: str) -> dict | None:
    """The point's experiment.json when it is complete and was flown with ``key``, None when it
    is not finished; raises SweepError for one finished with other settings."""
    try:
        data = json.loads((point_dir / EXPERIMENT_FILE).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("incomplete") is not None or "variants" not in data:
        return None
    if (data.get("sweep") or {}).get("key") != key:
        raise SweepError(str(point_dir / EXPERIMENT_FILE), "sweep.key", "this point was finished with other "
                         "settings (mission, world, values, repeats or variants): resume with the same sweep file, "
                         "or give another --out")
    return data


# -- the table ----------------------------------------------------------------------------------
def _mean(data: Mapping, variant: str, figure: str) -> float | None:
    v = (data.get("variants") or {}).get(variant)
    return None if v is None else v[figure]["mean"]


def table_row(sweep: Sweep, point: SweepPoint, data: Mapping, out_dir: Path) -> dict:
    """One point's row: its values, the figures of each variant, the reductions, the wind's share."""
    row: dict[str, Any] = {"point": point.name}
    row.update(point.values)
    row["repeats"] = data.get("repeats")
    for variant in sweep.variants:
        ret, wind = _mean(data, variant, "return_rmse_m"), _mean(data, variant, "return_wind_rmse_m")
        row[f"{variant}_return_rmse_m"] = ret
        row[f"{variant}_return_wind_rmse_m"] = wind
        row[f"{variant}_wind_share"] = None if ret in (None, 0.0) or wind is None else wind / ret
    red = data.get("reduction_pct") or {}
    row["reduction_pct"] = red.get("map_vs_baseline")
    row["wind_reduction_pct"] = red.get("wind_map_vs_baseline")
    if "oracle" in sweep.variants:
        row["oracle_reduction_pct"] = red.get("oracle_vs_baseline")
    row["flights"] = len(data.get("flights") or [])
    row["aborted_flights"] = len(data.get("aborted_flights") or [])
    row["wall_time_s"] = data.get("wall_time_s")
    row["experiment"] = os.path.relpath(out_dir / POINTS_DIR / point.name / EXPERIMENT_FILE, out_dir)
    return row


def table_columns(sweep: Sweep) -> list[str]:
    cols = ["point", *sweep.keys, "repeats"]
    for variant in sweep.variants:
        cols += [f"{variant}_return_rmse_m", f"{variant}_return_wind_rmse_m", f"{variant}_wind_share"]
    cols += ["reduction_pct", "wind_reduction_pct"] + (["oracle_reduction_pct"] if "oracle" in sweep.variants else [])
    return cols + ["flights", "aborted_flights", "wall_time_s", "experiment"]


def write_table(sweep: Sweep, rows: Sequence[Mapping], out_dir: Path) -> list[Path]:
    """``sweep.csv`` (empty cells where a figure is missing) and, where pyarrow is importable,
    ``sweep.parquet`` with the same columns; returns the files written."""
    cols = table_columns(sweep)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for row in rows:
        w.writerow(["" if row.get(k) is None else (repr(row[k]) if isinstance(row[k], float) else row[k])
                    for k in cols])
    write_text_atomic(out_dir / TABLE_FILE, buf.getvalue())
    written = [out_dir / TABLE_FILE]
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return written
    table = pa.table({k: [row.get(k) for row in rows] for k in cols})
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    write_bytes_atomic(out_dir / PARQUET_FILE, sink.getvalue().to_pybytes())
    return written + [out_dir / PARQUET_FILE]


def read_table(path: str | os.PathLike) -> list[dict]:
    """sweep.csv back as rows (numbers as floats, empty cells as None)."""
    rows = []
    with open(path, newline="") as fh:
        for rec in csv.DictReader(fh):
            row: dict[str, Any] = {}
            for k, v in rec.items():
                if v == "":
                    row[k] = None
                else:
                    try:
                        row[k] = float(v)
                    except ValueError:
                        row[k] = v
            rows.append(row)
    return rows


# -- running ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SweepOptions:
    out_dir: str | os.PathLike | None = None  # default runs/<UTC time>-<name>-sweep/; an earlier sweep's: resume
    runs_root: str | os.PathLike = "runs"
    jobs: int = 1
    pool: Any = None  # a pool to fly in (experiment_pool); made from jobs when None
    draw_plots: Callable[[Sweep, Sequence[Mapping], Path], list[Path]] | None = None
    console: Any = None
    quiet: bool = False
    fly: Callable | None = None  # flight.fly by default (tests)
    sitl_command: tuple[str, ...] | None = None


@dataclass
class SweepResult:
    out_dir: Path
    rows: list[dict]
    skipped: list[str]  # points found finished
    files: list[Path]  # the table and the plots


def sweep_out_dir(sweep: Sweep, options: SweepOptions) -> Path:
    """``--out DIR``: new, empty, or an earlier sweep's (it holds sweep.json: resumed); anything
    else is refused (RunDirError). Without it, a new ``runs/<UTC time>-<name>-sweep/``."""
    from groundstation.app.rundir import RunDirError, new_run_dir

    if options.out_dir is None:
        return new_run_dir(options.runs_root, f"{sweep.name}-sweep")
    out = Path(options.out_dir)
    if out.exists() and not out.is_dir():
        raise RunDirError(f"{out}: exists and is not a directory")
    if out.is_dir() and any(out.iterdir()) and not (out / SWEEP_FILE).is_file():
        raise RunDirError(f"{out}: not empty and holds no {SWEEP_FILE}: a sweep resumes only its own directory")
    out.mkdir(parents=True, exist_ok=True)
    return out


def _duration(s: float) -> str:
    s = max(0, int(round(s)))
    return f"{s // 3600}h{s % 3600 // 60:02d}m{s % 60:02d}s" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


def run_sweep(sweep: Sweep, options: SweepOptions = SweepOptions()) -> SweepResult:
    """Fly every unfinished point, write the table and the plots (module docstring).

    Raises SweepInterrupted (Ctrl-C, SIGTERM, SIGHUP), SweepError (a point finished with other
    settings), RunDirError (a used --out that is not a sweep's), and what ``run_experiment``
    raises.
    """
    from rich.console import Console

    from groundstation.app.experiment import run_experiment
    from groundstation.app.experiment_pool import make_pool

    console = options.console if options.console is not None else Console()

    def say(text: str) -> None:
        if not options.quiet:
            console.print(text, markup=False, highlight=False, soft_wrap=True)

    out_dir = sweep_out_dir(sweep, options)
    points = sweep.points()
    keys = {p.name: point_key(sweep, p) for p in points}
    write_json_atomic(out_dir / SWEEP_FILE, {
        "name": sweep.name, "sweep_file": str(Path(sweep.path).resolve()), "mission": sweep.mission.name,
        "mission_file": sweep.mission.path, "world": base_world(sweep),
        "grid": {k: list(v) for k, v in sweep.grid}, "repeats": sweep.repeats, "first_seed": sweep.first_seed,
        "variants": list(sweep.variants), "slow_comparison": sweep.slow_comparison,
        "points": [{"point": p.name, "values": dict(p.values), "key": keys[p.name]} for p in points]})
    if Path(sweep.path).resolve() != (out_dir / "sweep.yaml").resolve():
        write_bytes_atomic(out_dir / "sweep.yaml", Path(sweep.path).read_bytes())  # what was flown, beside it
    done: dict[str, dict] = {}
    for p in points:
        data = finished_point(out_dir / POINTS_DIR / p.name, keys[p.name])
        if data is not None:
            done[p.name] = data
    skipped = [p.name for p in points if p.name in done]
    todo = [p for p in points if p.name not in done]
    per_point = sweep.flights_per_point()
    total_flights = per_point * len(todo)
    say(f"sweep {sweep.name}: {len(points)} point{'s' if len(points) != 1 else ''} of {sweep.mission.name} "
        f"({' x '.join(f'{len(v)} {k}' for k, v in sweep.grid)}), {per_point} flights each, in {out_dir}"
        + (f"; {len(skipped)} finished before, skipped" if skipped else ""))

    def rows() -> list[dict]:
        return [table_row(sweep, p, done[p.name], out_dir) for p in points if p.name in done]

    pool = options.pool if options.pool is not None else make_pool(options.jobs, console)
    wall0 = time.monotonic()
    flights_done = 0
    try:
        for n, point in enumerate(todo, 1):
            point_dir = out_dir / POINTS_DIR / point.name
            if point_dir.exists():  # an unfinished point (finished_point said so): flown again from the start
                shutil.rmtree(point_dir)
            mission, world = point_mission(sweep, point, out_dir / WORLDS_DIR)
            before = flights_done

            def on_flight(k: int, total: int, outcome, n=n, point=point, before=before) -> None:
                nonlocal flights_done
                flights_done = before + k
                elapsed = time.monotonic() - wall0
                eta = elapsed / flights_done * (total_flights - flights_done)
                ret = outcome.legs_rmse_m.get("return")
                status = f"ABORTED: {outcome.abort_reason}" if outcome.aborted else (
                    f"return {ret * 1000:.1f} mm" if ret is not None else "no return leg")
                pl = outcome.plan
                say(f"[{flights_done}/{total_flights} flights, point {n}/{len(todo)}] {pl.group} "
                    f"{world_dir_name(pl.world)} {pl.variant} seed {pl.seed}: {status}; elapsed {_duration(elapsed)}, ETA {_duration(eta)}")

            eopts = ExperimentOptions(
                sitl=True, lockstep=True, variants=sweep.variants, repeats=sweep.repeats, first_seed=sweep.first_seed,
                out_dir=point_dir, world=world, slow_comparison=sweep.slow_comparison, console=console, quiet=True,
                fly=options.fly, sitl_command=options.sitl_command, pool=pool, on_flight=on_flight,
                extra={"sweep": {"name": sweep.name, "point": point.name, "values": dict(point.values),
                                 "key": keys[point.name], "sweep_file": str(Path(sweep.path).resolve())}})
            t0 = time.monotonic()
            try:
                result = run_experiment(mission, eopts)
            except ExperimentInterrupted as exc:
                write_table(sweep, rows(), out_dir)
                raise SweepInterrupted(f"{exc}; {len(done)} of {len(points)} points finished (table in "
                                       f"{out_dir / TABLE_FILE}); resume with: gcs sweep {sweep.path} --out {out_dir}") from None
            done[point.name] = result.data
            write_table(sweep, rows(), out_dir)
            red, wred = result.data["reduction_pct"]["map_vs_baseline"], result.data["reduction_pct"][
                "wind_map_vs_baseline"]
            say(f"point {n}/{len(todo)} {point.label()}: map {_pct(red)} than baseline, wind-induced part "
                f"{_pct(wred)} ({time.monotonic() - t0:.1f} s)")
    finally:
        if options.pool is None:
            pool.close()
    all_rows = rows()
    files = write_table(sweep, all_rows, out_dir)
    if options.draw_plots is not None:
        try:
            files += list(options.draw_plots(sweep, all_rows, out_dir))
        except Exception as exc:  # a picture must never cost the table
            say(f"warning: plots not drawn: {type(exc).__name__}: {exc}")
    return SweepResult(out_dir, all_rows, skipped, files)


def _pct(reduction: float | None) -> str:
    from groundstation.app.experiment_figures import reduction_words

    return reduction_words(reduction)
