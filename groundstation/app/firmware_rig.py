"""``gcs fly --sitl`` with a firmware: windback's physics (``sitl --firmware``) and a real PX4 or
ArduPilot SITL build, started together for one flight and always stopped together.

The mission's ``sitl.firmware`` names the firmware; its build comes from the environment, as the
``autopilot`` tests take it (docs/autopilot.md):

- PX4: ``PX4_SITL_ROOTFS``, the ``build/px4_sitl_default/rootfs`` directory. PX4 runs as
  ``bin/px4 -d -w WORKDIR ETC`` with ``PX4_SIM_MODEL=none_iris`` (the Iris airframe without a
  simulator of its own: it connects to ours on TCP 4560) in a fresh working directory, so that
  no parameter, mission or log of an earlier run leaks in.
- ArduPilot: ``ARDUPILOT_SITL_BIN``, the ``arducopter`` binary. It runs as ``arducopter --model
  JSON --speedup 1 --defaults FILES -I0 --home HOME`` in a fresh working directory (the physics
  gets the same HOME and sets ArduPilot's EKF origin there); FILES are the firmware's
  own SITL defaults ``copter.parm`` and ``copter-X.parm`` (its generic quad's gains, an X frame;
  from the source tree the build sits in) and windback's
  ``groundstation/app/firmware/ardupilot_windback.parm``, with ``--serial5=sim:vicon:``: its EKF3
  fuses the SITL's simulated motion capture (``ARDUPILOT_MOCAP_SERIAL``).

Both bind every interface: run them only inside a private network namespace (``unshare -n``),
which is the caller's job. The ground station then connects to the firmware as to any PX4 or
ArduPilot (the mission's ``connection``), and reads the physics' truth link on a port of its own.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from groundstation.app.sitl_process import LOG_TAIL_LINES, STOP_TIMEOUT_S, SitlError, sitl_command

PX4_ROOTFS_ENV = "PX4_SITL_ROOTFS"
ARDUPILOT_BIN_ENV = "ARDUPILOT_SITL_BIN"
PX4_SIM_MODEL = "none_iris"
"""PX4's Iris airframe (10016_none_iris) that waits for an external simulator."""
PX4_SIMULATOR_PORT = 4560
PX4_API_PORT = 14540
"""PX4 instance N connects to its simulator on 4560 + N and sends its API link to 14540 + N, as
system N + 1 (PX4's rcS and px4-rc.mavlinksim)."""
PX4_MAX_INSTANCES = 10
PX4_LOCK = "/tmp/px4_lock-{n}"
PX4_SOCK = "/tmp/px4-sock-{n}"
"""PX4's instance lock and command socket: fixed paths, shared by every network namespace."""
ARDUPILOT_HOME = "-35.363261,149.165230,584.0"
"""ArduPilot's home (its SITL's default, CMAC in Tools/autotest/locations.txt), given to both
arducopter (``--home LAT,LON,ALT,HEADING``) and the physics (``--home``): the physics reports
positions from it and sets ArduPilot's EKF origin there (``sitl --origin-url``), so ArduPilot's
local frame is the world's."""
PACKAGE_FIRMWARE_DIR = Path(__file__).with_name("firmware")
ARDUPILOT_PARAMS = PACKAGE_FIRMWARE_DIR / "ardupilot_windback.parm"
ARDUPILOT_MOCAP_SERIAL = "--serial5=sim:vicon:"
"""ArduPilot SITL's simulated motion capture on its SERIAL5: VISION_POSITION_ESTIMATE and
VISION_SPEED_ESTIMATE of the simulated state at 50 Hz (``SIM_VICON_RATE``), which
ardupilot_windback.parm makes EKF3's position, velocity and yaw source, as the paper's rig
localised (and as PX4 fuses the physics' pose, px4_windback.params)."""
PX4_PARAMS = PACKAGE_FIRMWARE_DIR / "px4_windback.params"


@dataclass(frozen=True)
class FirmwareConfig:
    """One firmware flight's settings (the mission's sitl block and the route's start)."""

    firmware: str                     # "px4" or "ardupilot"
    world: str
    seed: int
    spawn_ned_m: tuple[float, float]
    truth_url: str                    # where the physics sends its truth link
    airframe: str = "iris"
    vibration: bool | None = None
    instance: int = 0                 # PX4's instance number (px4 -i N): its ports and system id shift by N

    def physics_args(self) -> list[str]:
        a = ["--firmware", self.firmware, "--world", self.world, "--seed", str(self.seed),
             "--params", self.airframe, "--truth-url", self.truth_url,
             f"--spawn={self.spawn_ned_m[0]:.6g},{self.spawn_ned_m[1]:.6g}"]
        if self.firmware == "px4" and self.instance:
            a += ["--firmware-url", f"tcp:127.0.0.1:{PX4_SIMULATOR_PORT + self.instance}",
                  "--truth-sysid", str(1 + self.instance)]
        if self.firmware == "ardupilot":   # the home arducopter is given too (FirmwareRig._firmware_command)
            a.append(f"--home={ARDUPILOT_HOME}")
        if self.vibration is not None:
            a.append("--vibration" if self.vibration else "--no-vibration")
        return a


def firmware_build(firmware: str, environ: dict | None = None) -> Path:
    """The firmware build named by the environment, checked; raises SitlError naming the variable."""
    env = os.environ if environ is None else environ
    if firmware == "px4":
        root = env.get(PX4_ROOTFS_ENV)
        if not root:
            raise SitlError(f"sitl.firmware px4 needs {PX4_ROOTFS_ENV}: the build/px4_sitl_default/rootfs "
                            "directory of a PX4 v1.17 SITL build (docs/autopilot.md)")
        path = Path(root)
        if not (path.parent / "bin" / "px4").is_file() or not (path.parent / "etc").is_dir():
            raise SitlError(f"{PX4_ROOTFS_ENV}={root}: no ../bin/px4 and ../etc beside it; expected a "
                            "build/px4_sitl_default/rootfs directory")
        return path
    if firmware == "ardupilot":
        binary = env.get(ARDUPILOT_BIN_ENV)
        if not binary:
            raise SitlError(f"sitl.firmware ardupilot needs {ARDUPILOT_BIN_ENV}: the build/sitl/bin/arducopter "
                            "binary of an ArduPilot SITL build (docs/autopilot.md)")
        path = Path(binary)
        if not (path.is_file() and os.access(path, os.X_OK)):
            raise SitlError(f"{ARDUPILOT_BIN_ENV}={binary}: not an executable file")
        return path
    raise SitlError(f"unknown firmware {firmware!r}")


def px4_instance_free(n: int) -> bool:
    """Whether no running PX4 holds instance ``n``'s lock (an fcntl lock: a stale file holds none)."""
    import fcntl
    try:
        fd = os.open(PX4_LOCK.format(n=n), os.O_RDWR)
    except OSError:
        return True
    try:
        fcntl.lockf(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return False
    else:
        fcntl.lockf(fd, fcntl.LOCK_UN)
        return True
    finally:
        os.close(fd)


def free_px4_instance() -> int:
    """The lowest PX4 instance number no running PX4 holds: another PX4 (another experiment, in
    another network namespace) may be flying on this machine. Raises SitlError if all are taken."""
    for n in range(PX4_MAX_INSTANCES):
        if px4_instance_free(n):
            return n
    raise SitlError(f"every PX4 instance 0..{PX4_MAX_INSTANCES - 1} is taken by a running PX4")


def px4_connection(url: str, instance: int) -> str:
    """The mission's connection for PX4 instance ``instance``: PX4's default API port shifted by
    the instance (any other URL is the user's and left alone)."""
    head, _, port = url.rpartition(":")
    if instance and port == str(PX4_API_PORT):
        return f"{head}:{PX4_API_PORT + instance}"
    return url


def ardupilot_defaults(binary: Path) -> list[Path]:
    """The parameter files ArduPilot starts from: its own copter.parm and copter-X.parm (found in
    the source tree the build sits in, ``build/sitl/bin/arducopter``), then ours."""
    tree = binary.resolve().parents[3]
    params_dir = tree / "Tools" / "autotest" / "default_params"
    files = [params_dir / "copter.parm", params_dir / "copter-X.parm"]
    missing = [str(f) for f in files if not f.is_file()]
    if missing:
        raise SitlError(f"{ARDUPILOT_BIN_ENV}: the ArduPilot source tree's parameter files are missing: "
                        + ", ".join(missing))
    return files + [ARDUPILOT_PARAMS]


def read_param_file(path: Path) -> list[tuple[str, str]]:
    """``NAME VALUE`` lines (``#`` comments, blank lines and ArduPilot's ``NAME,VALUE`` allowed)."""
    out = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.replace(",", " ").split()
        if len(parts) != 2:
            raise SitlError(f"{path}:{n}: expected NAME VALUE, got {line!r}")
        try:
            float(parts[1])
        except ValueError:
            raise SitlError(f"{path}:{n}: {parts[0]}: the value must be a number, got {parts[1]!r}") from None
        out.append((parts[0], parts[1]))
    return out


WATCH_POLL_S = 0.5
"""Seconds between the firmware watch's checks that the ground station still runs."""
FIRMWARE_WATCH = (
    'parent=$1; shift; "$@" & child=$!; '
    'trap \'kill -TERM "$child" 2>/dev/null; wait "$child"; exit 0\' TERM INT; '
    'while kill -0 "$parent" 2>/dev/null && kill -0 "$child" 2>/dev/null; do sleep {poll}; done; '
    'kill -TERM "$child" 2>/dev/null; wait "$child"')
"""The firmware runs under this watch (bash): it stops the firmware, by its own pid, once the
ground station has exited however it exited (a SIGKILL included), as ``sitl --parent-pid`` does
for the physics; a firmware itself knows nothing of its parent."""


def watched(command: list[str], parent_pid: int) -> list[str]:
    """``command`` run under FIRMWARE_WATCH for ``parent_pid``."""
    return ["bash", "-c", FIRMWARE_WATCH.format(poll=WATCH_POLL_S), "firmware-watch", str(parent_pid), *command]


class FirmwareRig:
    """The physics child and the firmware child of one flight (``start``, ``check``, ``stop``)."""

    def __init__(self, config: FirmwareConfig, sitl: list[str] | None = None, truth_transport=None):
        self.config = config
        # the ground station's end of the physics' truth link (config.truth_url), closed by stop()
        self.truth_transport = truth_transport
        self.build = firmware_build(config.firmware)
        self.workdir = Path(tempfile.mkdtemp(prefix=f"windback-{config.firmware}-"))
        self.physics_log = self.workdir / "physics.log"
        self.firmware_log = self.workdir / "firmware.log"
        self.physics_cmd = (sitl or sitl_command()) + config.physics_args() + ["--parent-pid", str(os.getpid())]
        self.firmware_cmd, self.firmware_env, self.firmware_cwd = self._firmware_command()
        self.procs: list[subprocess.Popen] = []
        self.returncode: int | None = None
        self.log_path = self.physics_log  # what SitlProcess users read
        self.command = self.physics_cmd + ["&&"] + self.firmware_cmd  # for report.json: both commands

    @property
    def proc(self) -> subprocess.Popen | None:
        """The physics child (report.json names its pid)."""
        return self.procs[0] if self.procs else None

    def _firmware_command(self) -> tuple[list[str], dict, Path]:
        env = dict(os.environ)
        if self.config.firmware == "px4":
            build_dir = self.build.parent
            work = self.workdir / "px4"
            work.mkdir()
            env["PX4_SIM_MODEL"] = PX4_SIM_MODEL
            env.pop("PX4_SIMULATOR", None)
            for name, value in read_param_file(PX4_PARAMS):
                env[f"PX4_PARAM_{name}"] = value
            cmd = [str(build_dir / "bin" / "px4"), "-d", "-w", str(work)]
            if self.config.instance:
                cmd += ["-i", str(self.config.instance)]
            return cmd + [str(build_dir / "etc")], env, work
        work = self.workdir / "ardupilot"
        work.mkdir()
        defaults = ",".join(str(p) for p in ardupilot_defaults(self.build))
        return [str(self.build), "--model", "JSON", "--speedup", "1", "--defaults", defaults, "-I0",
                "--home", f"{ARDUPILOT_HOME},0", ARDUPILOT_MOCAP_SERIAL], env, work

    def _spawn(self, cmd: list[str], log: Path, env=None, cwd=None) -> subprocess.Popen:
        fh = open(log, "wb")
        try:
            return subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=fh, stderr=subprocess.STDOUT,
                                    start_new_session=True, env=env, cwd=cwd)
        except OSError as exc:
            raise SitlError(f"cannot start {cmd[0]}: {exc.strerror or exc}") from None
        finally:
            fh.close()

    def start(self) -> "FirmwareRig":
        self.procs.append(self._spawn(self.physics_cmd, self.physics_log))
        self.procs.append(self._spawn(watched(self.firmware_cmd, os.getpid()), self.firmware_log,
                                      env=self.firmware_env, cwd=self.firmware_cwd))
        return self

    def alive(self) -> bool:
        return bool(self.procs) and all(p.poll() is None for p in self.procs)

    def check(self) -> None:
        """Raise SitlError (with the log's tail) if either child has exited."""
        for p, name, log in zip(self.procs, ("sitl --firmware", self.config.firmware), (self.physics_log,
                                                                                        self.firmware_log)):
            if p.poll() is not None:
                self.returncode = p.returncode
                raise SitlError(f"{name} exited with code {p.returncode}: {_tail(log) or '(no output)'}",
                                p.returncode)

    def log_tail(self, lines: int = LOG_TAIL_LINES) -> str:
        return f"physics: {_tail(self.physics_log, lines)} | firmware: {_tail(self.firmware_log, lines)}"

    def stop(self) -> int | None:
        """Stop the firmware first (it lands nothing: the flight is over or aborted), then the physics."""
        for p in reversed(self.procs):
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
                try:
                    p.wait(timeout=STOP_TIMEOUT_S)
                except subprocess.TimeoutExpired:
                    try:
                        os.killpg(p.pid, signal.SIGKILL)
                    except ProcessLookupError:
                        pass
                    p.wait(timeout=STOP_TIMEOUT_S)
        if self.truth_transport is not None:
            self.truth_transport.close()
        if self.procs:
            self.returncode = self.procs[0].returncode
        if self.config.firmware == "px4" and px4_instance_free(self.config.instance):
            n = self.config.instance
            for stale in (PX4_SOCK.format(n=n), PX4_LOCK.format(n=n)):   # what PX4 leaves behind
                try:
                    os.unlink(stale)
                except OSError:
                    pass
        return self.returncode

    def cleanup_log(self) -> None:
        shutil.rmtree(self.workdir, ignore_errors=True)

    def __enter__(self) -> "FirmwareRig":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def _tail(path: Path, lines: int = LOG_TAIL_LINES) -> str:
    try:
        text = path.read_text(errors="replace").strip().splitlines()
    except OSError:
        return ""
    return " | ".join(line.strip() for line in text[-lines:] if line.strip())
