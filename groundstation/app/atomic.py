"""Whole-file writes that a reader or a crash never sees half done: every file of a run directory
that is written in one go (map.npz, report.json, experiment.json, the plots) goes through here,
and flight.csv, written a row at a time, through :class:`AtomicStream`.

:func:`write_atomic` writes into a temporary file of a unique name in the file's own directory
(``.NAME.<random>.tmp``, so two writers never share one), flushes and fsyncs it, renames it over
the file (``os.replace``, atomic on POSIX and Windows) and fsyncs the directory so the rename
itself survives a power loss. The file gets the permissions a plain ``open()`` would give it (the
process umask), not the temporary's private 0600. On any exception the temporary is removed and
the old file, if any, is left as it was; a process killed mid-write can leave a temporary behind,
never a partial file under the real name.
"""

from __future__ import annotations

import json
import os
import tempfile
from typing import BinaryIO, Callable

__all__ = ["AtomicWriteError", "AtomicStream", "write_atomic", "write_bytes_atomic", "write_text_atomic",
           "write_json_atomic", "fsync_directory", "current_umask"]


class AtomicWriteError(OSError):
    """A file cannot be written; ``path`` and ``problem`` say which and why (an ``OSError``, so
    callers that catch those keep working)."""

    def __init__(self, path, problem: str):
        self.path = os.fspath(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


def write_atomic(path: str | os.PathLike, write_fn: Callable[[BinaryIO], None]) -> None:
    """Replace ``path`` by what ``write_fn(f)`` writes into the binary file object ``f``.

    Raises
    ------
    AtomicWriteError
        If the temporary file cannot be created or written, or the rename fails (the message
        names ``path``). Whatever else ``write_fn`` raises propagates unchanged; in every case
        the temporary file is removed.
    """
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    try:
        fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(path) + ".", suffix=".tmp", dir=directory)
    except OSError as exc:
        raise AtomicWriteError(path, f"cannot create a temporary file in {directory}: {exc}") from exc
    try:
        # mkstemp creates the file 0600; give it the permissions a plain open() would.
        os.fchmod(fd, 0o666 & ~current_umask())
        with os.fdopen(fd, "wb") as f:
            write_fn(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(exc, OSError) and not isinstance(exc, AtomicWriteError):
            raise AtomicWriteError(path, f"cannot write: {exc}") from exc
        raise
    fsync_directory(directory)


class AtomicStream:
    """A text file written bit by bit that appears under its name only when complete (flight.csv,
    appended a row per tick while flying).

    The rows go to a temporary file of a unique name in the file's directory
    (``.NAME.<random>.tmp``, as :func:`write_atomic`'s); :meth:`commit` flushes and fsyncs it, renames
    it over ``path`` and fsyncs the directory. A process killed before that leaves the temporary
    with what was flushed (for a post-mortem), never a partial file under the real name.

    Raises AtomicWriteError if the temporary cannot be created.
    """

    def __init__(self, path: str | os.PathLike, newline: str = ""):
        self.path = os.fspath(path)
        directory = os.path.dirname(os.path.abspath(self.path))
        self.directory = directory
        try:
            fd, self.tmp_path = tempfile.mkstemp(prefix="." + os.path.basename(self.path) + ".", suffix=".tmp",
                                                 dir=directory)
        except OSError as exc:
            raise AtomicWriteError(self.path, f"cannot create a temporary file in {directory}: {exc}") from exc
        os.fchmod(fd, 0o666 & ~current_umask())
        self.file = os.fdopen(fd, "w", newline=newline, encoding="utf-8")
        self.committed = False

    def flush(self) -> None:
        """Hand what was written to the operating system (survives the process, not a power loss)."""
        self.file.flush()

    def commit(self) -> None:
        """Make the file complete under its name (idempotent)."""
        if self.committed:
            return
        try:
            self.file.flush()
            os.fsync(self.file.fileno())
            self.file.close()
            os.replace(self.tmp_path, self.path)
        except OSError as exc:
            raise AtomicWriteError(self.path, f"cannot write: {exc}") from exc
        self.committed = True
        fsync_directory(self.directory)


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> None:
    """:func:`write_atomic` of ``data``."""
    write_atomic(path, lambda f: f.write(data))


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    """:func:`write_atomic` of ``text``, UTF-8 (newlines as given: no translation)."""
    write_bytes_atomic(path, text.encode("utf-8"))


def write_json_atomic(path: str | os.PathLike, data) -> None:
    """:func:`write_atomic` of ``data`` as JSON, indented by 2, with a final newline (NaN allowed,
    as Python's ``json`` writes it). A value JSON cannot hold raises ``TypeError`` before the file
    is touched."""
    write_text_atomic(path, json.dumps(data, indent=2, allow_nan=True) + "\n")


def current_umask() -> int:
    """The process umask (reading it needs setting it; restored at once)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def fsync_directory(directory: str | os.PathLike) -> None:
    """Make a rename or a new entry in ``directory`` durable (POSIX); best effort where
    directories cannot be opened (Windows)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
