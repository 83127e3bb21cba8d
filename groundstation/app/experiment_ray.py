"""``--ray ADDRESS``: an experiment's flights as tasks on an existing Ray cluster (``pip install -e '.[ray]'``).

Each flight is one Ray task (one CPU): on whichever node Ray places it, it flies
``flight.fly`` in lockstep with its own ``sitl`` child on that node's free ports, into a
temporary directory, and returns its run directory's files as bytes with its
:class:`~groundstation.app.experiment_pool.FlightSummary`. ``gcs`` writes the files under
``--out`` (each atomically) and reads the flight.csv there, so the figures are computed exactly
as for a local flight. Every node needs windback installed (the same version: the ``sitl``
program beside the worker's Python flies the vehicle).

``ADDRESS`` is what ``ray.init(address=...)`` takes: ``auto`` (the cluster this machine is part
of), ``HOST:PORT`` of a head node, ``ray://HOST:10001`` (Ray Client), or ``local`` (a new
single-machine Ray instance, started and stopped by ``gcs``; what the tests use).

A stop (Ctrl-C, SIGTERM, SIGHUP) cancels the running tasks (``ray.cancel``, which raises
KeyboardInterrupt in each, so its flight lands as ``gcs fly``'s does and the task returns the
landed flight's files; tried with Ray 2.61 on a local instance) and starts no other. A task that
Ray reports as cancelled before its flight returned brings no files back and counts as not flown.
"""

from __future__ import annotations

import shutil
import tempfile
from dataclasses import replace
from pathlib import Path

from groundstation.app.atomic import write_bytes_atomic
from groundstation.app.experiment_pool import (FlightJob, FlightNotFlown, FlightSummary, _RaisedInWorker, fly_job)
from groundstation.app.stop_signals import interrupt_reason

RAY_INSTALL_HINT = "pip install -e '.[ray]' in windback's source directory"
"""windback is installed from its clone (``make``: ``pip install -e '.[test]'``); the name on a
package index is not this project."""
CANCELLED_REASON = "interrupted: the Ray task was cancelled"
"""A flight's abort reason when Ray cancelled its task before it returned (it starts with
``experiment.INTERRUPTED_PREFIX``)."""


class RayUnavailable(Exception):
    """``--ray`` without Ray installed, or a cluster that cannot be reached (exit 2 / 3)."""

    def __init__(self, message: str, missing: bool = False):
        super().__init__(message)
        self.missing = missing


def import_ray():
    """The ``ray`` module; RayUnavailable (saying how to install it) without it."""
    try:
        import ray
    except ImportError:
        raise RayUnavailable(f"--ray: Ray is not installed: {RAY_INSTALL_HINT}", missing=True) from None
    return ray


def fly_and_collect(job: FlightJob):
    """A Ray task's body: fly ``job`` into a temporary directory on this node and return
    ``(summary, {relative path: bytes})`` of its run directory (or a carried exception, or
    FlightNotFlown when it was interrupted before it flew)."""
    tmp = Path(tempfile.mkdtemp(prefix="windback-ray-"))
    try:
        local = replace(job, plan=replace(job.plan, run_dir=tmp / "run"))
        try:
            summary = fly_job(local)
        except KeyboardInterrupt as exc:
            return FlightNotFlown(interrupt_reason(exc)), {}
        except Exception as exc:  # noqa: BLE001 - raised again in gcs
            return _RaisedInWorker.of(exc), {}
        root = Path(summary.run_dir)
        files = {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}
        return summary, files
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


class RayPool:
    """Flights as Ray tasks (module docstring); ``jobs`` at a time, by default the cluster's CPUs."""

    def __init__(self, address: str, jobs: int | None = None):
        ray = import_ray()
        self._ray = ray
        self._started = not ray.is_initialized()
        if self._started:
            try:
                ray.init(address=address, log_to_driver=False, include_dashboard=False)
            except Exception as exc:  # noqa: BLE001 - Ray's own errors vary by version
                raise RayUnavailable(f"--ray {address}: cannot connect to a Ray cluster: {type(exc).__name__}: "
                                     f"{exc}") from None
        cpus = int(ray.cluster_resources().get("CPU", 1)) or 1
        self.jobs = int(jobs) if jobs else cpus
        self._task = ray.remote(num_cpus=1, max_retries=0)(fly_and_collect)
        self._jobs: dict = {}  # running task -> its job (where its files go)

    def submit(self, job: FlightJob):
        ref = self._task.remote(job)
        self._jobs[ref] = job
        return ref

    def wait(self, handles) -> list:
        done, _ = self._ray.wait(list(handles), num_returns=1)
        return list(done)

    def result(self, handle) -> FlightSummary | FlightNotFlown:
        """The task's summary, its files written under its job's run directory first."""
        job = self._jobs.pop(handle)
        try:
            value, files = self._ray.get(handle)
        except self._ray.exceptions.TaskCancelledError:
            return FlightNotFlown(CANCELLED_REASON)
        except self._ray.exceptions.RayTaskError as exc:  # the task itself failed (not the flight)
            raise RuntimeError(f"Ray task for {job.plan.run_dir} failed: {exc}") from None
        if isinstance(value, _RaisedInWorker):
            raise value.exception()
        if isinstance(value, FlightNotFlown):
            return value
        run_dir = Path(job.plan.run_dir)
        for rel, data in files.items():
            target = run_dir / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            write_bytes_atomic(target, data)
        return replace(value, run_dir=str(run_dir))

    def interrupt(self, signum: int) -> None:
        """Cancel every running task: Ray raises KeyboardInterrupt in it, the flight lands."""
        for ref in list(self._jobs):
            try:
                self._ray.cancel(ref)
            except Exception:  # noqa: BLE001 - a task that just finished cannot be cancelled
                pass

    def close(self) -> None:
        if self._started:
            self._ray.shutdown()


def make_ray_pool(address: str, jobs: int | None = None) -> RayPool:
    """The Ray pool for ``--ray ADDRESS`` (RayUnavailable without Ray or a cluster)."""
    return RayPool(address, jobs)


__all__ = ["RayUnavailable", "RAY_INSTALL_HINT", "CANCELLED_REASON", "import_ray", "fly_and_collect",
           "make_ray_pool", "RayPool"]
