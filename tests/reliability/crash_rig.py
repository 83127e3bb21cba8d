"""A ``sitl`` and a ``gcs fly`` as two processes, the way a user runs them against a vehicle, with a
watcher on the vehicle's GCS link: for the crash tests and bench/crash.py (issue 13, items 1-2).

The SITL is started by hand (``gcs fly --connect``, not ``--sitl``) so that either process can be
SIGKILLed on its own; the watcher records what the vehicle does afterwards (its own telemetry on
the GCS link: position, velocity, armed flag, mode, time).
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from pymavlink import mavutil

ROOT = Path(__file__).resolve().parents[2]
SITL = [sys.executable, "-m", "sitl_vehicle.wire.cli"]
GCS = [sys.executable, "-m", "groundstation.app.cli"]

CRASH_MISSION = """name: crash
autopilot: px4
sitl: {world: jet, seed: 1}
takeoff_altitude_m: 0.8
route:
  a_ned_m: [0.0, -0.5, -0.8]
  b_ned_m: [0.0, 0.5, -0.8]
outbound: {speed_m_s: %(outbound_speed_m_s)s}
hold_at_b_s: 0.3
return: {speed_m_s: 0.5, mode: map}
safety:
  geofence_min_ned_m: [-2.0, -2.0, -2.5]
  geofence_max_ned_m: [2.0, 2.0, 0.5]
  link_timeout_s: 0.5
"""
"""A round trip of 1 m through the jet (the return takes 2 s, so a kill lands mid-return)."""

SPAWN = "0,-0.5"
START_TIMEOUT_S = 60.0
"""Wall seconds for both processes to start and the flight to reach the phase a test kills it in
(a real-time take-off is 5 s; the rest is imports on a loaded machine)."""


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Sample:
    wall_s: float
    time_ms: int
    pos_d_m: float
    vel_d_m_s: float


class CrashRig:
    """``sitl`` + ``gcs fly`` of CRASH_MISSION, watched. ``lockstep`` runs both in lockstep."""

    def __init__(self, work: Path, lockstep: bool = False, outbound_speed_m_s: float = 0.2, seed: int = 1):
        self.work = Path(work)
        self.work.mkdir(parents=True, exist_ok=True)
        self.mission = self.work / "crash.yaml"
        self.mission.write_text(CRASH_MISSION % {"outbound_speed_m_s": outbound_speed_m_s})
        self.run_dir = self.work / "run"
        self.watch = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=254, dialect="common")
        api_port = free_udp_port()
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.gcs_lines: list[str] = []
        self.gcs = subprocess.Popen(GCS + ["fly", str(self.mission), "--connect", f"udpin:127.0.0.1:{api_port}",
                                           "--out", str(self.run_dir), "--no-dashboard"],
                                    cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
        sitl_args = ["--world", "jet", "--seed", str(seed), "--spawn", SPAWN, "--api-url", f"udpout:127.0.0.1:{api_port}",
                     "--gcs-url", f"udpout:127.0.0.1:{self.watch.port.getsockname()[1]}"]
        self.sitl = subprocess.Popen(SITL + sitl_args + (["--lockstep"] if lockstep else []), cwd=ROOT,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
        self.samples: list[Sample] = []
        self.armed: bool | None = None
        self.disarmed_wall_s: float | None = None
        self._stop = False
        self._threads = [threading.Thread(target=self._read_gcs, daemon=True),
                         threading.Thread(target=self._watch, daemon=True)]
        for t in self._threads:
            t.start()

    def _read_gcs(self) -> None:
        for line in self.gcs.stdout:
            self.gcs_lines.append(line.rstrip())

    def _watch(self) -> None:
        asked = False
        while not self._stop:
            m = self.watch.recv_match(blocking=True, timeout=0.1)
            if m is None or m.get_srcSystem() != 1:
                continue
            t = m.get_type()
            if not asked and t == "HEARTBEAT":   # the position at 50 Hz on the GCS link too
                self.watch.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                 mavutil.mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20_000,
                                                 0, 0, 0, 0, 0)
                asked = True
            if t == "LOCAL_POSITION_NED":
                self.samples.append(Sample(time.monotonic(), m.time_boot_ms, m.z, m.vz))
            elif t == "HEARTBEAT":
                armed = bool(m.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                if self.armed and not armed and self.disarmed_wall_s is None:
                    self.disarmed_wall_s = time.monotonic()
                self.armed = armed

    def wait_line(self, text: str, timeout_s: float = START_TIMEOUT_S) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if any(text in line for line in self.gcs_lines):
                return True
            if self.gcs.poll() is not None:
                time.sleep(0.2)
                return any(text in line for line in self.gcs_lines)
            time.sleep(0.005)
        return False

    def wait_disarmed(self, timeout_s: float) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self.disarmed_wall_s is not None:
                return True
            time.sleep(0.02)
        return False

    def kill(self, proc: subprocess.Popen) -> float:
        """SIGKILL ``proc``; returns the wall time of the kill."""
        t = time.monotonic()
        proc.send_signal(signal.SIGKILL)
        return t

    def close(self) -> None:
        self._stop = True
        for p in (self.gcs, self.sitl):
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait(10)
        for t in self._threads:
            t.join(5)
        self.watch.close()
        for p in (self.gcs, self.sitl):
            if p.stdout:
                p.stdout.close()
