"""SIGTERM and SIGHUP stop a ``gcs`` command the way Ctrl-C does.

Python turns SIGINT into ``KeyboardInterrupt``; a ``kill``, ``timeout`` or a closed terminal
sends SIGTERM or SIGHUP, whose default action ends the process at once: no landing, no
report.json, and a ``--sitl`` child left running. :func:`stop_signals_interrupt` raises
:class:`StopSignal`, a ``KeyboardInterrupt``, for those two as well, so every place that lands
the vehicle, writes the run directory and stops the child on Ctrl-C does so for them too. A
second signal interrupts the abort landing, as a second Ctrl-C does.

SIGKILL cannot be caught: the ``sitl`` child watches its parent instead (``sitl --parent-pid``,
``sitl_process``).
"""

from __future__ import annotations

import contextlib
import signal
import threading
from typing import Iterator

STOP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGTERM", "SIGHUP") if hasattr(signal, name))
"""The signals handled like Ctrl-C (SIGHUP does not exist on Windows)."""

CTRL_C_REASON = "interrupted by the user (Ctrl-C)"
"""The abort reason after Ctrl-C; every interrupt's reason starts with "interrupted"."""


class StopSignal(KeyboardInterrupt):
    """A stop signal (SIGTERM, SIGHUP) received; ``signum`` is its number."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = int(signum)
        self.name = signal.Signals(signum).name

    def __str__(self) -> str:
        return f"stopped by {self.name}"


def interrupt_reason(exc: BaseException) -> str:
    """The abort reason for an interrupt: Ctrl-C's, or ``interrupted by SIGTERM``."""
    if isinstance(exc, StopSignal):
        return f"interrupted by {exc.name}"
    return CTRL_C_REASON


def interrupt_exit_code(exc: BaseException) -> int:
    """The exit code of a command stopped before or between flights: 128 + the signal's number,
    as a shell reports a process ended by it (130 for Ctrl-C, 143 for SIGTERM, 129 for SIGHUP)."""
    return 128 + (exc.signum if isinstance(exc, StopSignal) else int(signal.SIGINT))


def _raise_stop(signum: int, frame) -> None:
    raise StopSignal(signum)


@contextlib.contextmanager
def stop_signals_interrupt() -> Iterator[None]:
    """While inside, STOP_SIGNALS raise :class:`StopSignal` in the main thread; the previous
    handlers come back afterwards. Outside the main thread (where Python cannot set handlers)
    it changes nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.signal(s, _raise_stop) for s in STOP_SIGNALS}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
