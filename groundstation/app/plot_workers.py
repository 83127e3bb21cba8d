"""A flight's plots/ drawn by processes that got ready while the vehicle flew.

After the landing, importing matplotlib and drawing the three figures cost 0.65 s of one core in
``gcs fly``'s 2.5 s lockstep command (docs/benchmarks.md: 0.25 s to import matplotlib, 0.14 s
for the plotting module, 0.11-0.17 s per figure). While the vehicle flies, the ground station and
a lockstep SITL take turns, so about one core is busy; :class:`PlotWorkers` starts its processes
when the flight starts, each imports matplotlib on a core the flight leaves idle, then waits on
its stdin. After the landing each draws its share of the figures (``SHARES``: two processes for
three figures, split by cost) at once.

The protocol is one JSON line each way: ``{"run_dir": ..., "figures": [...]}`` in, ``{"written":
[...], "notes": [...]}`` or ``{"error": "..."}`` out, then the worker exits; end of input without
a line (the flight drew no plots, or the ground station died) ends it too. A worker ignores
Ctrl-C (``gcs`` decides, and stops it) and runs at the lowest priority (``NICE``). It stays in
``gcs``'s session: with Linux's autogroup scheduling a process in a session of its own gets a
share of the CPU equal to the whole ground station's, whatever its niceness.

A worker that does not answer or dies costs nothing but the parallel drawing:
:meth:`PlotWorkers.draw` raises :class:`PlotWorkerError` and the caller draws inline
(``rundir.write_plots``). A figure that cannot be drawn (a corrupt file) is the worker's answer,
not a failure of the worker, and is reported as such.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SHARES = (("error", "topview"), ("force",))
"""The figures per worker (plots.FIGURES between them), balanced by drawing time: error 0.17 s,
topview 0.11 s against force 0.15 s on the jet mission's run (docs/benchmarks.md)."""

ANSWER_TIMEOUT_S = 60.0
"""Wall seconds after the request for a worker's answer (a long flight's figures take about a
second; a worker this late is stuck, and the figures are drawn inline instead)."""

NICE = 19
"""The workers' niceness: while the vehicle flies they import at the lowest priority, so a flight
that keeps both cores busy (a lockstep SITL and the ground station's threads) is not slowed; after
the landing nothing else runs and they draw at full speed."""

STOP_TIMEOUT_S = 2.0
"""Wall seconds the workers asked to draw get, together, to exit at ``close`` before they are killed."""


class PlotWorkerError(RuntimeError):
    """A worker did not answer (it died, hung or could not start): draw inline instead."""


def default_count() -> int:
    """Workers for this machine: one per share, but none on a single core, where the workers'
    imports would take the flight's own core."""
    cores = os.cpu_count() or 1
    return 0 if cores < 2 else len(SHARES)


class PlotWorkers:
    """Up to ``len(SHARES)`` drawing processes (module docstring). ``start`` once the flight is
    under way, ``draw`` after the landing, ``close`` always (idempotent)."""

    def __init__(self, count: int = len(SHARES), command: list[str] | None = None):
        if not 1 <= count <= len(SHARES):
            raise ValueError(f"PlotWorkers: count {count} outside 1..{len(SHARES)}")
        self.count = count
        self.command = command or [sys.executable, "-m", "groundstation.app.plot_workers"]
        self.procs: list[subprocess.Popen] = []
        self._stderr: list = []  # each worker's stderr, a temporary file

    @property
    def started(self) -> bool:
        return bool(self.procs)

    def shares(self) -> list[tuple[str, ...]]:
        """The figures each worker draws: ``SHARES`` folded onto ``count`` workers."""
        out: list[list[str]] = [[] for _ in range(self.count)]
        for i, share in enumerate(SHARES):
            out[i % self.count].extend(share)
        return [tuple(s) for s in out]

    def start(self) -> None:
        """Start the workers (they import matplotlib, then wait). Raises OSError if one cannot start."""
        if self.procs:
            return
        for _ in range(self.count):
            # stderr to a file: a worker that says much (matplotlib's warnings) never blocks on it
            err = tempfile.TemporaryFile()
            self._stderr.append(err)
            self.procs.append(subprocess.Popen(self.command, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                               stderr=err, text=True))

    def draw(self, run_dir: str | os.PathLike, timeout_s: float = ANSWER_TIMEOUT_S) -> tuple[list[Path], list[str]]:
        """Have every worker draw its share of ``run_dir``'s figures; ``(paths written, notes)``.

        Raises PlotWorkerError if a worker is not there or gives no answer in ``timeout_s`` (the
        figures already drawn stay), RuntimeError with the worker's message if a figure could not
        be drawn."""
        if not self.procs:
            raise PlotWorkerError("no plot workers started")
        for proc, figures in zip(self.procs, self.shares()):
            try:
                proc.stdin.write(json.dumps({"run_dir": str(run_dir), "figures": list(figures)}) + "\n")
                proc.stdin.close()
            except (BrokenPipeError, OSError, ValueError) as exc:
                raise PlotWorkerError(f"plot worker gone: {exc}") from None
        written: list[Path] = []
        notes: list[str] = []
        errors: list[str] = []
        deadline = time.monotonic() + timeout_s
        for proc, err in zip(self.procs, self._stderr):
            try:  # the answer is one short line: it waits in the pipe while the worker exits
                proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                raise PlotWorkerError(f"plot worker gave no answer in {timeout_s:g} s") from None
            answer = _answer(proc.stdout.read())
            if answer is None:
                err.seek(0)
                tail = err.read().decode(errors="replace").strip().splitlines()[-1:]
                raise PlotWorkerError(f"plot worker exited {proc.returncode} without an answer"
                                      + (f": {tail[0]}" if tail else ""))
            if "error" in answer:
                errors.append(str(answer["error"]))
                continue
            written.extend(Path(p) for p in answer.get("written", []))
            notes.extend(str(n) for n in answer.get("notes", []))
        if errors:
            raise RuntimeError(errors[0])
        return written, notes

    def close(self) -> None:
        """Stop every worker still there. One never asked to draw holds nothing and is killed at
        once: it may still be importing matplotlib at the lowest priority, and on a loaded machine
        waiting for it to read the end of its input held an aborted flight's exit by seconds. One
        that was asked gets until a common deadline to exit, then is killed."""
        deadline = time.monotonic() + STOP_TIMEOUT_S
        for proc in self.procs:
            if proc.poll() is None and proc.stdin is not None and not proc.stdin.closed:
                proc.kill()
                try:
                    proc.stdin.close()
                except OSError:
                    pass
        for proc in self.procs:
            try:
                proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            if proc.stdout is not None:
                proc.stdout.close()
        for err in self._stderr:
            err.close()
        self.procs, self._stderr = [], []


def _answer(out: str | None) -> dict | None:
    """The worker's JSON answer, its last line; None if there is none."""
    lines = (out or "").strip().splitlines()
    if not lines:
        return None
    try:
        answer = json.loads(lines[-1])
    except ValueError:
        return None
    return answer if isinstance(answer, dict) else None


def main() -> int:
    """A worker: import matplotlib and the plotting module, wait for one request, draw, answer."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the ground station decides; it stops us
    try:
        os.nice(NICE)  # the imports take only what the flight leaves idle
    except OSError:
        pass
    # the imports this process exists to do before it is asked (module docstring)
    from matplotlib.backends import backend_agg  # noqa: F401
    from matplotlib.figure import Figure  # noqa: F401

    from groundstation.app import plots

    line = sys.stdin.readline()
    if not line.strip():
        return 0  # no plots wanted after all
    try:
        request = json.loads(line)
        notes: list[str] = []
        written = plots.write_plots(request["run_dir"], notes, tuple(request["figures"]))
        answer = {"written": [str(p) for p in written], "notes": notes}
    except Exception as exc:  # noqa: BLE001 - the answer carries it to the ground station
        answer = {"error": str(exc) or type(exc).__name__}
    sys.stdout.write(json.dumps(answer) + "\n")
    sys.stdout.flush()
    # the figures are written (atomically, plots._save): no need to wait for matplotlib's teardown
    os._exit(0)


if __name__ == "__main__":
    sys.exit(main())
