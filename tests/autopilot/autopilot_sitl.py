"""Flying a real autopilot's SITL build with ``gcs fly``, inside a private network namespace.

PX4 and ArduPilot SITL bind every network interface. A test therefore never starts one in the
machine's own network: it writes a small launcher (``launch.sh``) into its working directory and
runs it as ``unshare -n bash launch.sh``. In that namespace the only interface is a loopback of
its own; the launcher brings it up, starts the autopilot in the background (its PID in
``autopilot.pid``), flies ``gcs fly`` from this checkout against it (bounded by ``timeout``) and
stops the autopilot again. Whatever happens to the launcher, :func:`fly` stops the autopilot by
its own PID afterwards and removes the files PX4 leaves behind.

Builds are found through the environment (docs/autopilot.md "Real autopilots"):

- ``PX4_SITL_ROOTFS``: PX4's ``build/px4_sitl_default/rootfs`` (the binary is ``../bin/px4`` from it);
- ``ARDUPILOT_SITL_BIN``: ArduPilot's ``build/sitl/bin/arducopter``; its defaults file is
  ``../../../Tools/autotest/default_params/copter.parm`` from the binary's directory, or
  ``ARDUPILOT_DEFAULTS``.

Every ``*_or_skip`` function skips the calling test with the reason when something is missing.
"""

from __future__ import annotations

import json
import os
import shlex
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]

PX4_LOCK_FILE = Path("/tmp/px4_lock-0")
"""PX4's instance lock, a fixed path in PX4 (platforms/posix/src/px4/common/main.cpp,
LOCK_FILE_PATH): one PX4 instance 0 per machine, whatever network namespace it runs in."""
PX4_SOCK_FILE = Path("/tmp/px4-sock-0")
"""PX4's command socket, a fixed path too (px4_daemon/sock_protocol.cpp); PX4 leaves it behind."""

RUN_FILES = ("flight.csv", "map.npz", "telemetry.tlog", "report.json",
             "plots/error.png", "plots/force.png", "plots/topview.png")
"""What every run directory holds, completed or aborted (DESIGN "What a flight writes")."""

MAX_SETPOINT_GAP_S = 0.1
"""Longest wall time allowed between two setpoints while armed, s. The ground station sends one
every 20 ms tick; flights against both autopilots without a stall show at most 30 ms. Five ticks
without one means its loop stopped and the vehicle flew on a stale attitude and thrust (PX4
fails safe after COM_OF_LOSS_T = 1 s, ArduPilot levels after GUID_TIMEOUT = 3 s)."""

STOP_GRACE_S = 10.0
"""Seconds an autopilot is given to exit on SIGTERM before it is killed."""


# -- what the machine offers -------------------------------------------------------------------
@lru_cache(maxsize=None)
def namespace_problem() -> str | None:
    """Why the tests cannot make a private network namespace here, or None when they can."""
    for tool, what in (("unshare", "util-linux's unshare"),
                       ("ip", "iproute2's ip (brings up the namespace's loopback)")):
        if shutil.which(tool) is None:
            return f"{what} is not installed"
    try:
        done = subprocess.run(["unshare", "-n", "true"], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"`unshare -n true` failed: {exc}"
    if done.returncode != 0:
        return (f"`unshare -n` is not permitted here (exit {done.returncode}: {done.stderr.strip()}); "
                "the autopilots bind every interface and are run only in a private network namespace")
    return None


def namespace_or_skip() -> None:
    problem = namespace_problem()
    if problem:
        pytest.skip(problem)


@dataclass(frozen=True)
class Px4Build:
    rootfs: Path
    binary: Path
    etc: Path


@dataclass(frozen=True)
class ArduPilotBuild:
    binary: Path
    defaults: Path


def px4_or_skip(instance_zero: bool = True) -> Px4Build:
    """The PX4 SITL build named by ``PX4_SITL_ROOTFS``; skips when it is unset or incomplete,
    when namespaces are not permitted, or (``instance_zero``: the test starts PX4 itself as
    instance 0) when another PX4 instance 0 is running."""
    value = os.environ.get("PX4_SITL_ROOTFS")
    if not value:
        pytest.skip("PX4_SITL_ROOTFS is not set (a PX4 v1.17 build's build/px4_sitl_default/rootfs directory)")
    rootfs = Path(value).absolute()
    if not rootfs.is_dir():
        pytest.skip(f"PX4_SITL_ROOTFS={value}: no such directory")
    binary = (rootfs / ".." / "bin" / "px4").resolve()
    if not os.access(binary, os.X_OK):
        pytest.skip(f"PX4_SITL_ROOTFS={value}: no executable ../bin/px4 beside it")
    etc = (rootfs / "etc").resolve()
    if not (etc / "init.d-posix" / "rcS").is_file():
        pytest.skip(f"PX4_SITL_ROOTFS={value}: no etc/init.d-posix/rcS in it (not a px4_sitl_default rootfs)")
    namespace_or_skip()
    if instance_zero and px4_lock_held():
        pytest.skip(f"another PX4 instance is running (it holds {PX4_LOCK_FILE}); PX4 SITL runs one "
                    "instance 0 per machine")
    return Px4Build(rootfs, binary, etc)


def ardupilot_or_skip() -> ArduPilotBuild:
    """The ArduPilot Copter SITL build named by ``ARDUPILOT_SITL_BIN`` (and its defaults file);
    skips when either is missing or namespaces are not permitted."""
    value = os.environ.get("ARDUPILOT_SITL_BIN")
    if not value:
        pytest.skip("ARDUPILOT_SITL_BIN is not set (an ArduPilot build's build/sitl/bin/arducopter)")
    binary = Path(value).absolute()
    if not (binary.is_file() and os.access(binary, os.X_OK)):
        pytest.skip(f"ARDUPILOT_SITL_BIN={value}: no such executable")
    given = os.environ.get("ARDUPILOT_DEFAULTS")
    checkout = binary.parent / ".." / ".." / ".."  # build/sitl/bin -> the ArduPilot checkout
    defaults = (Path(given).absolute() if given else
                (checkout / "Tools" / "autotest" / "default_params" / "copter.parm").resolve())
    if not defaults.is_file():
        pytest.skip(f"no ArduPilot defaults file {defaults} (set ARDUPILOT_DEFAULTS to copter.parm)")
    namespace_or_skip()
    return ArduPilotBuild(binary, defaults)


def px4_lock_held() -> bool:
    """Whether a running PX4 holds instance 0's lock (the ground station's own check)."""
    from groundstation.app.firmware_rig import px4_instance_free
    return not px4_instance_free(0)


def remove_px4_leftovers() -> None:
    """Remove PX4's lock file and command socket, unless a running PX4 still holds the lock."""
    if px4_lock_held():
        return
    for path in (PX4_SOCK_FILE, PX4_LOCK_FILE):
        try:
            path.unlink()
        except FileNotFoundError:
            pass


# -- one flight --------------------------------------------------------------------------------
@dataclass
class Flight:
    """What one ``gcs fly`` against a real autopilot left: its exit code (None: it never
    finished), the run directory, the gcs output and the autopilot's output."""

    returncode: int | None
    run_dir: Path
    gcs_log: str
    autopilot_log: str
    workdir: Path

    @property
    def report(self) -> dict:
        return json.loads((self.run_dir / "report.json").read_text())

    def describe(self, tail: int = 40) -> str:
        """The end of both logs, for an assertion message."""
        gcs = "\n".join(self.gcs_log.splitlines()[-tail:])
        ap = "\n".join(self.autopilot_log.splitlines()[-tail:])
        return f"gcs exit {self.returncode}\n--- gcs ---\n{gcs}\n--- autopilot ---\n{ap}"


def write_mission(path: Path, mission: dict) -> Path:
    path.write_text(yaml.safe_dump(mission, sort_keys=False))
    return path


LAUNCHER = """\
#!/bin/bash
# Run as `unshare -n bash launch.sh`: a private network namespace whose only interface is its
# own loopback. Starts the autopilot, flies gcs against it, stops the autopilot.
set -u
ip link set lo up || exit 90
cd {workdir} || exit 91
{autopilot_env} {autopilot} > autopilot.log 2>&1 < /dev/null &
AP=$!
echo "$AP" > autopilot.pid
stop_autopilot() {{
    kill -TERM "$AP" 2>/dev/null
    for _ in $(seq {stop_polls}); do kill -0 "$AP" 2>/dev/null || break; sleep 0.25; done
    kill -KILL "$AP" 2>/dev/null
    wait "$AP" 2>/dev/null
}}
trap stop_autopilot EXIT
{wait_for_port}
cd {root} || exit 92
timeout --foreground -k 10 {gcs_timeout_s} {python} -m groundstation.app.cli fly {mission} \\
    --out {run_dir} --no-dashboard {gcs_args} > {workdir}/gcs.log 2>&1 < /dev/null
echo $? > {workdir}/gcs.rc
"""

WAIT_FOR_TCP_PORT = """\
# wait until the autopilot listens (without connecting: ArduPilot boots on its first client)
for _ in $(seq 200); do grep -q ':{port:04X} 00000000:0000 0A' /proc/net/tcp && break; sleep 0.05; done"""


def fly(workdir: Path, autopilot: list[str], mission: Path, *, autopilot_env: dict[str, str] | None = None,
        gcs_args: tuple[str, ...] = (), gcs_timeout_s: float = 240.0, wait_tcp_port: int | None = None,
        after=None) -> Flight:
    """Start ``autopilot`` (argv; working directory ``workdir``) and ``gcs fly mission`` inside
    one private network namespace; returns when gcs has finished and the autopilot is stopped.

    ``wait_tcp_port``: start gcs only once the autopilot listens on this TCP port. ``after`` is
    called once everything of the flight is stopped (e.g. to remove the autopilot's lock files).
    """
    workdir.mkdir(parents=True, exist_ok=True)
    run_dir = workdir / "run"
    script = workdir / "launch.sh"
    env_words = " ".join(f"{k}={shlex.quote(v)}" for k, v in (autopilot_env or {}).items())
    script.write_text(LAUNCHER.format(
        workdir=shlex.quote(str(workdir)), root=shlex.quote(str(ROOT)),
        autopilot_env=f"env {env_words}" if env_words else "", autopilot=shlex.join(autopilot),
        stop_polls=int(STOP_GRACE_S / 0.25),
        wait_for_port=WAIT_FOR_TCP_PORT.format(port=wait_tcp_port) if wait_tcp_port else "",
        gcs_timeout_s=int(gcs_timeout_s), python=shlex.quote(sys.executable), mission=shlex.quote(str(mission)),
        run_dir=shlex.quote(str(run_dir)), gcs_args=shlex.join(gcs_args)))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p))
    with open(workdir / "launch.log", "wb") as launch_log:
        proc = subprocess.Popen(["unshare", "-n", "bash", str(script)], cwd=workdir, env=env,
                                start_new_session=True, stdout=launch_log, stderr=subprocess.STDOUT)
    try:
        try:
            proc.wait(timeout=gcs_timeout_s + 2 * STOP_GRACE_S + 20.0)
        except subprocess.TimeoutExpired:
            pass
    finally:
        _stop(proc, workdir / "autopilot.pid", Path(autopilot[0]).resolve())
        if after is not None:
            after()
    rc_file = workdir / "gcs.rc"
    returncode = int(rc_file.read_text()) if rc_file.exists() else None
    return Flight(returncode, run_dir, _read(workdir / "gcs.log"), _read(workdir / "autopilot.log"), workdir)


def _read(path: Path) -> str:
    return path.read_text(errors="replace") if path.exists() else ""


def _stop(proc: subprocess.Popen, pid_file: Path, binary: Path) -> None:
    """Stop the launcher's process group (launcher, timeout, gcs) and the autopilot, each by its id."""
    if proc.poll() is None:
        for sig, grace in ((signal.SIGTERM, STOP_GRACE_S), (signal.SIGKILL, 5.0)):
            try:
                os.killpg(proc.pid, sig)
            except ProcessLookupError:
                break
            try:
                proc.wait(timeout=grace)
                break
            except subprocess.TimeoutExpired:
                continue
    try:
        pid = int(pid_file.read_text())
    except (OSError, ValueError):
        return
    for sig in (signal.SIGTERM, signal.SIGKILL):
        if not _is_running(pid, binary):
            return
        os.kill(pid, sig)
        deadline = time.monotonic() + STOP_GRACE_S
        while time.monotonic() < deadline and _is_running(pid, binary):
            time.sleep(0.1)


def _is_running(pid: int, binary: Path) -> bool:
    """Whether ``pid`` is still a live process of ``binary`` (not a zombie, not a reused PID)."""
    try:
        if Path(os.readlink(f"/proc/{pid}/exe")).resolve() != binary:
            return False
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


# -- reading a flight --------------------------------------------------------------------------
def vehicle_messages(tlog: Path, types: tuple[str, ...]) -> list:
    """The vehicle's messages of ``types`` in a telemetry.tlog, in order (``_timestamp``: wall s).

    The tlog also holds what the ground station sent (system 255, groundstation.link.connection
    GCS_SYSTEM_ID); only messages from the vehicle's autopilot (component 1 of another system)
    are kept."""
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(tlog), dialect="all")
    found = []
    while True:
        msg = log.recv_match(type=list(types))
        if msg is None:
            break
        if msg.get_srcSystem() != 255 and msg.get_srcComponent() == 1:
            found.append(msg)
    return found


def ends_armed(tlog: Path) -> bool:
    """Whether the vehicle was still armed when the tlog ends: its last word on it, a HEARTBEAT's
    armed flag or an accepted COMPONENT_ARM_DISARM (the ground station stops at the ACK of its
    disarm, before the next 1 Hz HEARTBEAT could say so)."""
    from pymavlink import mavutil
    from pymavlink.dialects.v20 import all as mavlink2

    arm = mavlink2.MAV_CMD_COMPONENT_ARM_DISARM
    log = mavutil.mavlink_connection(str(tlog), dialect="all")
    armed = None
    asked = None  # param1 of the ground station's latest ARM_DISARM
    while True:
        msg = log.recv_match(type=["HEARTBEAT", "COMMAND_LONG", "COMMAND_ACK"])
        if msg is None:
            break
        kind = msg.get_type()
        if kind == "COMMAND_LONG" and msg.get_srcSystem() == 255 and msg.command == arm:
            asked = msg.param1
        elif msg.get_srcSystem() == 255 or msg.get_srcComponent() != 1:
            continue
        elif kind == "HEARTBEAT" and msg.autopilot != mavlink2.MAV_AUTOPILOT_INVALID:
            armed = bool(msg.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
        elif kind == "COMMAND_ACK" and msg.command == arm and asked is not None \
                and msg.result == mavlink2.MAV_RESULT_ACCEPTED:
            armed = asked > 0.5
    assert armed is not None, f"no HEARTBEAT from the vehicle in {tlog}"
    return armed


def longest_setpoint_gap(tlog: Path) -> tuple[float, float]:
    """The longest wall-time gap between two SET_ATTITUDE_TARGET the ground station sent while
    the vehicle was armed (from the ACK of its arming to the end of the tlog), and when it began
    (wall s after that ACK)."""
    from pymavlink import mavutil
    from pymavlink.dialects.v20 import all as mavlink2

    log = mavutil.mavlink_connection(str(tlog), dialect="all")
    armed_at = prev = None
    asked = None
    gap = (0.0, 0.0)
    while True:
        msg = log.recv_match(type=["SET_ATTITUDE_TARGET", "COMMAND_LONG", "COMMAND_ACK"])
        if msg is None:
            break
        kind = msg.get_type()
        if kind == "COMMAND_LONG" and msg.get_srcSystem() == 255 \
                and msg.command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
            asked = msg.param1
        elif kind == "COMMAND_ACK" and msg.get_srcSystem() != 255 and armed_at is None \
                and msg.command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM and asked == 1.0 \
                and msg.result == mavlink2.MAV_RESULT_ACCEPTED:
            armed_at = msg._timestamp
        elif kind == "SET_ATTITUDE_TARGET" and msg.get_srcSystem() == 255 and armed_at is not None:
            if prev is not None and msg._timestamp - prev > gap[0]:
                gap = (msg._timestamp - prev, prev - armed_at)
            prev = msg._timestamp
    assert armed_at is not None, f"no accepted arming in {tlog}"
    return gap


def phase_rows(run_dir: Path) -> list[dict]:
    import csv

    with open(run_dir / "flight.csv", newline="") as fh:
        return list(csv.DictReader(fh))


# -- checks every autopilot's flight must pass (each test module imports them; pytest collects
# them there, with that module's ``flight`` fixture) ------------------------------------------
LAG_RANGE_S = (0.1, 0.5)
"""Plausible thrust-direction response lags, s: windback's SITL 0.11 s, PX4 SIH and ArduPilot
SITL 0.15-0.28 s as measured (docs/control.md "The vehicle's response lag")."""


def test_the_ground_station_saw_the_disarm(flight):
    """The ground station does not leave before the vehicle is disarmed (telemetry.tlog)."""
    assert not ends_armed(flight.run_dir / "telemetry.tlog"), flight.describe()


def test_the_setpoints_never_stop_while_armed(flight):
    gap_s, at_s = longest_setpoint_gap(flight.run_dir / "telemetry.tlog")
    assert gap_s <= MAX_SETPOINT_GAP_S, (f"no setpoint for {gap_s:.2f} s from {at_s:.1f} s after the arming "
                                         f"ACK\n{flight.describe()}")


def test_the_response_lag_is_identified_in_flight(flight):
    """Identified when the return begins (from take-off, outbound and hold): a flight that safety
    aborted before the return has none, the known failure of PX4's tracking target."""
    import pytest

    report = flight.report
    lag = report["response_lag"]
    if "return" not in report["legs"]:
        assert lag["identified_lag_s"] is None, lag
        pytest.xfail(f"aborted before the return, where the lag is identified ({report['abort_reason']})")
    assert lag["identified_lag_s"] is not None, lag
    assert LAG_RANGE_S[0] <= lag["identified_lag_s"] <= LAG_RANGE_S[1], lag
    assert lag["acc_lead_source"].startswith("identified ") and "in flight" in lag["acc_lead_source"], lag


ISSUE_FLIGHT = {
    "takeoff_altitude_m": 2.0,
    "route": {"a_ned_m": [0.0, -2.0, -2.0], "b_ned_m": [0.0, 2.0, -2.0]},
    "outbound": {"speed_m_s": 0.3},
    "hold_at_b_s": 2.0,
    "return": {"speed_m_s": 1.5, "mode": "map"},
}
"""Issue 10's round trip for both autopilots: take-off to 2 m, 4 m at 2 m altitude, 0.3 m/s out,
1.5 m/s back. Each test module adds its connection, autopilot and vehicle."""
TARGET_OUTBOUND_RMSE_M = 0.03
"""Issue 10's targets for both autopilots, m."""
TARGET_RETURN_RMSE_M = 0.05
