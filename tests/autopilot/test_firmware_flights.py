"""`gcs fly --sitl` with real firmware on windback's physics: PX4 v1.17 (simulator_mavlink) and
ArduPilot Copter (JSON) fly the paper's jet, scaled to the Iris (missions/jet_*_firmware.yaml).

Skipped unless the build is named (``PX4_SITL_ROOTFS``, ``ARDUPILOT_SITL_BIN``) and ``unshare -n``
is permitted (autopilot_sitl). Here the ground station starts everything itself, as a user
would: ``gcs fly MISSION --sitl`` inside one private network namespace starts ``sitl --firmware``
and the firmware, flies, and stops both.

Asserted: the flight completes (the tracking stayed within the mission's safety bound of 1.5 m
all the way: safety aborts otherwise), the truth link reached the ground station (flight.csv
carries the true disturbance force, which only the physics knows, and the jet's is several
newtons on the outbound), the vehicle ends disarmed, and no firmware or physics process is left.
"""

from __future__ import annotations

import csv
import os
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from autopilot_sitl import ROOT, Flight, _is_running, ardupilot_or_skip, px4_or_skip
# the checks every autopilot's flight must pass, collected here with this module's flight
from autopilot_sitl import test_the_ground_station_saw_the_disarm, test_the_setpoints_never_stop_while_armed  # noqa: F401

pytestmark = pytest.mark.autopilot

GCS_TIMEOUT_S = {"px4": 200.0, "ardupilot": 300.0}
"""PX4: boot about 10 s, the flight about 57 s; ArduPilot: its EKF fuses the simulated Vicon within
seconds of boot, and it arms once its accelerometers have agreed for 10 s."""
MIN_OUTBOUND_TRUE_FORCE_N = 1.0
"""The jet's true force at the route crossing: about 1.8 N north on the Iris (docs/physics.md
"Worlds for the firmware airframe": 1.15 m/s^2 x 1.535 kg); a truth link that delivered nothing
or zeros stays below a newton."""


@pytest.fixture(scope="module", params=["px4", "ardupilot"])
def flight(request, tmp_path_factory):
    firmware = request.param
    env = dict(os.environ)
    if firmware == "px4":
        build = px4_or_skip(instance_zero=False)   # the rig takes a free PX4 instance itself
        env["PX4_SITL_ROOTFS"] = str(build.rootfs)
        binary = build.binary
    else:
        build = ardupilot_or_skip()
        env["ARDUPILOT_SITL_BIN"] = str(build.binary)
        binary = build.binary.resolve()
    tmp = tmp_path_factory.mktemp(f"firmware_{firmware}")
    run_dir = tmp / "run"
    mission = ROOT / "missions" / f"jet_{firmware}_firmware.yaml"
    gcs = (f"timeout --foreground -k 10 {int(GCS_TIMEOUT_S[firmware])} {shlex.quote(sys.executable)} -m "
           f"groundstation.app.cli fly {shlex.quote(str(mission))} --sitl --out {shlex.quote(str(run_dir))} "
           "--no-dashboard --return-mode map")
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p)
    # the rig makes its working directories under TMPDIR: ours, so that a firmware it left running
    # is told apart from any other flying on this machine (by its working directory)
    own_tmp = tmp / "tmp"
    own_tmp.mkdir()
    env["TMPDIR"] = str(own_tmp)
    done = subprocess.run(["unshare", "-n", "bash", "-c", f"ip link set lo up && cd {shlex.quote(str(ROOT))} && {gcs}"],
                          env=env, capture_output=True, text=True, timeout=GCS_TIMEOUT_S[firmware] + 60)
    left = _processes_of(binary, own_tmp)
    for pid in left:                   # the rig failed to stop its firmware: stop it, then fail below
        os.kill(pid, 9)
    f = Flight(done.returncode, run_dir, done.stdout + done.stderr, "", tmp)
    f.left_running = sorted(left)
    return f


def _processes_of(binary: Path, under: Path) -> set[int]:
    """Live processes of ``binary`` whose working directory lies under ``under``."""
    pids = set()
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and _is_running(int(entry.name), binary):
            try:
                cwd = Path(os.readlink(entry / "cwd"))
            except OSError:
                continue
            if cwd.is_relative_to(under):
                pids.add(int(entry.name))
    return pids


def test_the_firmware_flies_the_round_trip(flight):
    assert flight.returncode == 0, flight.describe()
    report = flight.report
    assert not report["aborted"], flight.describe()
    assert {"outbound", "return"} <= set(report["legs"]), report["legs"]
    assert report["sitl"]["command"][1:3] == ["--firmware", report["autopilot"]]


def test_the_truth_link_reached_the_ground_station(flight):
    with open(flight.run_dir / "flight.csv", newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r["phase"] == "outbound"]
    fd_n = [float(r["fd_true_n_n"]) for r in rows if r["fd_true_n_n"]]
    assert len(fd_n) > 0.9 * len(rows), "TRUE_FD missing on most outbound ticks"
    assert max(fd_n) > MIN_OUTBOUND_TRUE_FORCE_N, max(fd_n)


def test_nothing_is_left_running(flight):
    assert flight.left_running == [], f"firmware processes left: {flight.left_running}"
