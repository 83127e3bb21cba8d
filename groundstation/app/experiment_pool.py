"""Where an experiment's flights fly: one after another in this process, or in parallel in worker processes.

Every flight is a :class:`FlightJob` (the plan and how to fly it, picklable) and gives a
:class:`FlightSummary` (how it ended and its times; the caller reads flight.csv itself, so the
figures are computed the same way whichever pool flew it) or :class:`FlightNotFlown` (a stop
arrived before it flew). A pool has the few methods ``run_experiment`` needs: ``submit`` a job,
``wait`` for some to finish, ``interrupt`` the flights in the air, ``close``.

- :class:`InlinePool` (``--jobs 1``): the flight flies in the calling process, exactly as the
  serial loop always did (Ctrl-C reaches the flight directly; it lands).
- :class:`ProcessPool` (``--jobs N``): N worker processes (``concurrent.futures``), each flying
  one planned flight at a time with its own ``sitl`` child on its own free ports, as
  ``flight.fly`` chooses them. Lockstep makes a flight a function of its mission and seed, so a
  flight flown in a worker writes the same flight.csv as one flown alone.

Stops in a process pool. The workers run in process groups of their own, so a Ctrl-C in the
terminal reaches only ``gcs``; ``gcs`` then sets a shared stop flag (no worker starts another
flight) and forwards the same signal to every worker exactly once per signal it received. A
worker ignores SIGINT, SIGTERM and SIGHUP while it waits for work, and while it flies it turns
them into ``KeyboardInterrupt`` as ``gcs fly`` does, so the flight lands and its run directory
is written; a second signal interrupts the abort landing, as a second Ctrl-C does.
"""

from __future__ import annotations

import multiprocessing
import os
import pickle
import queue
import signal
from concurrent import futures
from dataclasses import dataclass
from typing import Any, Callable

from groundstation.app.experiment_plan import FlightPlan
from groundstation.app.stop_signals import STOP_SIGNALS, interrupt_reason, stop_signals_interrupt

START_METHOD = "spawn"
"""How worker processes start: a fresh interpreter (no state or signal handler of ``gcs`` is
inherited, and it is what macOS and Windows do anyway); its imports cost about a second once
per worker, not per flight."""


@dataclass(frozen=True)
class FlightJob:
    """One planned flight and how to fly it; picklable, so it can cross to a worker process."""

    plan: FlightPlan
    sitl: bool = True
    lockstep: bool = True
    flight_plots: bool = False
    sitl_command: tuple[str, ...] | None = None
    fly: Callable | None = None  # flight.fly by default; tests may pass another (a module-level callable)


@dataclass(frozen=True)
class FlightSummary:
    """What ``flight.fly`` returned, reduced to what the experiment reads."""

    run_dir: str
    aborted: bool
    abort_reason: str | None
    vehicle_time_s: float  # vehicle seconds from the first tick to the last
    wall_time_s: float  # wall seconds over the same ticks
    rotor_drag_1_s: float | None  # what the flight's map lookup used (report.json vehicle)


@dataclass(frozen=True)
class FlightNotFlown:
    """A stop (Ctrl-C, SIGTERM, SIGHUP) arrived before the flight flew; ``reason`` as
    ``stop_signals.interrupt_reason`` gives it."""

    reason: str


class _NullDisplay:
    def start(self) -> None: ...
    def update(self, status) -> None: ...
    def stop(self, final=None) -> None: ...


def fly_job(job: FlightJob, console: Any = None) -> FlightSummary:
    """Fly one job with ``flight.fly`` (or ``job.fly``), quietly, into ``job.plan.run_dir``.

    Raises what ``fly`` raises for a flight that cannot start (NoLinkError, LinkError, SitlError)
    and KeyboardInterrupt for an interrupt before the flight flew."""
    from groundstation.app.flight import FlyOptions, fly

    fly_fn = job.fly or fly
    options = FlyOptions(sitl=job.sitl, lockstep=job.lockstep, out_dir=job.plan.run_dir, dashboard=False,
                         write_plots=job.flight_plots, console=console, display=_NullDisplay(), quiet=True,
                         sitl_command=job.sitl_command)
    result = fly_fn(job.plan.mission, options)
    report = result.report if isinstance(getattr(result, "report", None), dict) else {}
    drag = (report.get("vehicle") or {}).get("rotor_drag_1_s")
    return FlightSummary(str(result.run_dir), bool(result.aborted), result.abort_reason,
                         float(result.vehicle_time_s), float(result.wall_time_s), drag)


# -- one after another, in this process ----------------------------------------------------------
class _Done:
    """A handle whose flight has already flown (InlinePool)."""

    def __init__(self, value=None, error: BaseException | None = None):
        self.value, self.error = value, error


class InlinePool:
    """Flies each job in this process when it is submitted (``--jobs 1``)."""

    jobs = 1

    def __init__(self, console: Any = None):
        self.console = console

    def submit(self, job: FlightJob) -> _Done:
        try:
            return _Done(fly_job(job, self.console))
        except KeyboardInterrupt as exc:  # the flight landed (or never started); fly no more
            return _Done(FlightNotFlown(interrupt_reason(exc)))
        except Exception as exc:  # noqa: BLE001 - handed to the caller by result()
            return _Done(error=exc)

    def wait(self, handles) -> list:
        return list(handles)

    @staticmethod
    def result(handle: _Done) -> FlightSummary | FlightNotFlown:
        if handle.error is not None:
            raise handle.error
        return handle.value

    def interrupt(self, signum: int) -> None:
        """Nothing is in the air between two submits."""

    def close(self) -> None: ...


# -- in parallel, in worker processes -------------------------------------------------------------
_STOP = None  # the pool's stop flag, in a worker (set by _worker_init)
_WORKER_SIGNALS = (signal.SIGINT,) + STOP_SIGNALS


def _worker_init(stop_event, pids) -> None:
    """A worker's start: a process group of its own (the terminal's Ctrl-C reaches only gcs, which
    forwards it), signals ignored while idle, and its pid handed to the pool."""
    global _STOP
    _STOP = stop_event
    try:
        os.setpgrp()
    except OSError:
        pass
    for s in _WORKER_SIGNALS:
        signal.signal(s, signal.SIG_IGN)
    pids.put(os.getpid())


@dataclass(frozen=True)
class _RaisedInWorker:
    """An exception of a worker's flight, carried by its class, args and attributes: many of the
    link's exceptions take several arguments in ``__init__`` and so do not unpickle as they are."""

    cls: type
    args: tuple
    state: dict

    @classmethod
    def of(cls, exc: Exception) -> "_RaisedInWorker":
        carried = cls(type(exc), tuple(exc.args), dict(getattr(exc, "__dict__", {})))
        try:
            pickle.loads(pickle.dumps(carried))
        except Exception:  # noqa: BLE001 - what cannot cross still says what it was
            return cls(RuntimeError, (f"{type(exc).__name__}: {exc}",), {})
        return carried

    def exception(self) -> BaseException:
        exc = self.cls.__new__(self.cls)
        exc.args = self.args
        exc.__dict__.update(self.state)
        return exc


def _fly_in_worker(job: FlightJob):
    """A worker's task: fly the job with SIGINT, SIGTERM and SIGHUP raising KeyboardInterrupt (the
    flight lands), unless the pool was stopped first."""
    result = None
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with stop_signals_interrupt():
            if _STOP is not None and _STOP.is_set():
                return FlightNotFlown("stopped before the flight started")
            result = fly_job(job)
            return result
    except KeyboardInterrupt as exc:
        return result if result is not None else FlightNotFlown(interrupt_reason(exc))
    except Exception as exc:  # noqa: BLE001 - raised again in gcs by ProcessPool.result
        return _RaisedInWorker.of(exc)
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)


class ProcessPool:
    """``jobs`` worker processes, each flying one job at a time (module docstring)."""

    def __init__(self, jobs: int):
        if jobs < 1:
            raise ValueError(f"jobs: must be >= 1, got {jobs}")
        self.jobs = int(jobs)
        ctx = multiprocessing.get_context(START_METHOD)
        self._stop = ctx.Event()
        self._pid_queue = ctx.Queue()
        self._pids: set[int] = set()
        self._executor = futures.ProcessPoolExecutor(max_workers=self.jobs, mp_context=ctx, initializer=_worker_init,
                                                     initargs=(self._stop, self._pid_queue))

    def submit(self, job: FlightJob) -> futures.Future:
        return self._executor.submit(_fly_in_worker, job)

    def wait(self, handles) -> list:
        done, _ = futures.wait(list(handles), return_when=futures.FIRST_COMPLETED)
        return list(done)

    @staticmethod
    def result(handle: futures.Future) -> FlightSummary | FlightNotFlown:
        try:
            value = handle.result()
        except KeyboardInterrupt as exc:  # the signal came as the task returned: count it as not flown
            return FlightNotFlown(interrupt_reason(exc))
        if isinstance(value, _RaisedInWorker):
            raise value.exception()
        return value

    def _worker_pids(self) -> set[int]:
        while True:
            try:
                self._pids.add(int(self._pid_queue.get_nowait()))
            except (queue.Empty, OSError, ValueError):
                return self._pids

    def interrupt(self, signum: int) -> None:
        """No worker starts another flight; ``signum`` goes to every worker once (the flights in
        the air land, a second call interrupts their landing)."""
        if self._stop is None:  # closed: no worker is left
            return
        self._stop.set()
        for pid in self._worker_pids():
            try:
                os.kill(pid, signum)
            except (ProcessLookupError, PermissionError):
                pass

    def close(self) -> None:
        """Stop the workers and release the pool's semaphores: the Event and Queue shared with
        the workers are named semaphores that multiprocessing's resource tracker reports as leaked
        (a warning at exit) unless they are freed before the interpreter ends. The executor holds
        them too (its initargs), so every reference goes."""
        if self._executor is None:
            return
        self._executor.shutdown(wait=True, cancel_futures=True)
        self._pid_queue.close()
        self._pid_queue.join_thread()
        self._executor = self._stop = self._pid_queue = None


def signal_number(exc: BaseException) -> int:
    """The signal an interrupt came from: a StopSignal's own, else SIGINT (Ctrl-C)."""
    return int(getattr(exc, "signum", signal.SIGINT))


def make_pool(jobs: int, console: Any = None):
    """InlinePool for one job, a ProcessPool for more."""
    return InlinePool(console) if jobs == 1 else ProcessPool(jobs)


__all__ = ["FlightJob", "FlightSummary", "FlightNotFlown", "InlinePool", "ProcessPool", "fly_job", "make_pool",
           "signal_number", "START_METHOD"]
