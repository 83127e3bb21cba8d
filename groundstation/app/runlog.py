"""The run directory's flight log and report: ``flight.csv`` rows, leg metrics, ``report.json``.

Column names and the report's shape are fixed by DESIGN ("What a flight writes"). The leg RMSE
is the root mean square of the 3-D position error |p - p_ref| over the ticks whose ``phase`` is
that leg; only ``outbound`` and ``return`` count as legs.
"""

from __future__ import annotations

import csv
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np

from groundstation.app.atomic import AtomicStream
from groundstation.method.control import TICK_S

LEGS = ("outbound", "return")

FLIGHT_CSV_COLUMNS = (
    "t_s", "phase",
    "ref_n_m", "ref_e_m", "ref_d_m",
    "pos_n_m", "pos_e_m", "pos_d_m",
    "vel_n_m_s", "vel_e_m_s", "vel_d_m_s",
    "q_w", "q_x", "q_y", "q_z",
    "thrust_cmd_n",
    "fd_est_n_n", "fd_est_e_n", "fd_est_d_n",
    "fd_ff_n_n", "fd_ff_e_n", "fd_ff_d_n",
    "tau_est_x_nm", "tau_est_y_nm", "tau_est_z_nm",
    "fd_true_n_n", "fd_true_e_n", "fd_true_d_n",
)
"""flight.csv header, in order (DESIGN)."""

NUMERIC_COLUMNS = tuple(c for c in FLIGHT_CSV_COLUMNS if c != "phase")


class RunFileError(Exception):
    """A run-directory file is missing or malformed; the message names the file and the problem."""


@dataclass(frozen=True)
class FlightRow:
    """One control tick as written to flight.csv. Vectors are NED (forces N, positions m),
    torque FRD (N m); ``fd_true_ned_n`` is None when the vehicle does not send TRUE_FD."""

    t_s: float
    phase: str
    ref_ned_m: Sequence[float]
    pos_ned_m: Sequence[float]
    vel_ned_m_s: Sequence[float]
    q_wxyz: Sequence[float]
    thrust_cmd_n: float
    fd_est_ned_n: Sequence[float]
    fd_ff_ned_n: Sequence[float]
    tau_est_frd_nm: Sequence[float]
    fd_true_ned_n: Sequence[float] | None

    def values(self) -> list[str]:
        def f(x: float) -> str:
            return repr(float(x))

        out = [f(self.t_s), self.phase]
        for vec in (self.ref_ned_m, self.pos_ned_m, self.vel_ned_m_s, self.q_wxyz):
            out.extend(f(v) for v in vec)
        out.append(f(self.thrust_cmd_n))
        for vec in (self.fd_est_ned_n, self.fd_ff_ned_n, self.tau_est_frd_nm):
            out.extend(f(v) for v in vec)
        if self.fd_true_ned_n is None:
            out.extend(("", "", ""))
        else:
            out.extend(f(v) for v in self.fd_true_ned_n)
        return out


class FlightCsvWriter:
    """Appends rows to flight.csv and flushes them at least every ``flush_every_s`` of vehicle
    time; the file appears under its name, complete, at :meth:`close`.

    The rows go to a temporary file in the run directory (``atomic.AtomicStream``): a crash leaves
    ``.flight.csv.<random>.tmp`` holding every row flushed so far (the last perhaps cut short,
    :func:`read_flight_csv` stops at it), never a partial flight.csv. :meth:`close` fsyncs the
    file, renames it and fsyncs the directory, so a finished log and its name survive a power loss.
    """

    def __init__(self, path: str | os.PathLike, flush_every_s: float = 1.0):
        self.path = Path(path)
        self._stream = AtomicStream(self.path)
        self._writer = csv.writer(self._stream.file)
        self._writer.writerow(FLIGHT_CSV_COLUMNS)
        self._flush_every_s = flush_every_s
        self._last_flush_t_s = -math.inf
        self.rows_written = 0

    @property
    def partial_path(self) -> Path:
        """Where the rows are until :meth:`close`."""
        return Path(self._stream.tmp_path)

    def write(self, row: FlightRow) -> None:
        self._writer.writerow(row.values())
        self.rows_written += 1
        if row.t_s - self._last_flush_t_s >= self._flush_every_s:
            self._stream.flush()
            self._last_flush_t_s = row.t_s

    def close(self) -> None:
        """Flush and fsync the rows, rename them to flight.csv, fsync the directory (idempotent)."""
        self._stream.commit()

    def __enter__(self) -> "FlightCsvWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass(frozen=True)
class FlightTable:
    """flight.csv as arrays: ``columns[name]`` is a float array (NaN where empty), ``phase`` strings."""

    columns: Mapping[str, np.ndarray]
    phase: np.ndarray

    def __len__(self) -> int:
        return len(self.phase)

    def vec(self, prefix: str, suffix: str, axes: str = "ned") -> np.ndarray:
        """(n, 3) array of e.g. ``vec("pos", "m")`` -> pos_n_m, pos_e_m, pos_d_m."""
        return np.column_stack([self.columns[f"{prefix}_{a}_{suffix}"] for a in axes])

    def error_m(self) -> np.ndarray:
        """3-D position error |p - p_ref| per tick, metres."""
        return np.linalg.norm(self.vec("pos", "m") - self.vec("ref", "m"), axis=1)


_LAST_READ: tuple[tuple, "FlightTable"] | None = None
"""The last flight.csv read, under (path, inode, size, mtime): the end of a flight reads it for the report,
the plots and the experiment's figures, 0.1 s each for a 40 s flight."""


def read_flight_csv(path: str | os.PathLike) -> FlightTable:
    """Read flight.csv; raises RunFileError naming the file, line and column on bad content. The
    same unchanged file read again is not parsed again (the table is shared: treat it as read-only)."""
    global _LAST_READ
    path = Path(path)
    try:
        st = path.stat()
        key = (str(path.resolve()), st.st_ino, st.st_size, st.st_mtime_ns)
    except OSError:
        key = None
    if key is not None and _LAST_READ is not None and _LAST_READ[0] == key:
        return _LAST_READ[1]
    table = _parse_flight_csv(path)
    if key is not None:
        _LAST_READ = (key, table)
    return table


def _parse_flight_csv(path: Path) -> FlightTable:
    try:
        with open(path, newline="") as fh:
            reader = csv.reader(fh)
            header = next(reader, None)
            if header is None:
                raise RunFileError(f"{path}: empty file, expected the flight.csv header")
            missing = [c for c in FLIGHT_CSV_COLUMNS if c not in header]
            if missing:
                raise RunFileError(f"{path}: missing column(s) {', '.join(missing)}")
            index = {name: header.index(name) for name in FLIGHT_CSV_COLUMNS}
            data: dict[str, list[float]] = {c: [] for c in NUMERIC_COLUMNS}
            phases: list[str] = []
            for line_no, row in enumerate(reader, start=2):
                if not row:
                    continue
                if len(row) < len(header):
                    # A crash may cut the last line short: stop at it rather than reject the log.
                    break
                phases.append(row[index["phase"]])
                for c in NUMERIC_COLUMNS:
                    cell = row[index[c]]
                    try:
                        data[c].append(float(cell) if cell != "" else math.nan)
                    except ValueError:
                        raise RunFileError(f"{path}: line {line_no}, column {c}: not a number: {cell!r}") from None
    except FileNotFoundError:
        raise RunFileError(f"{path}: no such file") from None
    except (UnicodeDecodeError, csv.Error) as exc:
        raise RunFileError(f"{path}: not a flight.csv ({exc})") from None
    return FlightTable({c: np.asarray(v, dtype=float) for c, v in data.items()}, np.asarray(phases, dtype=object))


@dataclass(frozen=True)
class LegMetrics:
    """Tracking figures of one leg (DESIGN report.json ``legs.*``)."""

    rmse_m: float
    max_error_m: float
    speed_m_s: float
    duration_s: float
    samples: int

    def as_dict(self) -> dict:
        return {"rmse_m": self.rmse_m, "max_error_m": self.max_error_m, "speed_m_s": self.speed_m_s,
                "duration_s": self.duration_s, "samples": self.samples}


def rmse(errors_m: Iterable[float]) -> float:
    """Root mean square of the given errors (m); NaN for an empty leg."""
    e = np.asarray(list(errors_m) if not isinstance(errors_m, np.ndarray) else errors_m, dtype=float)
    return float(np.sqrt(np.mean(e * e))) if e.size else math.nan


def leg_metrics(table: FlightTable, speeds_m_s: Mapping[str, float], period_s: float = TICK_S) -> dict[str, LegMetrics]:
    """RMSE, maximum error, duration and sample count of each leg present in ``table``.

    ``duration_s`` counts ticks times the control period (a leg of n ticks lasts n periods).
    """
    err = table.error_m()
    out: dict[str, LegMetrics] = {}
    for leg in LEGS:
        mask = table.phase == leg
        n = int(mask.sum())
        if n == 0:
            continue
        e = err[mask]
        out[leg] = LegMetrics(rmse(e), float(e.max()), float(speeds_m_s.get(leg, math.nan)), n * period_s, n)
    return out


def leg_rows(table: FlightTable, leg: str) -> np.ndarray:
    """Indices of ``table``'s rows whose phase is ``leg``, in time order (empty if none)."""
    return np.nonzero(table.phase == leg)[0]


def twin_rmse_m(table: FlightTable, twin: FlightTable, leg: str) -> float:
    """RMSE over ``leg`` of ``|e_k - e_k^twin|`` (m), e = p - p_ref (3-D, NED): the error a flight
    has beyond its twin's (the same mission and seed flown elsewhere, e.g. in still air).

    The k-th tick of the leg in one table is paired with the k-th in the other; raises
    ValueError when the legs have different numbers of ticks. Whether the paired ticks are at
    the same times is the caller's check. NaN for a leg that neither flew.
    """
    i, j = leg_rows(table, leg), leg_rows(twin, leg)
    if len(i) != len(j):
        raise ValueError(f"twin_rmse_m: the {leg} leg has {len(i)} ticks in one table, {len(j)} in its twin")
    e = table.vec("pos", "m")[i] - table.vec("ref", "m")[i]
    e_twin = twin.vec("pos", "m")[j] - twin.vec("ref", "m")[j]
    return rmse(np.linalg.norm(e - e_twin, axis=1))


def build_report(mission: str, return_mode: str, legs: Mapping[str, LegMetrics], aborted: bool,
                 abort_reason: str | None, **extra) -> dict:
    """report.json content (DESIGN); ``extra`` keys are added after the fixed ones."""
    report = {"mission": mission, "return_mode": return_mode, "aborted": bool(aborted),
              "abort_reason": abort_reason, "legs": {k: v.as_dict() for k, v in legs.items()}}
    report.update(extra)
    return report


def read_report(path: str | os.PathLike) -> dict:
    """Read report.json; raises RunFileError naming the file on a missing or corrupt file."""
    path = Path(path)
    try:
        with open(path) as fh:
            data = json.load(fh)
    except FileNotFoundError:
        raise RunFileError(f"{path}: no such file") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise RunFileError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(data, dict) or "legs" not in data:
        raise RunFileError(f"{path}: not a windback report (no 'legs')")
    return data
