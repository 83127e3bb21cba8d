"""Pictures of a run: ``plots/error.png``, ``plots/force.png``, ``plots/topview.png`` (matplotlib, Agg).

Everything is drawn from the run directory's files (``flight.csv`` and, when present,
``map.npz``), so ``gcs report RUN_DIR`` can rebuild the pictures of any past run. Figures are
made with ``matplotlib.figure.Figure`` directly (no pyplot, no global state, no display) and
saved as PNG through the Agg renderer.

What cannot be drawn is skipped and said: no ``fd_true`` in the log (a real vehicle), no
``map.npz`` (a flight aborted before it recorded), nothing fed forward (return modes other than
``map``). Each such note is drawn in the figure and appended to ``notes`` for the caller to print.
"""

from __future__ import annotations

import json
import math
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

from typing import TYPE_CHECKING

import numpy as np

from groundstation.app.atomic import write_atomic
from groundstation.app.mapfile import MapFileError, load_map
from groundstation.app.runlog import LEGS, FlightTable, RunFileError, leg_metrics, read_flight_csv
from groundstation.app.wording import counted
from groundstation.method.control import TICK_S

if TYPE_CHECKING:
    from matplotlib.figure import Figure

PLOTS_DIR = "plots"
MAP_FILE = "map.npz"
FLIGHT_FILE = "flight.csv"

DPI = 110
"""Pixels per inch of the PNGs."""

FORCE_AXIS_MIN_PAD_N = 0.01
"""Smallest margin (N) above and below the airborne forces on force.png's axes."""

MAX_ARROWS = 40
"""Most force arrows per series on a top view (evenly spaced samples); more only hide each other."""

ARROW_SPAN_FRACTION = 0.15
"""The largest force arrow is this fraction of the drawn route's extent (arrow lengths are N -> m)."""

PHASE_COLOURS = {
    "takeoff": "#f0f0f0",
    "outbound": "#dbe9f6",  # light blue
    "hold": "#e4e4e4",
    "return": "#fff0a8",  # yellow, as the return is shaded in the paper's Fig. 8
    "land": "#f0f0f0",
}
AXIS_NAMES = ("N", "E", "D")

@dataclass(frozen=True)
class MapData:
    """A disturbance map as arrays: (n, 3) NED positions (m) and forces (N), FRD torques (N m),
    NED velocities (m/s), times (s), and the ``meta`` dictionary."""

    path: Path
    pos_ned_m: np.ndarray
    force_ned_n: np.ndarray
    torque_frd_nm: np.ndarray | None
    vel_ned_m_s: np.ndarray | None
    t_s: np.ndarray | None
    meta: dict = field(default_factory=dict)
    trips: np.ndarray | None = None  # per sample, a map merged over trips (method.trips)
    force_std_ned_n: np.ndarray | None = None  # the force's spread over those trips, N
    learning: object | None = None  # the learnt return (method.learning.ReturnLearning), if any

    def __len__(self) -> int:
        return len(self.pos_ned_m)


def read_map(path: str | os.PathLike) -> MapData:
    """Read a map.npz through :func:`mapfile.load_map` (which checks arrays, shapes, lengths,
    finiteness and meta); raises RunFileError naming the file and what is wrong with it."""
    path = Path(path)
    if path.is_file() and not zipfile.is_zipfile(path):
        raise RunFileError(f"{path}: not a .npz map (not a zip archive; truncated or another kind of file)")
    try:
        dmap = load_map(path)
    except MapFileError as exc:
        raise RunFileError(str(exc)) from None
    extra = dmap.extra
    return MapData(path, np.array(dmap.pos_ned_m, dtype=float), np.array(dmap.force_ned_n, dtype=float),
                   np.array(dmap.torque_frd_nm, dtype=float), np.array(dmap.vel_ned_m_s, dtype=float),
                   np.array(dmap.t_s, dtype=float), dict(dmap.meta), extra.get("trips"), extra.get("force_std_ned_n"),
                   dmap.learning)


def phase_segments(table: FlightTable, period_s: float = TICK_S) -> list[tuple[str, float, float]]:
    """Contiguous runs of one phase as (phase, start_s, end_s); a run ends where the next begins
    (the last one a control period after its last tick)."""
    t = table.columns["t_s"]
    phases = table.phase
    out: list[tuple[str, float, float]] = []
    start = 0
    for i in range(1, len(phases) + 1):
        if i == len(phases) or phases[i] != phases[start]:
            end_s = float(t[i]) if i < len(phases) else float(t[i - 1]) + period_s
            out.append((str(phases[start]), float(t[start]), end_s))
            start = i
    return out


def _shade(ax, segments, label: bool) -> None:
    for phase, start_s, end_s in segments:
        colour = PHASE_COLOURS.get(phase)
        if colour is not None:
            ax.axvspan(start_s, end_s, color=colour, zorder=0, lw=0)
        if label and phase in LEGS + ("hold",):
            ax.text(0.5 * (start_s + end_s), 1.02, phase, transform=ax.get_xaxis_transform(),
                    ha="center", va="bottom", fontsize=8, color="0.3")


def _note(ax, text: str) -> None:
    ax.text(0.01, 0.97, text, transform=ax.transAxes, ha="left", va="top", fontsize=8, color="0.35",
            bbox=dict(facecolor="white", edgecolor="0.8", alpha=0.9))


def _new_figure(**kwargs) -> "Figure":
    """A matplotlib Figure. matplotlib is imported here, not with the module: ``gcs fly`` prints its
    summary through this module (phase segments, the map reader) and must not pay matplotlib's
    0.9 s import when it draws nothing, as after a lost link."""
    from matplotlib.figure import Figure
    return Figure(**kwargs)


def _save(fig: Figure, path: Path) -> Path:
    """Write the PNG atomically (``atomic.write_atomic``), so a reader never sees half a picture."""
    write_atomic(path, lambda f: fig.savefig(f, format="png", dpi=DPI))
    return path


def _finite_rows(a: np.ndarray) -> np.ndarray:
    return np.all(np.isfinite(a), axis=1)


def plot_error(table: FlightTable, path: Path, title: str = "") -> Path:
    """Position error p - p_ref per NED axis and its norm against vehicle time, legs shaded."""
    t = table.columns["t_s"]
    err = table.vec("pos", "m") - table.vec("ref", "m")
    norm = np.linalg.norm(err, axis=1)
    segments = phase_segments(table)
    legs = leg_metrics(table, {})
    fig = _new_figure(figsize=(9.0, 7.5), layout="constrained")
    axes = fig.subplots(4, 1, sharex=True)
    for i, ax in enumerate(axes[:3]):
        _shade(ax, segments, label=(i == 0))
        ax.plot(t, err[:, i], color="C0", lw=1.0)
        ax.axhline(0.0, color="0.5", lw=0.6)
        ax.set_ylabel(f"e_{AXIS_NAMES[i]} (m)")
        ax.grid(True, lw=0.3)
    ax = axes[3]
    _shade(ax, segments, label=False)
    ax.plot(t, norm, color="k", lw=1.0, label="|p − p_ref|")
    for leg, colour in zip(LEGS, ("C0", "C3")):
        if leg in legs:
            m = legs[leg]
            start = min(s for p, s, _ in segments if p == leg)
            end = max(e for p, _, e in segments if p == leg)
            ax.hlines(m.rmse_m, start, end, colors=colour, linestyles="--", lw=1.2,
                      label=f"{leg} RMSE {m.rmse_m:.3f} m (max {m.max_error_m:.3f} m)")
    ax.set_ylabel("|e| (m)")
    ax.set_xlabel("vehicle time (s)")
    ax.set_ylim(bottom=0.0)
    ax.grid(True, lw=0.3)
    ax.legend(loc="upper left", fontsize=8)
    fig.suptitle(f"position error{': ' + title if title else ''}  (p − p_ref, NED)")
    return _save(fig, path)


def plot_force(table: FlightTable, path: Path, notes: list[str], title: str = "") -> Path:
    """Disturbance force per NED axis against time: live estimate, recorded (fed forward), true."""
    t = table.columns["t_s"]
    est = table.vec("fd_est", "n")
    ff = table.vec("fd_ff", "n")
    true = table.vec("fd_true", "n")
    have_true = bool(_finite_rows(true).any())
    ff_rows = _finite_rows(ff) & np.any(ff != 0.0, axis=1)
    have_ff = bool(ff_rows.any())
    segments = phase_segments(table)
    fig = _new_figure(figsize=(9.0, 6.5), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    missing = []
    if not have_true:
        missing.append("no fd_true in flight.csv: true force not drawn")
    if not have_ff:
        missing.append("nothing fed forward in this flight: recorded force not drawn")
    airborne = np.isin(table.phase, LEGS + ("hold",))
    clipped = False
    for i, ax in enumerate(axes):
        _shade(ax, segments, label=(i == 0))
        ax.plot(t, est[:, i], color="C0", lw=1.0, label="estimate (live, eq. 7)")
        if have_ff:
            ax.plot(t, np.where(ff_rows, ff[:, i], np.nan), color="C1", lw=1.2, label="recorded, fed forward")
        if have_true:
            ax.plot(t, true[:, i], color="k", lw=0.8, ls="--", label="true (simulator)")
        ax.axhline(0.0, color="0.5", lw=0.6)
        ax.set_ylabel(f"f_d,{AXIS_NAMES[i]} (N)")
        ax.grid(True, lw=0.3)
        clipped |= _limit_to_airborne(ax, [est[:, i], ff[:, i], true[:, i]], airborne)
    if clipped:
        missing.append("ground contact at takeoff and landing runs off the axes (scaled to the flight)")
    axes[0].legend(loc="upper right", fontsize=8)
    if missing:
        _note(axes[-1], "\n".join(missing))
        notes.extend(f"force.png: {m}" for m in missing)
    axes[-1].set_xlabel("vehicle time (s)")
    fig.suptitle(f"disturbance force{': ' + title if title else ''}  (NED)")
    return _save(fig, path)


def _limit_to_airborne(ax, series: list[np.ndarray], airborne: np.ndarray) -> bool:
    """Scale the y axis to the airborne rows (legs and hold), so the ground-contact forces of
    takeoff and landing do not flatten the flight's; True when some values fall outside."""
    if not airborne.any():
        return False
    inside = np.concatenate([a[airborne] for a in series])
    everything = np.concatenate(series)
    inside = inside[np.isfinite(inside)]
    everything = everything[np.isfinite(everything)]
    if not inside.size:
        return False
    lo, hi = float(min(inside.min(), 0.0)), float(max(inside.max(), 0.0))
    pad = max(0.1 * (hi - lo), FORCE_AXIS_MIN_PAD_N)
    lo, hi = lo - pad, hi + pad
    if everything.min() >= lo and everything.max() <= hi:
        return False
    ax.set_ylim(lo, hi)
    return True


def _pick(n: int, most: int = MAX_ARROWS) -> np.ndarray:
    if n <= most:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, most).round().astype(int))


def _pick_along(pos: np.ndarray, force: np.ndarray, most: int = MAX_ARROWS) -> np.ndarray:
    """Up to ``most`` sample indices, spaced evenly in a measure that is half distance along the
    path and half horizontal force times distance (each normalised by its total): arrows follow
    the route, and crowd where the force is strong, so a narrow jet gets more than the few
    arrows an even spacing would give it. (Force magnitude, not its change: a noisy estimate
    changes everywhere.)"""
    n = len(pos)
    if n <= most:
        return np.arange(n)
    ds = np.linalg.norm(np.diff(pos[:, :2], axis=0), axis=1)
    fh = np.linalg.norm(force[:, :2], axis=1)
    fds = 0.5 * (fh[1:] + fh[:-1]) * ds
    measure = np.zeros(n)
    if ds.sum() > 0:
        measure[1:] += np.cumsum(ds) / ds.sum()
    if fds.sum() > 0:
        measure[1:] += np.cumsum(fds) / fds.sum()
    if measure[-1] <= 0:
        return _pick(n, most)
    targets = np.linspace(0.0, measure[-1], most)
    return np.unique(np.clip(np.searchsorted(measure, targets), 0, n - 1))


def _arrow_scale(extent_m: float, max_force_n: float) -> float:
    """quiver ``scale`` (N per metre of arrow) so the largest force spans ARROW_SPAN_FRACTION."""
    if max_force_n <= 0 or not math.isfinite(max_force_n):
        return 1.0
    return max_force_n / (ARROW_SPAN_FRACTION * max(extent_m, 0.1))


def _nice(x: float) -> float:
    if x <= 0 or not math.isfinite(x):
        return 1.0
    exp = math.floor(math.log10(x))
    for m in (1.0, 2.0, 5.0, 10.0):
        if m * 10 ** exp >= x * 0.999:
            return m * 10 ** exp
    return 10 ** (exp + 1)


def plot_topview(table: FlightTable, dmap: MapData | None, path: Path, notes: list[str], title: str = "") -> Path:
    """Top view (east right, north up) of reference and flown path, the recorded force as arrows
    from the map, and the true force beside them when the log has it."""
    pos = table.vec("pos", "m")
    ref = table.vec("ref", "m")
    true = table.vec("fd_true", "n")
    pts = [pos[_finite_rows(pos)][:, :2], ref[_finite_rows(ref)][:, :2]]
    if dmap is not None and len(dmap):
        pts.append(dmap.pos_ned_m[:, :2])
    allpts = np.vstack(pts)
    span_ne_m = np.ptp(allpts, axis=0) if len(allpts) else np.ones(2)
    extent_m = float(max(span_ne_m.max(), 0.1))
    # An elongated route gets a wide, low figure rather than a square one with empty margins.
    height_in = float(np.clip(9.0 * (span_ne_m[0] + 0.3 * extent_m) / (span_ne_m[1] + 0.3 * extent_m) + 1.5, 4.0, 9.0))
    fig = _new_figure(figsize=(9.0, height_in), layout="constrained")
    ax = fig.subplots()
    ax.plot(ref[:, 1], ref[:, 0], color="0.4", ls="--", lw=1.0, label="reference")
    phases = table.phase
    for leg, colour in (("outbound", "C0"), ("return", "C3")):
        mask = phases == leg
        if mask.any():
            ax.plot(np.where(mask, pos[:, 1], np.nan), np.where(mask, pos[:, 0], np.nan), color=colour, lw=1.2,
                    label=f"flown, {leg}")
    other = ~np.isin(phases, LEGS)
    if other.any():
        ax.plot(np.where(other, pos[:, 1], np.nan), np.where(other, pos[:, 0], np.nan), color="0.7", lw=0.8,
                label="flown, takeoff/hold/land")

    series = []
    missing = []
    if dmap is not None and len(dmap):
        idx = _pick_along(dmap.pos_ned_m, dmap.force_ned_n)
        series.append(("recorded (map.npz)", dmap.pos_ned_m[idx], dmap.force_ned_n[idx], "C2", 0.005))
    elif dmap is not None:
        missing.append("map.npz holds no samples: recorded force not drawn")
    else:
        missing.append("no map.npz: recorded force not drawn")
    true_rows = _finite_rows(true) & np.isin(phases, LEGS)
    if true_rows.any():
        leg = "return" if (true_rows & (phases == "return")).any() else "outbound"
        rows = np.flatnonzero(true_rows & (phases == leg))
        idx = rows[_pick_along(pos[rows], true[rows])]
        series.append((f"true ({leg} leg, simulator)", pos[idx], true[idx], "k", 0.0025))
    elif _finite_rows(true).any():  # e.g. aborted during the take-off: the column is there, no leg is
        missing.append("no outbound or return leg flown: true force not drawn")
    else:
        missing.append("no fd_true in flight.csv: true force not drawn")
    if series:
        max_f = max(float(np.linalg.norm(f[:, :2], axis=1).max(initial=0.0)) for _, _, f, _, _ in series)
        scale = _arrow_scale(extent_m, max_f)
        for label, p, f, colour, width in series:
            # Arrows under 1 % of the largest would draw as dots along the path: leave them out.
            keep = np.linalg.norm(f[:, :2], axis=1) >= 0.01 * max_f
            p, f = p[keep], f[keep]
            q = ax.quiver(p[:, 1], p[:, 0], f[:, 1], f[:, 0], color=colour, angles="xy", scale_units="xy",
                          scale=scale, width=width, label=label, zorder=3)
        key_n = _nice(max_f / 2) if max_f > 0 else 0.1
        ax.quiverkey(q, 0.86, 0.06, key_n, f"{key_n:g} N", labelpos="E", coordinates="axes",
                     fontproperties={"size": 8})
    if missing:
        _note(ax, "\n".join(missing))
        notes.extend(f"topview.png: {m}" for m in missing)
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, lw=0.3)
    ax.legend(loc="lower left", fontsize=8)
    ax.set_title(f"top view{': ' + title if title else ''}  (horizontal disturbance force as arrows)", fontsize=10)
    return _save(fig, path)


def plot_map(dmap: MapData, path: Path) -> Path:
    """What a map holds: its samples in top view with force arrows, force against sample time, and
    a learnt return's force against return time when it holds one (method.learning)."""
    lr = dmap.learning if dmap.learning is not None and len(dmap.learning) else None
    fig = _new_figure(figsize=(15.0 if lr is not None else 10.0, 5.0), layout="constrained")
    if lr is not None:
        ax_top, ax_f, ax_l = fig.subplots(1, 3, width_ratios=(1.1, 1.0, 1.0))
        _plot_learnt_return(ax_l, lr)
    else:
        ax_top, ax_f = fig.subplots(1, 2, width_ratios=(1.1, 1.0))
    p, f = dmap.pos_ned_m, dmap.force_ned_n
    if len(dmap):
        fh = np.linalg.norm(f[:, :2], axis=1)
        ax_top.plot(p[:, 1], p[:, 0], color="0.6", lw=0.8, label="samples")
        idx = _pick_along(p, f, 2 * MAX_ARROWS)
        extent_m = float(np.ptp(p[:, :2], axis=0).max())
        scale = _arrow_scale(extent_m, float(fh.max(initial=0.0)))
        q = ax_top.quiver(p[idx, 1], p[idx, 0], f[idx, 1], f[idx, 0], fh[idx], cmap="viridis", angles="xy",
                          scale_units="xy", scale=scale, width=0.004)
        # below the top view: at its right, the label ran into the force panel's axis label
        fig.colorbar(q, ax=ax_top, location="bottom", label="horizontal |f_d| (N)", shrink=0.8, aspect=40)
        t = dmap.t_s if dmap.t_s is not None else np.arange(len(dmap), dtype=float)
        for i, name in enumerate(AXIS_NAMES):
            line, = ax_f.plot(t, f[:, i], lw=1.0, label=f"f_d,{name}")
            if dmap.force_std_ned_n is not None:  # the spread over trips, +- one standard deviation
                sd = dmap.force_std_ned_n[:, i]
                ax_f.fill_between(t, f[:, i] - sd, f[:, i] + sd, color=line.get_color(), alpha=0.25, lw=0,
                                  label="± spread over trips" if i == 0 else None)
        # dashed and beneath: where one component carries the force, |f_d| lies on top of it
        ax_f.plot(t, np.linalg.norm(f, axis=1), color="k", lw=0.8, ls="--", zorder=1, label="|f_d|")
        ax_f.legend(fontsize=8)
    else:
        _note(ax_top, "the map holds no samples")
    ax_top.set_xlabel("east (m)")
    ax_top.set_ylabel("north (m)")
    ax_top.set_aspect("equal", adjustable="datalim")
    ax_top.grid(True, lw=0.3)
    ax_f.set_xlabel("sample time (s)" if dmap.t_s is not None else "sample")
    ax_f.set_ylabel("recorded force (N, NED)")
    ax_f.grid(True, lw=0.3)
    trips = "" if dmap.trips is None or not len(dmap) else (
        f", {counted(dmap.trips.min(), 'trip', dmap.trips.max())} per sample (mean {dmap.trips.mean():.1f})")
    fig.suptitle(f"disturbance map {dmap.path.name}: {len(dmap)} samples{trips}")
    return _save(fig, path)


def _plot_learnt_return(ax, lr) -> None:
    """A learnt return: the force the next trip feeds (solid, ramps included) and the needed
    force's mean over the trips that measured it (dotted), per axis, against return time."""
    t, fed = lr.correction(TICK_S)
    for i, name in enumerate(AXIS_NAMES):
        line, = ax.plot(t, fed[:, i], lw=1.0, label=f"fed next trip, {name}")
        ax.plot(lr.t_s, lr.mean_ned_n[:, i], lw=0.8, ls=":", color=line.get_color(),
                label="needed, mean over trips" if i == 0 else None)
    w = "/".join(f"{x:.2f}" for x in lr.weights())
    ax.set_title(f"learnt return: {counted(lr.trips.max(), 'trip')} measured, {counted(lr.steps.max(), 'step')}, share {w}",
                 fontsize=9)
    ax.set_xlabel("return time (s)")
    ax.set_ylabel("learnt force (N, NED)")
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=8)


FIGURES = ("error", "force", "topview")
"""The figures of a run, each ``plots/<name>.png``."""


def write_plots(run_dir: str | os.PathLike, notes: list[str] | None = None,
                figures: tuple[str, ...] = FIGURES) -> list[Path]:
    """Draw ``plots/error.png``, ``plots/force.png`` and ``plots/topview.png`` of a run directory
    (those of ``figures``, in that order; ``plot_workers`` shares them out).

    Reads ``flight.csv`` (required; RunFileError if missing or corrupt) and ``map.npz`` (optional;
    RunFileError if present but corrupt). Returns the paths written; what was skipped is appended
    to ``notes`` (when given) as one line each.
    """
    unknown = [f for f in figures if f not in FIGURES]
    if unknown:
        raise ValueError(f"write_plots: unknown figure {unknown[0]!r} (figures: {', '.join(FIGURES)})")
    run_dir = Path(run_dir)
    notes = notes if notes is not None else []
    if not run_dir.is_dir():
        raise RunFileError(f"{run_dir}: no such run directory")
    table = read_flight_csv(run_dir / FLIGHT_FILE)
    if len(table) == 0:
        notes.append(f"{run_dir / FLIGHT_FILE}: no rows yet, no plots drawn")
        return []
    map_path = run_dir / MAP_FILE
    dmap = read_map(map_path) if map_path.exists() and "topview" in figures else None
    out_dir = run_dir / PLOTS_DIR
    out_dir.mkdir(exist_ok=True)
    title = _run_title(run_dir)
    draw = {"error": lambda: plot_error(table, out_dir / "error.png", title),
            "force": lambda: plot_force(table, out_dir / "force.png", notes, title),
            "topview": lambda: plot_topview(table, dmap, out_dir / "topview.png", notes, title)}
    return [draw[name]() for name in FIGURES if name in figures]


def _run_title(run_dir: Path) -> str:
    """'mission, return mode X' from report.json when it is there and readable, else the folder name."""
    try:
        with open(run_dir / "report.json") as fh:
            report = json.load(fh)
        return f"{report.get('mission', run_dir.name)}, return mode {report.get('return_mode', '?')}"
    except (OSError, ValueError, AttributeError):
        return run_dir.name
