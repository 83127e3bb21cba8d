"""The SITL child of ``gcs fly --sitl``: the command it is started with, free ports, that it is
always stopped, and the error naming a child that exited early. A tiny Python program stands in
for ``sitl``; waiting is bounded polling, never a fixed sleep."""

from __future__ import annotations

import dataclasses
import os
import signal
import socket
import subprocess
import sys
import time

import pytest

from groundstation.app import sitl_process
from groundstation.app.sitl_process import SitlConfig, SitlError, SitlProcess, reserve_udp_port, sitl_command

WAIT_S = 10.0
"""Longest a test waits for the stand-in child to get somewhere (it takes milliseconds)."""

CONFIG = SitlConfig(world="jet", seed=3, api_url="udpout:127.0.0.1:14601", gcs_url="udpout:127.0.0.1:14602",
                    spawn_ned_m=(-0.5, 1.25))


def child(code: str) -> list[str]:
    """A stand-in for ``sitl``: runs ``code`` (the SITL's arguments follow in sys.argv[1:])."""
    return [sys.executable, "-c", code]


def wait_for(predicate, timeout_s: float = WAIT_S) -> bool:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


# -- the command --------------------------------------------------------------------------------
def test_arguments_name_world_seed_links_and_spawn():
    assert CONFIG.args() == ["--world", "jet", "--seed", "3", "--api-url", "udpout:127.0.0.1:14601",
                             "--gcs-url", "udpout:127.0.0.1:14602", "--spawn=-0.5,1.25"]  # "=": N may be negative


def test_lockstep_and_signing_key_are_passed_on():
    cfg = SitlConfig("still", 0, "udpout:127.0.0.1:1", "none", (0.0, 0.0), lockstep=True,
                     signing_key_file="/keys/k.hex")
    assert cfg.args()[-3:] == ["--lockstep", "--signing-key-file", "/keys/k.hex"]


def test_the_command_is_the_program_then_the_arguments_then_our_pid():
    watch = ["--parent-pid", str(os.getpid())]  # the child stops when we are gone
    assert SitlProcess(CONFIG, ["my-sitl", "--fast"]).command == ["my-sitl", "--fast"] + CONFIG.args() + watch
    assert SitlProcess(CONFIG).command == sitl_command() + CONFIG.args() + watch


def test_sitl_is_found_beside_python_then_on_path_then_run_as_a_module(tmp_path, monkeypatch):
    bin_dir, elsewhere = tmp_path / "venv" / "bin", tmp_path / "elsewhere"
    bin_dir.mkdir(parents=True)
    elsewhere.mkdir()
    monkeypatch.setattr(sys, "executable", str(bin_dir / "python"))
    monkeypatch.setenv("PATH", str(elsewhere))
    assert sitl_command() == [str(bin_dir / "python"), "-m", "sitl_vehicle.wire.cli"]
    on_path = elsewhere / "sitl"
    on_path.write_text("#!/bin/sh\n")
    on_path.chmod(0o755)
    assert sitl_command() == [str(on_path)]
    beside = bin_dir / "sitl"
    beside.write_text("#!/bin/sh\n")
    beside.chmod(0o755)
    assert sitl_command() == [str(beside)]


def test_a_reserved_port_stays_taken_until_the_child_is_stopped():
    """The SITL's GCS link goes to a port the flight holds: a looked-up port, released, can be
    handed to another flight's bind(0) and so receive this vehicle's stream."""
    held = reserve_udp_port()
    port = held.getsockname()[1]
    other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    with pytest.raises(OSError):
        other.bind(("127.0.0.1", port))
    sitl = SitlProcess(SitlConfig(world="still", seed=0, api_url="udpout:127.0.0.1:9", gcs_url=f"udpout:127.0.0.1:{port}",
                                  spawn_ned_m=(0.0, 0.0)), command=[sys.executable, "-c", "pass"])
    sitl.reserved.append(held)
    sitl.start()
    sitl.stop()
    sitl.cleanup_log()
    assert held.fileno() == -1 and sitl.reserved == []      # released with the child
    other.bind(("127.0.0.1", port))
    other.close()


# -- running and stopping -----------------------------------------------------------------------
def test_the_child_gets_the_arguments_and_its_output_goes_to_the_log(tmp_path):
    log = tmp_path / "sitl.log"
    with SitlProcess(CONFIG, child("import sys; print(' '.join(sys.argv[1:]), flush=True)"), log) as sitl:
        assert wait_for(lambda: not sitl.alive())
    assert log.read_text().split() == CONFIG.args() + ["--parent-pid", str(os.getpid())]


def test_leaving_the_with_block_stops_a_running_child():
    with SitlProcess(CONFIG, child("import time; time.sleep(60)")) as sitl:
        assert sitl.alive()
        pid = sitl.proc.pid
    assert not sitl.alive() and sitl.returncode == -signal.SIGTERM
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)  # reaped: no such process
    sitl.cleanup_log()


def test_an_error_in_the_with_block_still_stops_the_child():
    with pytest.raises(RuntimeError, match="the flight failed"):
        with SitlProcess(CONFIG, child("import time; time.sleep(60)")) as sitl:
            raise RuntimeError("the flight failed")
    assert not sitl.alive() and sitl.returncode == -signal.SIGTERM
    sitl.cleanup_log()


def test_a_child_that_ignores_sigterm_is_killed(tmp_path, monkeypatch):
    monkeypatch.setattr(sitl_process, "STOP_TIMEOUT_S", 0.2)
    log = tmp_path / "sitl.log"
    code = ("import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); print('ready', flush=True); "
            "time.sleep(60)")
    sitl = SitlProcess(CONFIG, child(code), log).start()
    try:
        assert wait_for(lambda: "ready" in log.read_text())
    finally:
        code = sitl.stop()
    assert code == -signal.SIGKILL and not sitl.alive()


def test_stop_before_start_and_twice_is_harmless():
    sitl = SitlProcess(CONFIG, child("pass"))
    assert sitl.stop() is None
    sitl.start()
    assert sitl.stop() is not None
    assert sitl.stop() == sitl.returncode
    sitl.cleanup_log()


def test_a_child_that_exits_early_raises_with_its_code_and_last_lines(tmp_path):
    log = tmp_path / "sitl.log"
    code = "import sys; print('loading world nowhere'); print('sitl: --world: unknown world', flush=True); sys.exit(2)"
    sitl = SitlProcess(CONFIG, child(code), log).start()
    try:
        assert wait_for(lambda: not sitl.alive())
        with pytest.raises(SitlError, match=r"sitl exited with code 2: loading world nowhere \| sitl: --world: "
                                            r"unknown world") as info:
            sitl.check()
    finally:
        sitl.stop()
    assert info.value.returncode == 2 and sitl.returncode == 2


def test_check_is_quiet_while_the_child_runs():
    with SitlProcess(CONFIG, child("import time; time.sleep(60)")) as sitl:
        sitl.check()
    sitl.cleanup_log()


def test_a_program_that_cannot_start_is_a_sitl_error(tmp_path):
    with pytest.raises(SitlError, match=r"cannot start sitl \(.*no-such-sitl"):
        SitlProcess(CONFIG, [str(tmp_path / "no-such-sitl")], tmp_path / "sitl.log").start()


def test_the_log_tail_is_the_last_lines_that_are_not_blank(tmp_path):
    log = tmp_path / "sitl.log"
    log.write_text("".join(f"line {i}\n\n" for i in range(12)))
    sitl = SitlProcess(CONFIG, child("pass"), log)
    assert sitl.log_tail(3) == "line 10 | line 11"  # the last 3 lines, one of them blank
    assert sitl.log_tail(6) == "line 9 | line 10 | line 11"
    assert SitlProcess(CONFIG, child("pass"), tmp_path / "missing.log").log_tail() == ""


def test_only_a_log_of_its_own_is_removed(tmp_path):
    own = SitlProcess(CONFIG, child("pass"))
    assert own.log_path.exists()
    own.cleanup_log()
    assert not own.log_path.exists()
    given = tmp_path / "keep.log"
    given.write_text("x")
    SitlProcess(CONFIG, child("pass"), given).cleanup_log()
    assert given.exists()


def test_the_child_has_its_own_session():
    """Ctrl-C in the terminal reaches the ground station only; it stops the child itself."""
    with SitlProcess(CONFIG, child("import time; time.sleep(60)")) as sitl:
        assert os.getsid(sitl.proc.pid) == sitl.proc.pid != os.getsid(0)
    sitl.cleanup_log()


def test_stop_reports_a_child_that_already_exited(tmp_path):
    sitl = SitlProcess(CONFIG, child("import sys; sys.exit(7)"), tmp_path / "sitl.log").start()
    try:
        sitl.proc.wait(timeout=WAIT_S)
    except subprocess.TimeoutExpired:
        pytest.fail("the stand-in did not exit")
    finally:
        code = sitl.stop()
    assert code == 7 == sitl.returncode


def test_the_radio_and_vibration_reach_the_sitl_only_when_set():
    assert not any(a.startswith("--link") or "vibration" in a for a in CONFIG.args())
    cfg = dataclasses.replace(CONFIG, link_loss=0.1, link_delay_ms=20.0, link_jitter_ms=10.0, vibration=False)
    assert cfg.args()[-7:] == ["--link-loss", "0.1", "--link-delay-ms", "20", "--link-jitter-ms", "10",
                               "--no-vibration"]


def test_an_airframe_is_passed_on_as_params():
    cfg = SitlConfig("still", 0, "udpout:127.0.0.1:1", "none", (0.0, 0.0), params="airframes/slow.yaml")
    assert cfg.args()[-2:] == ["--params", "airframes/slow.yaml"]
    assert "--params" not in CONFIG.args()
