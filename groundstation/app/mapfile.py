"""map.npz: a :class:`~groundstation.method.dmap.DisturbanceMap` written to and read from disk.

The file is ``numpy``'s npz with the arrays ``t_s`` (n,), ``pos_ned_m``, ``vel_ned_m_s``,
``force_ned_n``, ``torque_frd_nm`` (n, 3) (DESIGN "What a flight writes";
``dmap.MAP_ARRAYS``), a merged map's per-sample ``trips`` and ``force_std_ned_n``
(``trips.TRIP_ARRAYS``), a learnt return's ``return_*`` arrays of their own length
(``learning.LEARNING_ARRAYS``) and ``meta``, a JSON object as a string. :func:`save_map` writes it
atomically (``atomic.write_atomic``); :func:`load_map` checks it and raises
:class:`MapFileError` naming the file and the problem. The map itself stays pure math: this
module goes through its public ``arrays()`` and ``from_arrays()`` only.
"""

from __future__ import annotations

import json
import os
import zipfile

import numpy as np

from groundstation.app.atomic import AtomicWriteError, write_atomic
from groundstation.method.dmap import MAP_ARRAYS, DisturbanceMap, check_arrays
from groundstation.method.learning import LEARNING_ARRAYS, ReturnLearning
from groundstation.method.trips import TRIP_ARRAYS

__all__ = ["MapFileError", "save_map", "load_map"]


class MapFileError(Exception):
    """A map file cannot be written or read; ``path`` and ``problem`` say which and why."""

    def __init__(self, path, problem: str):
        self.path = os.fspath(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


def save_map(path: str | os.PathLike, dmap: DisturbanceMap, meta: dict | None = None) -> None:
    """Write ``dmap`` atomically to ``path`` (npz; ``meta`` defaults to ``dmap.meta``).

    The file is written to a temporary file in the same directory, flushed and fsync'ed, then
    renamed over ``path`` and the directory fsync'ed (:func:`atomic.write_atomic`): a reader
    sees the old file or the new one, never a partial one, even if this process is killed.

    Raises
    ------
    MapFileError
        If ``meta`` is not JSON-serialisable or the file cannot be written.
    """
    path = os.fspath(path)
    meta = dmap.meta if meta is None else meta
    try:
        meta_json = json.dumps(meta, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise MapFileError(path, f"meta is not JSON-serialisable: {exc}") from exc
    arrays = dmap.arrays()
    for name, values in dmap.extra.items():
        arrays[name] = np.asarray(values, dtype=float)
    if dmap.learning is not None:
        arrays.update(dmap.learning.arrays())
    try:
        write_atomic(path, lambda f: np.savez(f, meta=np.array(meta_json), **arrays))
    except AtomicWriteError as exc:
        raise MapFileError(path, exc.problem) from exc


ZIP_MAGIC = b"PK\x03\x04"
"""The first bytes of a zip archive's local file header, which every npz starts with."""
NPY_MAGIC = b"\x93NUM"
"""The first bytes of a single-array .npy file."""


def load_map(path: str | os.PathLike) -> DisturbanceMap:
    """Read a map file written by :func:`save_map` (or any npz with the same arrays).

    Raises
    ------
    MapFileError
        No such file, not an npz archive, a missing array, a wrong shape, arrays of
        different lengths, non-finite values, or a ``meta`` that is not a JSON object.
    """
    path = os.fspath(path)
    if os.path.isdir(path):
        raise MapFileError(path, "is a directory, expected a map file (a run's map.npz)")
    if not os.path.isfile(path):
        raise MapFileError(path, "no such file")
    try:
        with open(path, "rb") as f:
            head = f.read(len(ZIP_MAGIC))
    except OSError as exc:
        raise MapFileError(path, f"cannot read: {exc.strerror or exc}") from exc
    if head == NPY_MAGIC:
        raise MapFileError(path, "not an npz archive (a single .npy array)")
    if head != ZIP_MAGIC:
        # numpy would try the bytes as a pickle and say so, which misleads about a YAML or a log
        raise MapFileError(path, "not an npz archive (no zip header: a map is a run's map.npz)")
    try:
        npz = np.load(path, allow_pickle=False)
    except Exception as exc:  # numpy raises ValueError, OSError, BadZipFile, ...
        raise MapFileError(path, f"not an npz archive: {exc}") from exc
    try:
        with npz:
            names = set(npz.files)
            missing = [k for k in MAP_ARRAYS if k not in names]
            if missing:
                raise MapFileError(path, f"missing array(s) {', '.join(missing)} "
                                         f"(found: {', '.join(sorted(names)) or 'none'})")
            data = {k: npz[k] for k in MAP_ARRAYS}
            extra = {k: npz[k] for k in TRIP_ARRAYS if k in names}
            learnt = {k: npz[k] for k in LEARNING_ARRAYS if k in names}
            meta_raw = npz["meta"] if "meta" in names else None
    except MapFileError:
        raise
    except (zipfile.BadZipFile, ValueError, OSError, EOFError, KeyError) as exc:
        raise MapFileError(path, f"not a readable npz archive: {exc}") from exc
    except Exception as exc:  # e.g. zlib.error from a corrupt member
        raise MapFileError(path, f"not a readable npz archive: {exc}") from exc
    for k, v in data.items():
        if not np.issubdtype(v.dtype, np.number):
            raise MapFileError(path, f"array {k} has dtype {v.dtype}, expected numbers")
    problem = check_arrays({k: v.astype(float) for k, v in data.items()})
    if problem:
        raise MapFileError(path, problem)
    n = len(data["t_s"])
    for k, v in extra.items():
        _check_array(path, k, v, n, TRIP_ARRAYS[k])
    learning = _learning(path, learnt)
    meta: dict = {}
    if meta_raw is not None:
        try:
            meta = json.loads(str(meta_raw[()]))
        except (ValueError, TypeError) as exc:
            raise MapFileError(path, f"meta is not valid JSON: {exc}") from exc
        if not isinstance(meta, dict):
            raise MapFileError(path, f"meta is a JSON {type(meta).__name__}, expected an object")
    dmap = DisturbanceMap.from_arrays(meta=meta, **data)
    dmap.extra = {k: v.astype(float) for k, v in extra.items()}
    dmap.learning = learning
    return dmap


def _check_array(path: str, name: str, v: np.ndarray, n: int, width: int, of: str = "") -> None:
    """``v`` is ``n`` finite numbers (``n x width`` where ``width`` > 0), else MapFileError naming it."""
    if not np.issubdtype(v.dtype, np.number) or v.shape != ((n, width) if width else (n,)) \
            or not np.isfinite(v.astype(float)).all():
        raise MapFileError(path, f"array {name} must be {max(n, 0)} finite numbers{f' x {width}' if width else ''}"
                                 f"{of}, got shape {v.shape}")


def _learning(path: str, arrays: dict) -> ReturnLearning | None:
    """The learnt return of a map file (None: it has none), its arrays checked."""
    if not arrays:
        return None
    missing = [k for k in LEARNING_ARRAYS if k not in arrays]
    if missing:
        raise MapFileError(path, f"a learnt return needs every one of {', '.join(LEARNING_ARRAYS)}; "
                                 f"missing {', '.join(missing)}")
    m = len(arrays["return_t_s"]) if arrays["return_t_s"].ndim == 1 else -1
    for k, w in LEARNING_ARRAYS.items():
        _check_array(path, k, arrays[k], m, w, " (the length of return_t_s)")
    t = arrays["return_t_s"].astype(float)
    if m > 1 and not (np.diff(t) > 0).all():
        raise MapFileError(path, "array return_t_s must increase")
    return ReturnLearning.from_arrays(arrays)
