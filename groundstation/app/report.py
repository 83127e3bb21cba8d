"""Reading a run back: the end-of-flight summary, ``gcs report RUN_DIR`` and ``gcs map show MAP.npz``.

The summary comes from the run directory's files only (``report.json`` for the leg figures and
the abort reason, ``flight.csv`` for the phase durations), so the one printed at the end of a
flight and the one ``gcs report`` prints later are the same. Problems with a file raise
:class:`~groundstation.app.runlog.RunFileError` naming it; the two commands turn that into a
message on stderr and exit code 2 (DESIGN "Command line": 2 = bad input).
"""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path

import numpy as np
from rich import box
from rich.console import Console
from rich.table import Table

from groundstation.app import plots
from groundstation.app.atomic import AtomicWriteError
from groundstation.app.exitcodes import EXIT_BAD_INPUT, EXIT_OK
from groundstation.app.runlog import RunFileError, read_flight_csv, read_report
from groundstation.app.wording import counted
from groundstation.method.control import TICK_S

REPORT_FILE = "report.json"



def _fmt(x, fmt: str) -> str:
    try:
        x = float(x)
    except (TypeError, ValueError):
        return "—"
    return format(x, fmt) if math.isfinite(x) else "—"


def _size(n_bytes: int) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if n_bytes < 1000 or unit == "GB":
            return f"{n_bytes:.0f} {unit}" if unit == "B" else f"{n_bytes:.1f} {unit}"
        n_bytes /= 1000.0
    return f"{n_bytes} B"


def run_files(run_dir: str | os.PathLike) -> list[Path]:
    """Every file in the run directory (recursively, hidden temporaries left out), sorted."""
    run_dir = Path(run_dir)
    return sorted(p for p in run_dir.rglob("*") if p.is_file() and not p.name.startswith("."))


def never_flown(run_dir: Path, report: dict) -> bool:
    """A run that ended before its first control tick (no heartbeat, a SITL that would not
    start, a refused set-up): report.json says why, and there is no flight.csv to read."""
    return not (run_dir / plots.FLIGHT_FILE).exists() and not report.get("legs")


def print_summary(run_dir: str | os.PathLike, console: Console | None = None, show_warnings: bool = True) -> None:
    """Print the leg table (RMSE, maximum error, speed, duration, samples), the phase durations,
    the warnings (unless ``show_warnings`` is False: ``gcs fly`` showed them while flying), the
    abort reason if any and the path of every file in ``run_dir``.

    Raises RunFileError if report.json is missing or corrupt, or flight.csv is (a run that never
    flew, :func:`never_flown`, has none).
    """
    console = console if console is not None else Console()
    run_dir = Path(run_dir)
    report = read_report(run_dir / REPORT_FILE)
    flight = None if never_flown(run_dir, report) else read_flight_csv(run_dir / plots.FLIGHT_FILE)
    legs = report.get("legs") or {}
    if not isinstance(legs, dict):
        raise RunFileError(f"{run_dir / REPORT_FILE}: 'legs' is not an object")

    title = f"{report.get('mission', '?')} · return mode {report.get('return_mode', '?')}"
    table = Table(title=title, box=box.SIMPLE_HEAVY, title_justify="left", title_style="bold")
    table.add_column("leg")
    table.add_column("RMSE (m)", justify="right")
    table.add_column("max error (m)", justify="right")
    table.add_column("speed (m/s)", justify="right")
    table.add_column("duration (s)", justify="right")
    table.add_column("samples", justify="right")
    for name, leg in legs.items():
        if not isinstance(leg, dict):
            raise RunFileError(f"{run_dir / REPORT_FILE}: legs.{name} is not an object")
        table.add_row(name, _fmt(leg.get("rmse_m"), ".4f"), _fmt(leg.get("max_error_m"), ".4f"),
                      _fmt(leg.get("speed_m_s"), ".2f"), _fmt(leg.get("duration_s"), ".2f"),
                      _fmt(leg.get("samples"), ".0f"))
    if not legs:
        table.add_row("(no leg flown)", "", "", "", "", "")
    console.print(table)

    segments = plots.phase_segments(flight) if flight is not None and len(flight) else []
    durations: dict[str, float] = {}
    for phase, start_s, end_s in segments:
        durations[phase] = durations.get(phase, 0.0) + (end_s - start_s)
    if segments:
        total_s = segments[-1][2] - segments[0][1]
        parts = ", ".join(f"{p} {d:.2f} s" for p, d in durations.items())
        console.print(f"phases: {parts}; flight {total_s:.2f} s ({len(flight)} ticks)", highlight=False,
                      soft_wrap=True)
    elif flight is None:
        console.print("phases: none, the flight never started (no flight.csv)", style="yellow")
    else:
        console.print("phases: flight.csv has no rows", style="yellow")
    vt, wt = report.get("vehicle_time_s"), report.get("wall_time_s")
    if isinstance(vt, (int, float)) and isinstance(wt, (int, float)) and wt > 0:
        where = f" on world {report['world']}, seed {report.get('seed')}" if report.get("world") else ""
        console.print(f"time: {vt:.2f} s of vehicle time in {wt:.2f} s of wall time ({vt / wt:.1f}x real time)"
                      f"{where}", highlight=False, markup=False, soft_wrap=True)
    response = _response_line(report.get("response_lag"))
    if response:
        console.print(response, highlight=False, markup=False, soft_wrap=True)
    warnings = report.get("warnings")
    if isinstance(warnings, list) and show_warnings:
        for w in warnings:
            console.print(f"warning: {w}", style="yellow", highlight=False, markup=False, soft_wrap=True)
    if report.get("aborted"):
        console.print(f"ABORTED: {report.get('abort_reason') or 'no reason given'}", style="bold red",
                      highlight=False, markup=False)
    else:
        console.print("completed: not aborted", style="green")

    console.print("files:", style="bold")
    for path in run_files(run_dir):
        console.print(f"  {path}  ({_size(path.stat().st_size)})", highlight=False, markup=False, soft_wrap=True)


def _numbers(x, n: int) -> list[float] | None:
    """``x`` as ``n`` finite numbers, or None (a report of another version, or damaged)."""
    if not isinstance(x, list) or len(x) != n or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in x):
        return None
    return [float(v) for v in x]


def _response_line(lag) -> str | None:
    """The vehicle's response as report.json's ``response_lag`` gives it: the lag identified in
    flight and how far the thrust direction departed on the return from what it makes of the
    commands (method.response); None where the report has neither."""
    if not isinstance(lag, dict):
        return None
    parts = []
    ident = lag.get("identified_lag_s")
    if isinstance(ident, (int, float)) and math.isfinite(ident):
        parts.append(f"response lag {ident:.3f} s identified in flight")
    ret = lag.get("return_response")
    if isinstance(ret, dict):
        force, r2 = _numbers(ret.get("residual_force_ne_n"), 2), _numbers(ret.get("r2_ne"), 2)
        if force is not None and r2 is not None:
            parts.append(f"on the return its thrust direction departed from that response by {force[0]:.3f}/{force[1]:.3f} N "
                         f"rms (N/E at hover thrust; R^2 {r2[0]:.2f}/{r2[1]:.2f})")
    return "vehicle: " + "; ".join(parts) if parts else None


def _error(command: str, exc: Exception) -> int:
    print(f"{command}: {exc}", file=sys.stderr)
    return EXIT_BAD_INPUT


def report_command(run_dir: str | os.PathLike, console: Console | None = None) -> int:
    """``gcs report RUN_DIR``: redraw plots/*.png from the run's files and print the summary.

    Returns 0, or 2 with a message naming the file when one is missing or corrupt.
    """
    console = console if console is not None else Console()
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        return _error("gcs report", RunFileError(f"{run_dir}: no such run directory"))
    notes: list[str] = []
    if not (run_dir / REPORT_FILE).exists():
        from groundstation.app.sweep import EXPERIMENT_FILE, SWEEP_FILE
        for holder, what in ((EXPERIMENT_FILE, "an experiment's"), (SWEEP_FILE, "a sweep's")):
            if (run_dir / holder).is_file():
                flights = sorted(run_dir.rglob(REPORT_FILE))
                hint = f", e.g. gcs report {flights[0].parent}" if flights else ""
                return _error("gcs report", RunFileError(
                    f"{run_dir}: {what} directory ({holder}), not a flight's: give one of its flights' run "
                    f"directories{hint}"))
    try:
        report = read_report(run_dir / REPORT_FILE)  # a broken report fails before a second of drawing
        if never_flown(run_dir, report):
            written = []
            notes.append(f"{run_dir / plots.FLIGHT_FILE}: none, the flight never started: no plots drawn")
        else:
            written = plots.write_plots(run_dir, notes)
        print_summary(run_dir, console)
    except RunFileError as exc:
        return _error("gcs report", exc)
    except AtomicWriteError as exc:  # a picture that cannot be written: the message names it
        return _error("gcs report", RunFileError(str(exc)))
    except OSError as exc:  # e.g. a read-only run directory: the plots cannot be written
        return _error("gcs report", RunFileError(f"{exc.filename or run_dir}: {exc.strerror or exc}"))
    for note in notes:
        console.print(f"note: {note}", style="yellow", highlight=False, markup=False, soft_wrap=True)
    console.print(f"plots rebuilt: {', '.join(p.name for p in written)} in {run_dir / plots.PLOTS_DIR}" if written
                  else "plots rebuilt: none", highlight=False, markup=False, soft_wrap=True)
    return EXIT_OK


TORQUE_SHOWN_SCALE = 1000.0
"""``gcs map show`` prints torques in mN m: the recorded disturbance torques of a 154 g vehicle are
a few mN m, which three decimals of N m show as 0.000."""


def _range_rows(table: Table, label: str, a: np.ndarray, axes: tuple[str, str, str], unit: str,
                scale: float = 1.0) -> None:
    """Min, max and mean of each column of ``a`` and of its norm, times ``scale``, in ``unit``."""
    a = np.asarray(a, dtype=float) * scale
    for i, axis in enumerate(axes):
        col = a[:, i]
        table.add_row(f"{label} {axis}", f"{np.nanmin(col):+.3f}", f"{np.nanmax(col):+.3f}",
                      f"{np.nanmean(col):+.3f}", unit)
    n = np.linalg.norm(a, axis=1)
    table.add_row(f"|{label}|", f"{np.nanmin(n):.3f}", f"{np.nanmax(n):.3f}", f"{np.nanmean(n):.3f}", unit)


def map_show_command(path: str | os.PathLike, console: Console | None = None) -> int:
    """``gcs map show MAP.npz``: print what a map holds (samples, time span, extent, force and
    torque ranges, meta) and draw it to ``MAP.png`` beside the map.

    Returns 0, or 2 with a message naming the file when it is missing or corrupt.
    """
    console = console if console is not None else Console()
    path = Path(path)
    try:
        dmap = plots.read_map(path)
    except RunFileError as exc:
        return _error("gcs map show", exc)
    console.print(f"map {path}: {len(dmap)} samples", style="bold", highlight=False, markup=False, soft_wrap=True)
    if dmap.t_s is not None and len(dmap):
        console.print(f"time {dmap.t_s.min():.2f} .. {dmap.t_s.max():.2f} s "
                      f"({dmap.t_s.max() - dmap.t_s.min():.2f} s recorded)", highlight=False)
    if len(dmap):
        table = Table(box=box.SIMPLE_HEAVY)
        table.add_column("")
        table.add_column("min", justify="right")
        table.add_column("max", justify="right")
        table.add_column("mean", justify="right")
        table.add_column("unit")
        for i, axis in enumerate(("N", "E", "D")):
            col = dmap.pos_ned_m[:, i]
            table.add_row(f"position {axis}", f"{col.min():+.3f}", f"{col.max():+.3f}", f"{col.mean():+.3f}", "m")
        _range_rows(table, "force", dmap.force_ned_n, ("N", "E", "D"), "N")
        if dmap.force_std_ned_n is not None:
            _range_rows(table, "spread over trips", dmap.force_std_ned_n, ("N", "E", "D"), "N")
        if dmap.trips is not None:
            table.add_row("trips", f"{dmap.trips.min():.0f}", f"{dmap.trips.max():.0f}", f"{dmap.trips.mean():.1f}", "")
        if dmap.torque_frd_nm is not None:
            _range_rows(table, "torque", dmap.torque_frd_nm, ("x", "y", "z"), "mN m", TORQUE_SHOWN_SCALE)
        console.print(table)
    lr = dmap.learning
    if lr is not None and len(lr):
        _, f = lr.correction(TICK_S)
        steps = int(lr.steps.max()) if len(lr) else 0
        console.print(f"learnt return: {len(lr)} samples over {lr.t_s[-1] - lr.t_s[0]:.2f} s, measured on "
                      f"{counted(lr.trips.min(), 'trip', lr.trips.max())} without it (repeating share "
                      + "/".join(f"{w:.2f}" for w in lr.weights()) + f" N/E/D), {counted(steps, 'learning step')}"
                      f"; the next trip on this route is fed up to "
                      f"{float(np.max(np.linalg.norm(f, axis=1))) if len(f) else 0.0:.3f} N",
                      highlight=False, markup=False, soft_wrap=True)
    if dmap.meta:
        console.print("meta: " + ", ".join(f"{k}={v}" for k, v in dmap.meta.items()), highlight=False,
                      markup=False, soft_wrap=True)
    png = path.with_suffix(".png")
    try:
        plots.plot_map(dmap, png)
    except AtomicWriteError as exc:  # names the picture and the problem
        return _error("gcs map show", RunFileError(f"{exc.path}: cannot write the picture ({exc.problem})"))
    except OSError as exc:
        return _error("gcs map show", RunFileError(f"{png}: cannot write the picture ({exc.strerror or exc})"))
    console.print(f"drawn to {png}", highlight=False, markup=False, soft_wrap=True)
    return EXIT_OK
