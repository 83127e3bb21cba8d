"""Pictures of a sweep: ``plots/reduction_vs_<parameter>.png`` for each parameter that takes more than one value (matplotlib, Agg).

Left, the reduction of the return RMSE of ``map`` against ``baseline``; right, that of its
wind-induced part, both in percent against the parameter. Each line holds the other parameters
at one combination of their values (at most ``MAX_LINES``; with more, one line of the mean over
them with the range shaded).
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure

from groundstation.app.experiment_plots import _save

PLOTS_DIR = "plots"
MAX_LINES = 8
"""Most lines on one panel before the other parameters are averaged instead."""
PANELS = (("reduction_pct", "return RMSE, map against baseline"),
          ("wind_reduction_pct", "wind-induced return RMSE, map against baseline"))


def _num(x) -> float:
    return np.nan if x is None else float(x)


def plot_reduction_vs(sweep, rows: Sequence[Mapping], key: str, path: Path) -> Path:
    """Reduction against ``key`` (module docstring)."""
    others = [k for k in sweep.keys if k != key]
    groups: dict[tuple, list[Mapping]] = {}
    for row in rows:
        groups.setdefault(tuple(row[k] for k in others), []).append(row)
    fig = Figure(figsize=(11.0, 4.2))
    for j, (figure, title) in enumerate(PANELS):
        ax = fig.add_subplot(1, 2, j + 1)
        if len(groups) <= MAX_LINES:
            for combo, rs in groups.items():
                rs = sorted(rs, key=lambda r: r[key])
                label = ", ".join(f"{k} {v:g}" for k, v in zip(others, combo)) or None
                ax.plot([r[key] for r in rs], [_num(r.get(figure)) for r in rs], "o-", label=label)
            if others:
                ax.legend(fontsize=7)
        else:
            xs = sorted({r[key] for r in rows})
            vals = [[_num(r.get(figure)) for r in rows if r[key] == x] for x in xs]
            mean = [np.nanmean(v) if np.isfinite(v).any() else np.nan for v in map(np.asarray, vals)]
            lo = [np.nanmin(v) if np.isfinite(v).any() else np.nan for v in map(np.asarray, vals)]
            hi = [np.nanmax(v) if np.isfinite(v).any() else np.nan for v in map(np.asarray, vals)]
            ax.plot(xs, mean, "o-", label=f"mean over {len(groups)} combinations of {', '.join(others)}")
            ax.fill_between(xs, lo, hi, alpha=0.2, label="range")
            ax.legend(fontsize=7)
        ax.axhline(0.0, color="black", linewidth=0.6)
        ax.set_xlabel(key)
        ax.set_ylabel("reduction, %")
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3)
    fig.suptitle(f"sweep {sweep.name}: {sweep.mission.name}, {sweep.repeats} seed(s) per point", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def write_plots(sweep, rows: Sequence[Mapping], out_dir: Path) -> list[Path]:
    """One picture per swept parameter with more than one value; returns the files."""
    return [plot_reduction_vs(sweep, rows, key, Path(out_dir) / PLOTS_DIR / f"reduction_vs_{key}.png")
            for key, values in sweep.grid if len(values) > 1 and rows]
