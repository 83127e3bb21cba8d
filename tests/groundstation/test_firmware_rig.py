"""gcs fly --sitl with a firmware: the mission keys, what the rig would start and the errors when
a build is missing (the real firmwares fly in tests/autopilot, behind the ``autopilot`` marker)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from groundstation.app.firmware_rig import (ARDUPILOT_HOME, ARDUPILOT_MOCAP_SERIAL, ARDUPILOT_PARAMS, PX4_PARAMS, FirmwareConfig, FirmwareRig,
                                            ardupilot_defaults, firmware_build, read_param_file)
from groundstation.app.mission import MissionError, load_mission, mission_from_dict
from groundstation.app.sitl_process import SitlError

REPO = Path(__file__).resolve().parents[2]
FIRMWARE_MISSIONS = sorted((REPO / "missions").glob("*_firmware.yaml"))


def test_the_shipped_firmware_missions_load_and_name_their_firmware():
    assert {m.stem for m in FIRMWARE_MISSIONS} == {"jet_px4_firmware", "jet_ardupilot_firmware",
                                                   "complex_px4_firmware", "complex_ardupilot_firmware"}
    for path in FIRMWARE_MISSIONS:
        m = load_mission(path)
        assert m.sitl.firmware == m.autopilot and m.sitl.airframe == "iris"
        assert m.sitl.world.endswith("_iris")
        # the ground station's model is the airframe's: 1.535 kg, 4 x 5.84e-6 x 1100^2 N
        assert m.vehicle.mass_kg == 1.535 and m.vehicle.max_thrust_n == pytest.approx(28.27, abs=0.01)


def _mission(**sitl):
    return {"name": "fw", "autopilot": sitl.pop("autopilot", "px4"), "sitl": sitl,
            "route": {"a_ned_m": [0, -1, -1], "b_ned_m": [0, 1, -1]}}


def test_a_firmware_must_match_the_autopilot_profile():
    with pytest.raises(MissionError, match=r"sitl\.firmware: ardupilot firmware is flown with autopilot: ardupilot"):
        mission_from_dict(_mission(firmware="ardupilot", autopilot="px4"))
    with pytest.raises(MissionError, match=r"sitl\.firmware: must be one of px4, ardupilot"):
        mission_from_dict(_mission(firmware="betaflight"))
    assert mission_from_dict(_mission(firmware="px4")).sitl.firmware == "px4"
    assert mission_from_dict(_mission()).sitl.firmware is None


def test_missing_builds_are_named_with_their_variable(tmp_path):
    with pytest.raises(SitlError, match="needs PX4_SITL_ROOTFS"):
        firmware_build("px4", {})
    with pytest.raises(SitlError, match=r"PX4_SITL_ROOTFS=.*no \.\./bin/px4"):
        firmware_build("px4", {"PX4_SITL_ROOTFS": str(tmp_path)})
    with pytest.raises(SitlError, match="needs ARDUPILOT_SITL_BIN"):
        firmware_build("ardupilot", {})
    with pytest.raises(SitlError, match="not an executable file"):
        firmware_build("ardupilot", {"ARDUPILOT_SITL_BIN": str(tmp_path / "arducopter")})


def _fake_px4_build(tmp_path: Path) -> Path:
    build = tmp_path / "build" / "px4_sitl_default"
    (build / "bin").mkdir(parents=True)
    (build / "etc").mkdir()
    (build / "rootfs").mkdir()
    px4 = build / "bin" / "px4"
    px4.write_text("#!/bin/sh\nexit 0\n")
    px4.chmod(0o755)
    return build / "rootfs"


def test_px4_is_started_in_a_fresh_directory_with_windbacks_parameters(tmp_path, monkeypatch):
    rootfs = _fake_px4_build(tmp_path)
    monkeypatch.setenv("PX4_SITL_ROOTFS", str(rootfs))
    cfg = FirmwareConfig("px4", "jet_iris", 3, (0.0, -2.5), "udpout:127.0.0.1:14601")
    rig = FirmwareRig(cfg, sitl=["sitl"])
    try:
        cmd, env, cwd = rig.firmware_cmd, rig.firmware_env, rig.firmware_cwd
        assert cmd[:4] == [str(rootfs.parent / "bin" / "px4"), "-d", "-w", str(cwd)]
        assert cmd[4] == str(rootfs.parent / "etc") and cwd.is_dir() and not any(cwd.iterdir())
        assert env["PX4_SIM_MODEL"] == "none_iris" and "PX4_SIMULATOR" not in env
        # every parameter of the file reaches PX4 through its rcS override, PX4_PARAM_<name>
        params = read_param_file(PX4_PARAMS)
        assert dict(params)["EKF2_EV_CTRL"] == "11"
        for name, value in params:
            assert env[f"PX4_PARAM_{name}"] == value
        assert rig.physics_cmd[:3] == ["sitl", "--firmware", "px4"]
        assert "--truth-url" in rig.physics_cmd and "udpout:127.0.0.1:14601" in rig.physics_cmd
        assert "--spawn=0,-2.5" in rig.physics_cmd and "--parent-pid" in rig.physics_cmd
    finally:
        rig.cleanup_log()
    assert not rig.workdir.exists()


def test_ardupilot_takes_its_own_defaults_then_windbacks(tmp_path, monkeypatch):
    tree = tmp_path / "ardupilot"
    binary = tree / "build" / "sitl" / "bin" / "arducopter"
    binary.parent.mkdir(parents=True)
    binary.write_text("#!/bin/sh\nexit 0\n")
    binary.chmod(0o755)
    with pytest.raises(SitlError, match="copter.parm"):
        ardupilot_defaults(binary)
    params = tree / "Tools" / "autotest" / "default_params"
    params.mkdir(parents=True)
    for name in ("copter.parm", "copter-X.parm"):
        (params / name).write_text("FRAME_CLASS 1\n")
    assert ardupilot_defaults(binary) == [params / "copter.parm", params / "copter-X.parm", ARDUPILOT_PARAMS]
    monkeypatch.setenv("ARDUPILOT_SITL_BIN", str(binary))
    rig = FirmwareRig(FirmwareConfig("ardupilot", "jet_iris", 1, (0.0, 0.0), "udpout:127.0.0.1:1"), sitl=["sitl"])
    try:
        assert rig.firmware_cmd[:5] == [str(binary), "--model", "JSON", "--speedup", "1"]
        assert "-I0" in rig.firmware_cmd and str(ARDUPILOT_PARAMS) in rig.firmware_cmd[6]
        # the same home for both: the physics sets ArduPilot's EKF origin there (its frame is the world's)
        i = rig.firmware_cmd.index("--home")
        assert rig.firmware_cmd[i + 1] == f"{ARDUPILOT_HOME},0"
        assert f"--home={ARDUPILOT_HOME}" in rig.physics_cmd
        # localised by ArduPilot's simulated motion capture, as the paper's rig
        assert ARDUPILOT_MOCAP_SERIAL in rig.firmware_cmd   # the parameters that fuse it: next test
    finally:
        rig.cleanup_log()


def test_parameter_files_parse_and_bad_lines_are_named(tmp_path):
    assert read_param_file(ARDUPILOT_PARAMS) == [
        ("MOT_BAT_VOLT_MAX", "0"), ("VISO_TYPE", "2"), ("SERIAL5_PROTOCOL", "2"), ("EK3_SRC1_POSXY", "6"),
        ("EK3_SRC1_VELXY", "6"), ("EK3_SRC1_POSZ", "6"), ("EK3_SRC1_VELZ", "6"), ("EK3_SRC1_YAW", "6")]
    bad = tmp_path / "bad.params"
    bad.write_text("# comment\nEKF2_EV_CTRL 11\nBROKEN\n")
    with pytest.raises(SitlError, match=r"bad.params:3: expected NAME VALUE"):
        read_param_file(bad)
    bad.write_text("EKF2_EV_CTRL eleven\n")
    with pytest.raises(SitlError, match=r"bad.params:1: EKF2_EV_CTRL: the value must be a number"):
        read_param_file(bad)


def test_lockstep_is_refused_with_a_firmware(tmp_path):
    from groundstation.app.flight import FlyOptions, fly
    m = load_mission(REPO / "missions" / "jet_px4_firmware.yaml")
    with pytest.raises(SitlError, match="--lockstep flies windback's own autopilot"):
        fly(m, FlyOptions(sitl=True, lockstep=True, out_dir=tmp_path / "run", quiet=True, dashboard=False))


def test_the_firmware_watch_stops_the_firmware_when_the_ground_station_dies(tmp_path):
    """A firmware knows nothing of its parent: the watch stops it once the ground station's
    process is gone, even after a SIGKILL that left no time to stop anything."""
    import signal
    import subprocess
    import time
    from groundstation.app.firmware_rig import WATCH_POLL_S, watched

    gcs = subprocess.Popen(["sleep", "60"])                 # stands in for the ground station
    pid_file = tmp_path / "fw.pid"
    fw = subprocess.Popen(watched(["bash", "-c", f"echo $$ > {pid_file}; exec sleep 60"], gcs.pid))
    deadline = time.monotonic() + 5.0
    while not pid_file.exists() or not pid_file.read_text().strip():
        assert time.monotonic() < deadline
        time.sleep(0.02)
    firmware_pid = int(pid_file.read_text())
    gcs.send_signal(signal.SIGKILL)
    gcs.wait()
    fw.wait(timeout=10 * WATCH_POLL_S)                      # the watch ended ...
    with pytest.raises(ProcessLookupError):                 # ... and took the firmware with it
        for _ in range(50):
            os.kill(firmware_pid, 0)
            time.sleep(0.05)


def test_a_second_px4_takes_the_next_instance_and_its_ports(tmp_path, monkeypatch):
    """PX4's instance lock is a fixed path shared by every namespace: with instance 0 held by a
    running PX4, the rig flies instance 1, whose simulator port, API port and system id shift."""
    import fcntl
    from groundstation.app import firmware_rig as fr

    monkeypatch.setattr(fr, "PX4_LOCK", str(tmp_path / "px4_lock-{n}"))
    assert fr.free_px4_instance() == 0                     # no lock file: free
    (tmp_path / "px4_lock-0").write_text("")
    assert fr.free_px4_instance() == 0                     # a stale file holds no lock
    fd = os.open(tmp_path / "px4_lock-0", os.O_RDWR)
    try:
        fcntl.lockf(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)     # as a running PX4 holds it ...
        held = subprocess_free(tmp_path)                   # ... seen from another process
    finally:
        os.close(fd)
    assert held == 1
    assert fr.px4_connection("udpin:127.0.0.1:14540", 1) == "udpin:127.0.0.1:14541"
    assert fr.px4_connection("udpin:0.0.0.0:14540", 0) == "udpin:0.0.0.0:14540"
    assert fr.px4_connection("udpin:127.0.0.1:15000", 2) == "udpin:127.0.0.1:15000"   # the user's own
    args = FirmwareConfig("px4", "still", 1, (0.0, 0.0), "udpout:127.0.0.1:1", instance=1).physics_args()
    assert args[args.index("--firmware-url") + 1] == "tcp:127.0.0.1:4561"
    assert args[args.index("--truth-sysid") + 1] == "2"


def subprocess_free(tmp_path) -> int:
    """free_px4_instance() in a child process (fcntl locks do not conflict within one process)."""
    import subprocess
    import sys
    code = ("import groundstation.app.firmware_rig as fr; "
            f"fr.PX4_LOCK = {str(tmp_path / 'px4_lock-{n}')!r}; print(fr.free_px4_instance())")
    return int(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout)
