"""`sitl` as a separate process, driven over real UDP on 127.0.0.1 by a plain pymavlink client.

Each test binds its client first (``udpin:127.0.0.1:0``, a free port chosen by the kernel) and
starts ``sitl --api-url udpout:127.0.0.1:<that port>``, so runs never collide. Waiting is
bounded polling; the child is always killed. Lockstep runs drive the vehicle's clock with
their own setpoints, so nothing here depends on how fast the machine is.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import threading
import time

import pytest
from pymavlink import mavutil

pytestmark = pytest.mark.sitl

M = mavutil.mavlink
SITL = [sys.executable, "-m", "sitl_vehicle.wire.cli"]
AUTO_LOITER = (4 << 16) | (3 << 24)
AUTO_LAND = (4 << 16) | (6 << 24)
OFFBOARD = 6 << 16
KEY = bytes(range(100, 132))


class Vehicle:
    """A running ``sitl`` and a ground-station connection to its API link."""

    def __init__(self, *args: str, gcs: bool = False, key: bytes | None = None) -> None:
        self.conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255, source_component=190,
                                               dialect="common")
        port = self.conn.port.getsockname()[1]
        if key is not None:
            self.conn.setup_signing(key, sign_outgoing=True)
        argv = SITL + ["--api-url", f"udpout:127.0.0.1:{port}", "--gcs-url", "none", *args]
        self.proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read_output, daemon=True)
        self._reader.start()
        assert self.wait_line("sitl ready", 15.0), f"sitl did not start: {self.lines}"

    def _read_output(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip())

    def wait_line(self, text: str, timeout_s: float) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if any(text in line for line in self.lines):
                return True
            if self.proc.poll() is not None and not any(text in line for line in self.lines):
                time.sleep(0.05)
                return any(text in line for line in self.lines)
            time.sleep(0.01)
        return False

    def recv(self, types: str | list[str] | None = None, timeout_s: float = 5.0, cond=None):
        """Next message of ``types`` (and ``cond``) from the vehicle, or None after the timeout."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            m = self.conn.recv_match(type=types, blocking=True, timeout=max(0.01, end - time.monotonic()))
            if m is None:
                continue
            if m.get_srcSystem() != 1:
                continue
            if cond is None or cond(m):
                return m
        return None

    def command(self, command: int, *params: float, timeout_s: float = 5.0):
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(1, 1, command, 0, *p)
        return self.recv("COMMAND_ACK", timeout_s, cond=lambda a: a.command == command)

    def setpoint(self, thrust: float, q=(1.0, 0.0, 0.0, 0.0), mask: int = 7) -> None:
        # pymavlink 2.4.50: no thrust_body argument; never pass a tenth positional argument
        self.conn.mav.set_attitude_target_send(0, 1, 1, mask, list(q), 0.0, 0.0, 0.0, thrust)

    def tick(self, thrust: float, **kw):
        """Lockstep: send one setpoint, return every message of the 20 ms bundle it produced
        (the bundle ends with LOCAL_POSITION_NED)."""
        self.setpoint(thrust, **kw)
        out = []
        while True:
            m = self.recv(None, 5.0)
            assert m is not None, "no LOCAL_POSITION_NED after a setpoint"
            out.append(m)
            if m.get_type() == "LOCAL_POSITION_NED":
                return out

    def params(self) -> dict[str, float]:
        self.conn.mav.param_request_list_send(1, 1)
        values: dict[str, float] = {}
        count = None
        end = time.monotonic() + 5.0
        while time.monotonic() < end and (count is None or len(values) < count):
            m = self.recv("PARAM_VALUE", 1.0)
            if m is not None:
                values[m.param_id] = m.param_value
                count = m.param_count
        assert count is not None and len(values) == count
        return values

    def stop(self) -> list[str]:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5.0)
        self._reader.join(5.0)
        self.conn.close()
        return self.lines


@pytest.fixture
def vehicle_factory():
    started: list[Vehicle] = []

    def start(*args: str, **kw) -> Vehicle:
        v = Vehicle(*args, **kw)
        started.append(v)
        return v
    yield start
    for v in started:
        v.stop()


@pytest.fixture(scope="module")
def realtime_vehicle():
    v = Vehicle()
    yield v
    v.stop()


def test_heartbeat_names_a_px4_quadrotor_in_auto_loiter(realtime_vehicle):
    hb = realtime_vehicle.recv("HEARTBEAT", 5.0)
    assert hb is not None and hb.get_srcComponent() == 1
    assert (hb.type, hb.autopilot) == (M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4)
    assert hb.custom_mode == AUTO_LOITER
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == M.MAV_STATE_STANDBY


def test_unknown_command_gets_unsupported(realtime_vehicle):
    ack = realtime_vehicle.command(31010)
    assert ack is not None and ack.result == M.MAV_RESULT_UNSUPPORTED


def test_garbage_bytes_do_not_crash_it(realtime_vehicle):
    v = realtime_vehicle
    assert v.recv("HEARTBEAT", 5.0) is not None
    sock = v.conn.port
    addr = next(iter(v.conn.clients))           # the API-link port the vehicle writes from
    junk = [bytes(range(256)), b"\xfd" * 40, b"\xfe\x09", bytes([0xFD, 9, 0, 0, 0, 255, 190, 0x39, 0x30, 0])]
    for data in junk * 20:
        sock.sendto(data, addr)
    ack = v.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
    assert v.proc.poll() is None


def test_set_message_interval_changes_the_rate_in_simulated_time(vehicle_factory):
    v = vehicle_factory("--lockstep")
    v.recv("HEARTBEAT", 5.0)
    ack = v.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 100_000)   # 10 Hz
    assert ack.result == M.MAV_RESULT_ACCEPTED
    msgs = [m for _ in range(50) for m in v.tick(0.0)]                                     # 1 s
    att_ms = [m.time_boot_ms for m in msgs if m.get_type() == "ATTITUDE"]
    imu_us = [m.time_usec for m in msgs if m.get_type() == "HIGHRES_IMU"]
    lpn_ms = [m.time_boot_ms for m in msgs if m.get_type() == "LOCAL_POSITION_NED"]
    assert att_ms == [100 * k for k in range(1, 11)]
    assert imu_us == [10_000 * k for k in range(1, 101)]          # 100 Hz, each at its own time
    assert lpn_ms == [20 * k for k in range(1, 51)]               # 50 Hz, one per tick


def test_offboard_refused_before_setpoints_then_hover_holds_altitude(vehicle_factory):
    v = vehicle_factory("--lockstep")
    v.recv("HEARTBEAT", 5.0)
    p = v.params()
    hover = p["VEH_MASS_KG"] * p["VEH_GRAVITY"] / p["VEH_THR_MAX_N"]
    ack = v.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0)
    assert ack.result == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert "OFFBOARD" in v.recv("STATUSTEXT", 2.0).text
    for _ in range(10):
        v.tick(0.0)
    assert v.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0).result == M.MAV_RESULT_ACCEPTED
    assert v.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    # climb to 1 m with a PD on altitude (omega 2 rad/s, critically damped) for 6 s
    z_ref, kp, kd = -1.0, 4.0, 4.0
    lpn = v.tick(0.0)[-1]
    for _ in range(300):
        accel_down = kp * (z_ref - lpn.z) - kd * lpn.vz
        lpn = v.tick(min(1.0, max(0.0, hover * (1.0 - accel_down / p["VEH_GRAVITY"]))))[-1]
    assert abs(lpn.z - z_ref) < 0.05 and abs(lpn.vz) < 0.02
    # then hover thrust alone for 5 s
    z0 = lpn.z
    zs = [v.tick(hover)[-1].z for _ in range(250)]
    assert max(abs(z - z0) for z in zs) < 0.05
    hb = v.recv("HEARTBEAT", 3.0)
    assert hb.custom_mode == OFFBOARD and hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED


def test_nan_setpoint_is_rejected_and_the_last_valid_one_kept(vehicle_factory):
    v = vehicle_factory("--lockstep")
    v.recv("HEARTBEAT", 5.0)
    for _ in range(10):
        v.tick(0.0)
    v.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0)
    assert v.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    v.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE_TARGET, 20_000)
    for _ in range(5):
        before = v.tick(0.25)
    t0 = before[-1].time_boot_ms
    bundles = [v.tick(math.nan) for _ in range(5)] + [v.tick(0.25, q=(math.nan, 0.0, 0.0, 0.0))]
    flat = [m for b in bundles for m in b]
    texts = [m.text for m in flat if m.get_type() == "STATUSTEXT"]
    assert any("rejected" in t for t in texts)
    assert [b[-1].time_boot_ms for b in bundles] == [t0 + 20 * k for k in range(1, 7)]   # still advancing
    targets = [m for m in flat if m.get_type() == "ATTITUDE_TARGET"]
    assert targets and all(abs(m.thrust - 0.25) < 1e-6 for m in targets)


def test_lockstep_runs_with_the_same_seed_are_identical(vehicle_factory):
    def run(seed: str) -> list[tuple[str, bytes]]:
        v = vehicle_factory("--lockstep", "--world", "jet", "--seed", seed, "--spawn", "0,-1.25,0")
        v.recv("HEARTBEAT", 5.0)
        out = []
        for k in range(60):
            out += v.tick(0.0)
            if k == 10:
                v.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0)
                v.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        for _ in range(40):
            out += v.tick(0.45)
        v.stop()
        return [(m.get_type(), bytes(m.get_payload())) for m in out
                if m.get_type() not in ("HEARTBEAT", "COMMAND_ACK", "STATUSTEXT")]
    a, b, c = run("3"), run("3"), run("4")
    # 2 s at the default API rates: IMU 200, ATTITUDE, ATTITUDE_QUATERNION, LOCAL_POSITION_NED,
    # GLOBAL_POSITION_INT, ACTUATOR_OUTPUT_STATUS 100 each, DEBUG_VECT 200, ATTITUDE_TARGET 20,
    # SYS_STATUS 10, EXTENDED_SYS_STATE 10, VFR_HUD 8
    assert len(a) == 948
    assert a == b
    assert a != c


def test_signed_vehicle_ignores_unsigned_setpoints(vehicle_factory, tmp_path):
    key_file = tmp_path / "key.hex"
    key_file.write_text(KEY.hex() + "\n")
    v = vehicle_factory("--lockstep", "--signing-key-file", str(key_file))
    hb = v.recv("HEARTBEAT", 5.0)
    assert hb is not None
    v.setpoint(0.0)                                               # unsigned: ignored
    assert v.recv("LOCAL_POSITION_NED", 1.0) is None
    v.conn.setup_signing(KEY, sign_outgoing=True)
    v.setpoint(0.0)                                               # signed: advances 20 ms
    lpn = v.recv("LOCAL_POSITION_NED", 5.0)
    assert lpn is not None and lpn.time_boot_ms == 20 and lpn.get_signed()
    v.stop()
    assert any("unsigned 1" in line for line in v.lines)


def test_invalid_world_or_params_file_exits_2_naming_the_key(tmp_path):
    bad_world = tmp_path / "bad.yaml"
    bad_world.write_text("air_density_kg_m3: 1.2\nwind:\n  - type: uniform\n    velocity_ned_m_ss: [1, 0, 0]\n")
    bad_params = tmp_path / "params.yaml"
    bad_params.write_text("mass_kgg: {value: 0.154, unit: kg, source: test}\n")
    for args, word in ((["--world", str(bad_world)], "velocity_ned_m_ss"),
                       (["--params", str(bad_params)], "mass_kgg")):
        r = subprocess.run(SITL + ["--gcs-url", "none", *args], capture_output=True, text=True, timeout=30)
        assert r.returncode == 2, (args, r.stdout, r.stderr)
        assert word in r.stderr and "Traceback" not in r.stderr, (args, r.stderr)


def test_losing_setpoints_in_real_time_lands_and_disarms(vehicle_factory):
    v = vehicle_factory()
    v.recv("HEARTBEAT", 5.0)
    p = v.params()
    hover = p["VEH_MASS_KG"] * p["VEH_GRAVITY"] / p["VEH_THR_MAX_N"]

    def stream(thrust: float, seconds: float) -> None:
        """Setpoints at 50 Hz of wall time, draining telemetry in between."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            v.setpoint(thrust)
            next_s = time.monotonic() + 0.02
            while (left := next_s - time.monotonic()) > 0:
                v.conn.recv_match(blocking=True, timeout=left)

    stream(0.0, 0.3)
    assert v.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0).result == M.MAV_RESULT_ACCEPTED
    assert v.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    stream(1.3 * hover, 0.6)
    stream(hover, 0.4)
    lpn = v.recv("LOCAL_POSITION_NED", 2.0)
    assert lpn.z < -0.1                                            # airborne
    text = v.recv("STATUSTEXT", 5.0, cond=lambda m: "Failsafe" in m.text)
    assert text is not None
    hb = v.recv("HEARTBEAT", 3.0, cond=lambda m: m.custom_mode == AUTO_LAND)
    assert hb is not None
    disarmed = v.recv("HEARTBEAT", 20.0, cond=lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
    assert disarmed is not None
    lpn = v.recv("LOCAL_POSITION_NED", 2.0)
    assert lpn.z > -0.05                                           # on the ground
