"""The README's plain-pymavlink example hovers the SITL: a third-party client, no windback code."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.sitl

ROOT = Path(__file__).resolve().parents[2]


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_pymavlink_hover_example_arms_hovers_and_lands():
    port = _free_udp_port()
    sitl = subprocess.Popen([sys.executable, "-m", "sitl_vehicle.wire.cli", "--world", "still", "--lockstep",
                             "--api-url", f"udpout:127.0.0.1:{port}", "--gcs-url", "none"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        run = subprocess.run([sys.executable, str(ROOT / "examples" / "pymavlink_hover.py"),
                              "--connect", f"udpin:127.0.0.1:{port}", "--hover-s", "5", "--tolerance", "0.05"],
                             capture_output=True, text=True, timeout=90)
    finally:
        sitl.terminate()
        try:
            sitl.wait(5)
        except subprocess.TimeoutExpired:
            sitl.kill()
    assert run.returncode == 0, run.stdout + run.stderr
    assert "OFFBOARD, armed" in run.stdout
    assert "landed and disarmed" in run.stdout
