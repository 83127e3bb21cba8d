"""sitl --firmware ardupilot sets ArduPilot's EKF origin to its home, so that ArduPilot's local
frame is the world's: against a fake ArduPilot MAVLink port that behaves as ArduPilot's EKF3
does (no origin until set or until its GNSS fix; an origin set before the EKF initialises is
forgotten; a second set is refused)."""

from __future__ import annotations

import socket
import subprocess
import sys
import threading
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from sitl_vehicle.firmware.origin import OriginSetter, origin_offset_m
from sitl_vehicle.wire.geo import GeoPoint, LocalProjection

HOME = GeoPoint(-35.363261, 149.165230, 584.0)


class FakeArduPilotPort:
    """One MAVLink TCP port of a fake ArduPilot. ``origin`` is its EKF origin (lat, lon in 1e-7
    deg, alt mm) or None; ``forget_after_sets``: the EKF re-initialises (forgets its origin) after
    that many accepted sets, as ArduPilot's does at boot; ``gps_origin``: the origin its GNSS fix
    sets after ``gps_after_s`` if it has none by then. It says "EKF3 IMU0 is using GPS" at
    ``using_gps_s``."""

    def __init__(self, origin=None, forget_after_sets=None, gps_origin=None, gps_after_s=0.6,
                 using_gps_s=1.5, aiding_text=b"EKF3 IMU0 is using GPS"):
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.bind(("127.0.0.1", 0))
        self.server.listen(1)
        self.port = self.server.getsockname()[1]
        self.origin = origin
        self.forget_after_sets = forget_after_sets
        self.gps_origin = gps_origin
        self.gps_after_s = gps_after_s
        self.using_gps_s = using_gps_s
        self.aiding_text = aiding_text
        self.sets: list[tuple[int, int, int]] = []
        self.refused = 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        self.server.settimeout(5.0)
        conn, _ = self.server.accept()
        conn.settimeout(0.05)
        mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        t0 = time.monotonic()
        said_gps = False
        while not self.stop.is_set():
            now = time.monotonic() - t0
            if self.origin is None and self.gps_origin is not None and now >= self.gps_after_s:
                self.origin = self.gps_origin
            out = mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 0).pack(mav)
            if now >= self.using_gps_s and not said_gps:
                out += mav.statustext_encode(6, self.aiding_text).pack(mav)
                said_gps = True
            try:
                conn.sendall(out)
                data = conn.recv(4096)
            except socket.timeout:
                continue
            except OSError:
                return
            if not data:
                return
            for m in mav.parse_buffer(data) or []:
                if m.get_type() == "SET_GPS_GLOBAL_ORIGIN":
                    if self.origin is None:
                        self.sets.append((m.latitude, m.longitude, m.altitude))
                        self.origin = (m.latitude, m.longitude, m.altitude)
                        if self.forget_after_sets is not None and len(self.sets) <= self.forget_after_sets:
                            self.origin = None   # the EKF initialises and starts afresh
                    else:
                        self.refused += 1
                elif (m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_REQUEST_MESSAGE
                      and int(m.param1) == 49 and self.origin is not None):
                    conn.sendall(mav.gps_global_origin_encode(*self.origin, int(now * 1e6)).pack(mav))
        conn.close()

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=5)
        self.server.close()


def _run_setter(fake: FakeArduPilotPort, timeout_s: float = 10.0) -> tuple[OriginSetter, list[str]]:
    lines: list[str] = []
    setter = OriginSetter(f"tcp:127.0.0.1:{fake.port}", HOME, log=lines.append).start()
    deadline = time.monotonic() + timeout_s
    while not lines and time.monotonic() < deadline:
        time.sleep(0.05)
    setter.stop()
    return setter, lines


def _home_e7() -> tuple[int, int, int]:
    return round(HOME.lat_deg * 1e7), round(HOME.lon_deg * 1e7), round(HOME.alt_m * 1000)


def test_origin_is_set_again_when_the_ekf_forgets_it_and_reported_at_home():
    fake = FakeArduPilotPort(forget_after_sets=1, gps_origin=None)
    try:
        setter, lines = _run_setter(fake)
    finally:
        fake.close()
    assert fake.sets == [_home_e7(), _home_e7()], "set once, forgotten, set again"
    assert fake.refused == 0, "never sent while an origin was known"
    assert len(lines) == 1 and "EKF origin at home" in lines[0]
    assert setter.result == pytest.approx((0.0, 0.0), abs=0.02)


def test_an_ekf_on_motion_capture_gets_the_origin_and_it_is_reported():
    # EKF3 fusing the simulated Vicon (ExternalNav) has no GNSS origin: ours is the one it keeps,
    # and it says "is using external nav data" where a GNSS EKF says "is using GPS"
    fake = FakeArduPilotPort(gps_origin=None, aiding_text=b"EKF3 IMU0 is using external nav data")
    try:
        setter, lines = _run_setter(fake)
    finally:
        fake.close()
    assert fake.sets == [_home_e7()] and fake.refused == 0
    assert len(lines) == 1 and "EKF origin at home" in lines[0]


def test_an_origin_taken_from_the_spawn_point_is_reported_with_its_offset():
    # ArduPilot's EKF took its origin from its first fix, 2.5 m west of home, before we could set it
    west = LocalProjection(HOME).lat_lon_deg(0.0, -2.5)
    fake = FakeArduPilotPort(origin=(round(west[0] * 1e7), round(west[1] * 1e7), 584000))
    try:
        setter, lines = _run_setter(fake)
    finally:
        fake.close()
    assert fake.sets == [] and fake.refused == 0
    assert len(lines) == 1 and "WARNING" in lines[0] and "-2.50 m east" in lines[0], lines
    assert setter.result == pytest.approx((0.0, -2.5), abs=0.02)


def test_origin_offset_is_metres_from_home():
    lat, lon = LocalProjection(HOME).lat_lon_deg(3.0, -4.0)
    assert origin_offset_m(HOME, lat, lon) == pytest.approx((3.0, -4.0), abs=1e-3)


def test_setter_stops_while_nothing_listens():
    with socket.socket() as s:   # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    setter = OriginSetter(f"tcp:127.0.0.1:{port}", HOME, log=lambda _: None).start()
    time.sleep(0.2)
    setter.stop()
    assert setter.result is None


@pytest.mark.parametrize("argv, needle", [
    (["--firmware", "ardupilot", "--origin-url", "udp:127.0.0.1:5762"], "expected tcp:HOST:PORT"),
    (["--firmware", "ardupilot", "--origin-url", "tcp:127.0.0.1:x"], "port must be a number"),
    (["--firmware", "px4", "--origin-url", "tcp:127.0.0.1:5762"], "ardupilot only"),
])
def test_origin_url_bad_input_exit_2(argv, needle):
    r = subprocess.run([sys.executable, "-m", "sitl_vehicle.wire.cli", *argv], capture_output=True, text=True,
                       timeout=20)
    assert r.returncode == 2, r.stderr
    assert "--origin-url" in r.stderr and needle in r.stderr
