"""``gcs fly --sitl``: run the ``sitl`` program as a child process for the length of one flight.

The ground station never imports the simulator (they share only MAVLink): the child is started
as a separate program, the ``sitl`` console script installed next to the running Python (or on
PATH, or ``python -m sitl_vehicle.wire.cli`` as a last resort), and always stopped: terminate,
then kill if it has not exited within ``STOP_TIMEOUT_S``. Its output goes to a log file whose
last lines are quoted when it fails.

The child runs in a session of its own (a Ctrl-C in the terminal reaches only ``gcs``, which
lands the vehicle before it stops the child), so it must not outlive us when we cannot stop it
(``kill -9``, a crash): it is started with ``sitl --parent-pid <our pid>`` and stops by itself,
as on SIGTERM, within a second of our exit. That is a watch on the parent in the child, chosen
over Linux's ``PR_SET_PDEATHSIG``: it works on every POSIX system, and PDEATHSIG fires when the
*thread* that started the child ends, not the process.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

STOP_TIMEOUT_S = 3.0
"""Wall seconds a terminated SITL gets to exit (it reports its late-step counters) before it is killed."""
LOG_TAIL_LINES = 8


class SitlError(Exception):
    """The SITL child could not start or exited early. ``returncode`` is its exit code (None: still running)."""

    def __init__(self, message: str, returncode: int | None = None):
        super().__init__(message)
        self.returncode = returncode


def sitl_command() -> list[str]:
    """How to run ``sitl``: the script beside this Python, then PATH, then ``python -m``."""
    here = Path(sys.executable).with_name("sitl")
    if here.is_file() and os.access(here, os.X_OK):
        return [str(here)]
    found = shutil.which("sitl")
    if found:
        return [found]
    return [sys.executable, "-m", "sitl_vehicle.wire.cli"]


def reserve_udp_port(host: str = "127.0.0.1") -> socket.socket:
    """A UDP socket bound to a free port on ``host`` and kept open, so the port stays taken. A
    port only looked up and released (bound, closed, its number passed on) can be handed by the
    kernel to the next ``bind(0)`` of another process. Seen in a test run of ``gcs experiment --jobs 2``: one
    flight's ground station bound the port another flight's SITL sent its GCS link to, received
    that vehicle's LOCAL_POSITION_NED beside its own (time going backwards 128 times in its
    telemetry.tlog) and answered it, and both flights aborted. Nothing reads the reserved
    socket: what arrives is dropped once its buffer is full."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind((host, 0))
    except OSError:
        s.close()
        raise
    return s


@dataclass(frozen=True)
class SitlConfig:
    """Arguments of one SITL run (see ``sitl --help``)."""

    world: str
    seed: int
    api_url: str  # where the SITL sends its offboard API link, e.g. udpout:127.0.0.1:PORT
    gcs_url: str  # its GCS link (nobody needs to listen)
    spawn_ned_m: tuple[float, float]  # N, E on the ground
    lockstep: bool = False
    signing_key_file: str | None = None
    link_loss: float = 0.0  # sitl --link-loss: each datagram's loss probability
    link_delay_ms: float = 0.0  # sitl --link-delay-ms
    link_jitter_ms: float = 0.0  # sitl --link-jitter-ms
    vibration: bool | None = None  # sitl --vibration / --no-vibration; None: the parameter file's
    params: str | None = None  # sitl --params: a packaged airframe or a parameter file; None: the packaged vehicle

    def args(self) -> list[str]:
        a = ["--world", self.world, "--seed", str(self.seed), "--api-url", self.api_url, "--gcs-url", self.gcs_url,
             f"--spawn={self.spawn_ned_m[0]:.6g},{self.spawn_ned_m[1]:.6g}"]  # "=": N may be negative
        if self.lockstep:
            a.append("--lockstep")
        if self.signing_key_file:
            a += ["--signing-key-file", self.signing_key_file]
        if self.link_loss or self.link_delay_ms or self.link_jitter_ms:
            a += ["--link-loss", f"{self.link_loss:g}", "--link-delay-ms", f"{self.link_delay_ms:g}",
                  "--link-jitter-ms", f"{self.link_jitter_ms:g}"]
        if self.vibration is not None:
            a.append("--vibration" if self.vibration else "--no-vibration")
        if self.params is not None:
            a += ["--params", self.params]
        return a


class SitlProcess:
    """The running child. Use as a context manager, or call ``start`` and (always) ``stop``."""

    def __init__(self, config: SitlConfig, command: list[str] | None = None, log_path: str | os.PathLike | None = None):
        self.config = config
        # the child stops when we are gone (module docstring)
        self.command = (command or sitl_command()) + config.args() + ["--parent-pid", str(os.getpid())]
        self._own_log = log_path is None
        if log_path is None:
            fd, name = tempfile.mkstemp(prefix="windback-sitl-", suffix=".log")
            os.close(fd)
            log_path = name
        self.log_path = Path(log_path)
        self.proc: subprocess.Popen | None = None
        self.returncode: int | None = None
        self.reserved: list[socket.socket] = []  # ports held for the child's links, closed by stop()

    def start(self) -> "SitlProcess":
        log = open(self.log_path, "wb")
        try:
            self.proc = subprocess.Popen(self.command, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                         start_new_session=True)
        except OSError as exc:
            raise SitlError(f"cannot start sitl ({' '.join(self.command[:3])}): {exc.strerror or exc}") from None
        finally:
            log.close()
        return self

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def check(self) -> None:
        """Raise SitlError (with the tail of its log) if the child has exited."""
        if self.proc is not None and self.proc.poll() is not None:
            self.returncode = self.proc.returncode
            raise SitlError(f"sitl exited with code {self.returncode}: {self.log_tail() or '(no output)'}",
                            self.returncode)

    def log_tail(self, lines: int = LOG_TAIL_LINES) -> str:
        try:
            text = self.log_path.read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return " | ".join(line.strip() for line in text[-lines:] if line.strip())

    def stop(self) -> int | None:
        """Terminate (SIGTERM), then kill after STOP_TIMEOUT_S; returns the exit code. The ports
        held for the child's links are released once it is gone."""
        try:
            return self._stop()
        finally:
            while self.reserved:
                self.reserved.pop().close()

    def _stop(self) -> int | None:
        proc = self.proc
        if proc is None:
            return None
        if proc.poll() is None:
            try:
                proc.send_signal(signal.SIGTERM)
            except ProcessLookupError:
                pass
            try:
                proc.wait(timeout=STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=STOP_TIMEOUT_S)
        self.returncode = proc.returncode
        return self.returncode

    def cleanup_log(self) -> None:
        if self._own_log:
            try:
                self.log_path.unlink()
            except OSError:
                pass

    def __enter__(self) -> "SitlProcess":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
