"""SIGTERM and SIGHUP are Ctrl-C to ``gcs``: the exception, its abort reason and exit code, and
the handlers put back afterwards; then the whole command, stopped by SIGTERM while it waits for
a vehicle, writes its run directory and exits 143."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from groundstation.app.stop_signals import (CTRL_C_REASON, StopSignal, interrupt_exit_code, interrupt_reason,
                                            stop_signals_interrupt)

REPO = Path(__file__).resolve().parents[2]
WAIT_S = 30.0
"""Longest the command test waits for ``gcs`` to get somewhere (it takes a second or two)."""


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_a_stop_signal_is_a_keyboard_interrupt_inside_and_the_old_handler_after(sig):
    before = signal.getsignal(sig)
    with pytest.raises(KeyboardInterrupt) as caught:
        with stop_signals_interrupt():
            os.kill(os.getpid(), sig)
            time.sleep(5.0)  # the handler raises at once; reaching the end would fail the test
            pytest.fail("the signal did not interrupt")
    exc = caught.value
    assert isinstance(exc, StopSignal) and exc.signum == sig
    assert interrupt_reason(exc) == f"interrupted by {signal.Signals(sig).name}"
    assert interrupt_exit_code(exc) == 128 + sig
    assert signal.getsignal(sig) == before


def test_ctrl_c_keeps_its_reason_and_130():
    exc = KeyboardInterrupt()
    assert interrupt_reason(exc) == CTRL_C_REASON and "Ctrl-C" in CTRL_C_REASON
    assert interrupt_exit_code(exc) == 130
    assert interrupt_reason(StopSignal(signal.SIGTERM)).startswith("interrupted")  # experiment.INTERRUPTED_PREFIX


def test_sigterm_while_waiting_for_a_vehicle_exits_143_and_the_run_says_why(tmp_path):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "groundstation.app.cli", "fly",
                             str(REPO / "missions" / "short_jet.yaml"), "--connect", f"udpin:127.0.0.1:{port}",
                             "--heartbeat-timeout", "60", "--no-dashboard", "--out", str(out)],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + WAIT_S
        while not (out / "telemetry.tlog").exists() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.02)
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.2)  # into the heartbeat wait (a signal earlier is handled the same way)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=WAIT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 143, err
    assert "interrupted by SIGTERM" in err
    report = json.loads((out / "report.json").read_text())
    assert report["aborted"] is True and report["abort_reason"] == "interrupted by SIGTERM"
