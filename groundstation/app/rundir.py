"""A flight's run directory: making it, recording into it while flying, and the report and plots after.

The files and their content are DESIGN's ("What a flight writes"); the formats themselves are
``runlog`` (flight.csv, report.json) and ``mapfile`` (map.npz). This module decides *when* each is
written: flight.csv row by row, map.npz refreshed at least once a second of either clock while
recording, report.json and plots/ once the flight is over (also after an abort).
"""

from __future__ import annotations

import copy
import datetime as _dt
import math
import os
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from groundstation.app import mapfile, plot_workers, runlog
from groundstation.app.atomic import write_json_atomic
from groundstation.app.mission import Mission
from groundstation.method.control import TICK_S
from groundstation.method.dmap import DisturbanceMap

MAP_FILE = "map.npz"
REPORT_FILE = "report.json"
FLIGHT_FILE = "flight.csv"
MAP_SAVE_PERIOD_S = 1.0
"""map.npz is rewritten at least this often while recording, on both clocks: once a wall second
(a crash of the ground station loses at most a second of it) and once a vehicle second (a
lockstep run at 15x writes 15 a wall second). Each save compresses, writes and fsyncs the file
and its directory, 2-8 ms on the machines of docs/benchmarks.md, more on a slow disk: the
refreshes while recording are written by a thread of their own (:class:`MapRefresher`), so the
50 Hz loop only copies the record. Also saved when the outbound ends and when the flight ends."""


def utc_stamp(now: _dt.datetime | None = None) -> str:
    """``YYYYmmddTHHMMSSZ`` of ``now`` (default: the current UTC time)."""
    now = now or _dt.datetime.now(_dt.timezone.utc)
    return now.strftime("%Y%m%dT%H%M%SZ")


TLOG_FILE = "telemetry.tlog"
PLOTS_DIR = "plots"
MAP_PICTURE = "map.png"  # ``gcs map show map.npz`` draws it beside the map
RUN_FILES = (FLIGHT_FILE, MAP_FILE, MAP_PICTURE, REPORT_FILE, TLOG_FILE)
"""What a flight (and ``gcs report``, ``gcs map show``) writes at the top of a run directory,
besides ``PLOTS_DIR``; ``--overwrite`` removes these and nothing else."""


class RunDirError(Exception):
    """An ``--out`` directory that is not used: the message names it and says why (exit 2)."""


def _is_temporary(p: Path) -> bool:
    """A temporary of an atomic write (``.NAME.<random>.tmp``) that a killed process left."""
    return p.name.startswith(".") and p.name.endswith(".tmp") and p.is_file()


def _is_run_file(p: Path) -> bool:
    if p.is_dir() and p.name == PLOTS_DIR:
        return all(q.is_file() and (q.suffix == ".png" or _is_temporary(q)) for q in p.iterdir())
    return p.is_file() and (p.name in RUN_FILES or _is_temporary(p))


def refuse_used_dir(path: Path, what: str = "run") -> None:
    """Raise RunDirError if ``path`` exists and is not an empty directory (without --overwrite)."""
    if path.exists() and not path.is_dir():
        raise RunDirError(f"{path}: exists and is not a directory")
    held = sorted(p.name for p in path.iterdir()) if path.is_dir() else []
    if held:
        shown = ", ".join(held[:4]) + (f" and {len(held) - 4} more" if len(held) > 4 else "")
        raise RunDirError(f"{path}: not empty (holds {shown}): a used {what} directory is not overwritten; "
                          f"choose another --out, or pass --overwrite to replace the {what} in it")


def clear_run_dir(run_dir: Path) -> None:
    """Remove a previous run's files from ``run_dir`` (``--overwrite``), so none of them is left
    beside the new run's. Raises RunDirError, removing nothing, if it holds anything else."""
    foreign = sorted(p.name for p in run_dir.iterdir() if not _is_run_file(p))
    if foreign:
        raise RunDirError(f"{run_dir}: --overwrite replaces a run, but {', '.join(foreign[:4])} "
                          f"{'is' if len(foreign) == 1 else 'are'} not a run's: nothing removed")
    for p in run_dir.iterdir():
        if p.is_dir():
            for q in p.iterdir():
                q.unlink()
            p.rmdir()
        else:
            p.unlink()


def make_run_dir(name: str, out_dir: str | os.PathLike | None, runs_root: str | os.PathLike = "runs",
                 overwrite: bool = False) -> Path:
    """``out_dir`` (created if needed; RunDirError if it is not empty, unless ``overwrite``:
    then the run in it is removed first, :func:`clear_run_dir`) or a new
    ``runs_root/<UTC time>-<name>/``."""
    if out_dir is not None:
        run_dir = Path(out_dir)
        if overwrite and run_dir.is_dir():
            clear_run_dir(run_dir)
        refuse_used_dir(run_dir)
        run_dir.mkdir(parents=True, exist_ok=True)
        return run_dir
    return new_run_dir(runs_root, name)


def new_run_dir(root: str | os.PathLike, name: str) -> Path:
    """A new, empty ``root/<UTC time>-<name>/`` (``-2``, ``-3``... appended when taken)."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    base = f"{utc_stamp()}-{name}"
    for i in range(1, 1000):
        run_dir = root / (base if i == 1 else f"{base}-{i}")
        try:
            run_dir.mkdir()
            return run_dir
        except FileExistsError:
            continue
    raise OSError(f"{root}: cannot create a run directory for {base}")


SETPOINT_GAP_S = 2.0 * TICK_S
"""A setpoint sent more than two control periods (40 ms, wall clock) after the previous one is a gap
in the 50 Hz stream: the vehicle then flies the previous one for a whole extra period."""


class SetpointTiming:
    """Wall-clock intervals between consecutive setpoints and the cost of each map.npz save, for
    report.json's ``setpoint_timing``: whether the periodic save delays the 50 Hz stream (a save
    falls between one tick's setpoint and the next; the interval after it includes it). Meaningful
    in real time; in lockstep the intervals are the simulation's pace."""

    def __init__(self, clock=time.perf_counter):
        self.clock = clock
        self.intervals_s: list[float] = []
        self.after_save_s: list[float] = []
        self.save_s: list[float] = []
        self._last_s: float | None = None
        self._saved = False

    def sent(self) -> None:
        now = self.clock()
        if self._last_s is not None:
            dt = now - self._last_s
            self.intervals_s.append(dt)
            if self._saved:
                self.after_save_s.append(dt)
        self._saved = False
        self._last_s = now

    def map_saved(self, duration_s: float) -> None:
        self.save_s.append(duration_s)
        self._saved = True

    def as_dict(self) -> dict:
        iv = np.asarray(self.intervals_s)
        after = np.asarray(self.after_save_s)
        saves = np.asarray(self.save_s)
        return {
            "setpoints": len(iv) + (self._last_s is not None),
            "interval_median_s": float(np.median(iv)) if len(iv) else None,
            "interval_p99_s": float(np.percentile(iv, 99)) if len(iv) else None,
            "interval_max_s": float(iv.max()) if len(iv) else None,
            "gap_threshold_s": SETPOINT_GAP_S,
            "gaps": int((iv > SETPOINT_GAP_S).sum()),
            "map_saves": len(saves),
            "map_save_mean_s": float(saves.mean()) if len(saves) else None,
            "map_save_max_s": float(saves.max()) if len(saves) else None,
            "interval_after_save_max_s": float(after.max()) if len(after) else None,
            "gaps_after_save": int((after > SETPOINT_GAP_S).sum()),
        }


class MapRefresher:
    """Writes the in-flight refreshes of map.npz from a thread of its own.

    :meth:`submit` hands over a copy of the record (the loop keeps appending to its own) and
    returns at once, unless the previous refresh is still being written: then it waits for that
    one first, so every refresh asked for reaches the disk, in order, and at most one write runs
    beside the loop. The write itself is ``mapfile.save_map`` (atomic, fsynced): its compression
    and fsyncs release the interpreter lock. :meth:`wait` returns when nothing is left to write;
    every synchronous save waits first, so an older refresh never lands over a newer file. A
    refresh that fails is kept as :attr:`error` (the first one) for the run's warnings; the
    flight goes on.
    """

    def __init__(self, path: Path):
        self.path = path
        self.error: Exception | None = None
        self._cond = threading.Condition()
        self._job: tuple[DisturbanceMap, dict] | None = None
        self._busy = False
        self._thread: threading.Thread | None = None

    def submit(self, dmap: DisturbanceMap, meta: dict) -> None:
        with self._cond:
            while self._job is not None or self._busy:
                self._cond.wait()
            self._job = (dmap, meta)
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="map.npz refresh", daemon=True)
                self._thread.start()
            self._cond.notify_all()

    def wait(self) -> None:
        with self._cond:
            while self._job is not None or self._busy:
                self._cond.wait()

    def _run(self) -> None:
        while True:
            with self._cond:
                while self._job is None:
                    self._cond.wait()
                (dmap, meta), self._job = self._job, None
                self._busy = True
            try:
                mapfile.save_map(self.path, dmap, meta)
            except Exception as exc:  # noqa: BLE001 - kept for the run's warnings, the flight goes on
                if self.error is None:
                    self.error = exc
            finally:
                with self._cond:
                    self._busy = False
                    self._cond.notify_all()


class RunRecorder:
    """What the flight writes while it flies: flight.csv, one row a tick, and the outbound's
    record with map.npz kept fresh (``MAP_SAVE_PERIOD_S`` on the wall clock and the vehicle's)."""

    def __init__(self, run_dir: Path, world: str | None = None):
        self.run_dir = Path(run_dir)
        self.world = world  # the SITL's world, recorded in the map's meta (None: a real vehicle)
        self.csv = runlog.FlightCsvWriter(self.run_dir / FLIGHT_FILE)
        self.dmap = DisturbanceMap()
        self.map_meta: dict = {}
        self._saved_wall_s = -math.inf
        self._saved_t_s = -math.inf
        self.timing = SetpointTiming()
        self.refresher = MapRefresher(self.run_dir / MAP_FILE)

    def log(self, row: runlog.FlightRow) -> None:
        self.csv.write(row)

    def start_map(self, meta: dict) -> None:
        """The record's meta (mission, world, leg...); ``complete`` is False until :meth:`complete_map`."""
        self.map_meta = dict(meta, world=self.world, complete=False)

    def record(self, t_s: float, pos_ned_m: Sequence[float], vel_ned_m_s: Sequence[float],
               force_ned_n: Sequence[float], torque_frd_nm: Sequence[float] | None) -> None:
        """One outbound sample (reference time ``t_s``); map.npz refreshed when a second has passed."""
        self.dmap.append(t_s, pos_ned_m, vel_ned_m_s, force_ned_n, torque_frd_nm)
        now = time.monotonic()
        if now - self._saved_wall_s >= MAP_SAVE_PERIOD_S or t_s - self._saved_t_s >= MAP_SAVE_PERIOD_S:
            t0 = time.perf_counter()
            self.refresher.submit(self.dmap.copy(), copy.deepcopy(dict(self.map_meta, samples=len(self.dmap))))
            self.timing.map_saved(time.perf_counter() - t0)
            self._saved_wall_s = now
            self._saved_t_s = t_s

    @property
    def map_complete(self) -> bool:
        return self.map_meta.get("complete") is True

    def complete_map(self) -> None:
        """The outbound is over: mark the record complete, save it, build its index now (not in
        the return's first tick)."""
        if self.map_meta.get("complete") is False and len(self.dmap):
            self.map_meta["complete"] = True
            self.save_map()
            self.dmap.build_index()

    def merge_prior(self, prior: DisturbanceMap, k: int, max_distance_m: float, rotor_drag_1_s: float,
                    mass_kg: float) -> dict:
        """This trip's complete record merged with a map of earlier trips (method.trips): the record
        the return flies on and map.npz holds from now on; returns the merge's figures."""
        from groundstation.method.trips import merge_trips

        merged, figures = merge_trips(prior, self.dmap, k=k, max_distance_m=max_distance_m,
                                      rotor_drag_1_s=rotor_drag_1_s, mass_kg=mass_kg)
        self.dmap = merged
        self.map_meta["trips"] = figures
        self.save_map()
        self.dmap.build_index()
        return figures

    def save_map(self) -> None:
        """Write map.npz now, in this thread, after any refresh still being written."""
        t0 = time.perf_counter()
        self.refresher.wait()
        mapfile.save_map(self.run_dir / MAP_FILE, self.dmap, dict(self.map_meta, samples=len(self.dmap)))
        self.timing.map_saved(time.perf_counter() - t0)

    def close(self) -> list[str]:
        """Close flight.csv and save the map a last time; returns warnings (a map that could not
        be written must not cost the rest of the run)."""
        self.csv.close()
        self.refresher.wait()
        warnings = []
        if self.refresher.error is not None:
            warnings.append(f"{MAP_FILE} not refreshed while recording: {self.refresher.error}")
        if len(self.dmap):
            try:
                self.save_map()
            except Exception as exc:  # noqa: BLE001 - any failure is reported, the run stays
                warnings.append(f"{MAP_FILE} not written: {exc}")
        return warnings


class TickTimes:
    """Ticks counted and the vehicle, wall and CPU clocks at the first and the latest of them."""

    def __init__(self):
        self.ticks = 0
        self.first_ms: int | None = None
        self.last_ms: int | None = None
        self._first = (0.0, 0.0)  # (wall, cpu) seconds
        self._last = (0.0, 0.0)

    def count(self, time_ms: int) -> None:
        now = (time.perf_counter(), time.process_time())
        if self.first_ms is None:
            self.first_ms = time_ms
            self._first = now
        self.last_ms = time_ms
        self._last = now
        self.ticks += 1

    @property
    def vehicle_time_s(self) -> float:
        return 0.0 if self.first_ms is None else (self.last_ms - self.first_ms) / 1000.0

    @property
    def wall_time_s(self) -> float:
        return 0.0 if self.first_ms is None else self._last[0] - self._first[0]

    @property
    def cpu_time_s(self) -> float:
        """CPU seconds of this process (all threads) over the same ticks."""
        return self._last[1] - self._first[1]


@dataclass(frozen=True)
class FlightFacts:
    """The flight's own figures for report.json (zeros and None before a flight ran)."""

    map_samples: int = 0
    motor_time_constant_s: float | None = None
    ticks: int = 0
    vehicle_time_s: float = 0.0
    wall_time_s: float | None = None
    cpu_time_s: float | None = None
    setpoint_resends: int = 0
    warnings: tuple[str, ...] = ()
    response_lag: dict | None = None  # method.response.LeadSchedule.as_dict()
    # the observer's accelerometer noise at the return's start, m/s^2 per sample, NED (measured, floor)
    accel_noise_m_s2: tuple[tuple[float, float, float], float] | None = None
    setpoint_timing: dict | None = None  # SetpointTiming.as_dict()
    thrust_scale: dict | None = None  # method.hover.HoverThrustScale.as_dict()
    trips: dict | None = None  # method.trips.merge_trips's figures (gcs fly --map)
    # the autopilot's local position minus the simulator's TRUE_POS at take-off, m NED (a firmware rig)
    truth_frame_offset_m: tuple[float, float, float] | None = None
    record_delay_s: float | None = None  # how far back the record was moved for the return, s (None: not moved)
    record_smoothing_m: float | None = None  # the record's smoothing sigma along the path, m (None: not smoothed)
    return_learning: dict | None = None  # method.learning.ReturnLearner.facts (None: not learning)


def write_report(run_dir: Path, mission: Mission, aborted: bool, reason: str | None, facts: FlightFacts, *,
                 sitl_flown: bool, lockstep: bool, connection=None, sitl=None,
                 rotor_drag_source: str | None = None) -> dict:
    """Write report.json from flight.csv's leg figures and the flight's facts; returns the report.

    ``connection``: the open ``link.connection.Connection`` (its counters), ``sitl``: the
    ``SitlProcess`` when ``--sitl`` started one."""
    legs: dict = {}
    csv_path = run_dir / FLIGHT_FILE
    if csv_path.exists():
        try:
            legs = runlog.leg_metrics(runlog.read_flight_csv(csv_path), mission.leg_speeds(), TICK_S)
        except runlog.RunFileError:
            legs = {}
    stats = connection.stats if connection is not None else None
    extra = {
        "autopilot": mission.autopilot,
        "connection": "sitl" if sitl_flown else mission.connection,
        "world": mission.sitl.world if sitl_flown else None,
        "seed": mission.sitl.seed if sitl_flown else None,
        "lockstep": bool(sitl_flown and lockstep),
        "sitl_link": ({"loss": mission.sitl.link_loss, "delay_ms": mission.sitl.link_delay_ms,
                       "jitter_ms": mission.sitl.link_jitter_ms, "vibration": mission.sitl.vibration}
                      if sitl_flown else None),
        "route_ned_m": [list(p) for p in mission.route.points_ned_m],
        "map": {"lookup": mission.map.lookup, "k": mission.map.k, "max_distance_m": mission.map.max_distance_m,
                "lookahead_s": (facts.response_lag or {}).get("lookahead_s", mission.map.lookahead_s),
                "vertical_lookahead_s": mission.map.vertical_lookahead_s,
                "lag_compensation": (facts.response_lag or {}).get("lag_compensation", mission.map.lag_compensation),
                "delay_compensation_s": facts.record_delay_s,
                "response_smoothing_m": facts.record_smoothing_m,
                "samples": facts.map_samples, "trips": facts.trips,
                "return_learning": facts.return_learning},
        "estimator": {"force_cutoff_hz": mission.estimator.force_cutoff_hz,
                      "residual_cutoff_hz": mission.estimator.residual_cutoff_hz,
                      "bias_cutoff_hz": mission.estimator.bias_cutoff_hz,
                      "observer": mission.estimator.observer,
                      "position_noise_m": mission.estimator.position_noise_m,
                      "disturbance_walk_m_s2": mission.estimator.disturbance_walk_m_s2,
                      "accel_noise_m_s2": (list(facts.accel_noise_m_s2[0]) if facts.accel_noise_m_s2 else None),
                      "accel_noise_floor_m_s2": (facts.accel_noise_m_s2[1] if facts.accel_noise_m_s2 else None)},
        "vehicle": {"mass_kg": mission.vehicle.mass_kg, "max_thrust_n": mission.vehicle.max_thrust_n,
                    "motor_time_constant_s": facts.motor_time_constant_s,
                    "rotor_drag_1_s": mission.vehicle.rotor_drag_1_s, "rotor_drag_source": rotor_drag_source,
                    "thrust_scale": facts.thrust_scale},
        "response_lag": facts.response_lag,
        "truth_frame_offset_m": (list(facts.truth_frame_offset_m) if facts.truth_frame_offset_m is not None
                                 else None),
        "setpoint_timing": facts.setpoint_timing,
        "ticks": facts.ticks,
        "vehicle_time_s": facts.vehicle_time_s,
        "wall_time_s": facts.wall_time_s,
        "gcs_cpu_time_s": facts.cpu_time_s,
        "link": {"packets_received": stats.packets_received if stats else 0,
                 "packets_lost": stats.packets_lost if stats else 0,
                 "bad_data": stats.bad_data if stats else 0,
                 "unsigned_received": stats.unsigned_received if stats else 0,
                 "unsigned_rejected": stats.unsigned_rejected if stats else 0,
                 "bad_signature": stats.bad_signature if stats else 0,
                 "replayed": stats.replayed if stats else 0,
                 "setpoint_resends": facts.setpoint_resends,
                 "signed": bool(connection.signing) if connection is not None else False},
        "warnings": list(facts.warnings),
        "mission_file": mission.path,
        "finished_utc": utc_stamp(),
    }
    if sitl is not None:
        extra["sitl"] = {"command": sitl.command, "pid": sitl.proc.pid if sitl.proc else None,
                         "exit_code": sitl.returncode}
    report = runlog.build_report(mission.name, mission.return_leg.mode, legs, aborted, reason, **extra)
    write_json_atomic(run_dir / REPORT_FILE, report)
    return report


def write_plots(run_dir: Path, say, workers=None) -> None:
    """Draw plots/ after the flight's files are safe (what a figure cannot show is noted in it):
    by ``workers`` (a started ``plot_workers.PlotWorkers``) where given, inline where not or where
    they fail."""
    try:
        if workers is not None and workers.started:
            try:
                workers.draw(run_dir)
                return
            except plot_workers.PlotWorkerError as exc:
                say(f"plot workers: {exc}; drawing here")
        from groundstation.app import plots  # matplotlib: only when plots are drawn

        plots.write_plots(run_dir)
    except KeyboardInterrupt:
        say("plots skipped (interrupted); `gcs report RUN_DIR` draws them")
    except Exception as exc:  # noqa: BLE001 - a plot must never cost the flight's files
        say(f"warning: plots not drawn: {exc}")
