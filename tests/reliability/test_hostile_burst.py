"""Issue 13's first bug: a burst of hostile frames sent to the socket ``sitl`` sends its API link
from stopped the HEARTBEATs to a passive client on the configured port.

Cause: the link answered whoever last wrote a "valid" message to it, and pymavlink hands back
frames of unknown message ids without a CRC check (it lacks their CRC_EXTRA), so random bytes
after a start byte counted as valid; the fuzzer's socket became the peer and the client, which
never writes, never got the link back. Now a ``udpout`` link always sends to its configured
address, an unchecked frame is not evidence of a peer, and a live learned peer keeps the link.
"""

from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
import time

import pytest
from pymavlink import mavutil

from hostile_frames import HostileFrames

pytestmark = pytest.mark.sitl

BURST_FRAMES = 50
HEARTBEAT_WAIT_S = 5.0
"""HEARTBEAT is sent once a wall second; 5 s of polling leaves a loaded machine four periods of margin."""


def _start_sitl(port: int) -> tuple[subprocess.Popen, tuple[str, int]]:
    proc = subprocess.Popen([sys.executable, "-m", "sitl_vehicle.wire.cli", "--api-url", f"udpout:127.0.0.1:{port}",
                             "--gcs-url", "none"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    line = proc.stdout.readline()
    found = re.search(r"api \S+ \(from ([\d.]+):(\d+)\)", line)
    assert found, f"sitl did not start: {line!r}"
    return proc, (found.group(1), int(found.group(2)))


def _heartbeat_within(conn, seconds: float) -> bool:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2) is not None:
            return True
    return False


def test_a_burst_of_hostile_frames_does_not_take_the_api_link_from_a_passive_client():
    conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", dialect="common")
    proc, api_source = _start_sitl(conn.port.getsockname()[1])
    fuzzer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        assert conn.recv_match(type="HEARTBEAT", blocking=True, timeout=HEARTBEAT_WAIT_S) is not None
        for _, frame in HostileFrames(seed=13).frames(BURST_FRAMES):
            fuzzer.sendto(frame, api_source)
        while conn.recv_match(blocking=False) is not None:   # what was queued before the burst
            pass
        assert _heartbeat_within(conn, HEARTBEAT_WAIT_S), "no HEARTBEAT on the configured port after the burst"
        assert proc.poll() is None
    finally:
        fuzzer.close()
        proc.terminate()
        proc.wait(10)
        conn.close()
