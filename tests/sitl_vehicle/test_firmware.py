"""sitl --firmware: the physics driven by a firmware's motor outputs, and the two bridges against
fake firmwares that speak their protocols (PX4 simulator_mavlink over TCP, ArduPilot JSON over UDP)."""

from __future__ import annotations

import json
import math
import socket
import statistics
import subprocess
import sys
import threading
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from sitl_vehicle.firmware.ardupilot import (ArduPilotBridge, motor_outputs, pack_servo_packet,
                                             parse_servo_packet)
from sitl_vehicle.firmware.physics import (EarthField, FirmwarePhysics, MotorMap, isa_pressure_pa,
                                           isa_temperature_c)
from sitl_vehicle.firmware.px4 import FIELDS_BARO, GPS_PERIOD_US, GPS_UNIX_EPOCH_US, SENSOR_PERIOD_US, Px4Bridge
from sitl_vehicle.firmware.truth import TruthLink
from sitl_vehicle.params import airframe_names, load_params, resolve_params_path
from sitl_vehicle.physics.wind import load_world
from sitl_vehicle.wire.geo import GeoPoint, LocalProjection
from sitl_vehicle.wire.link import parse_link_url

HOME = GeoPoint(47.397742, 8.545594, 488.0)


@pytest.fixture(scope="module")
def iris():
    return load_params(resolve_params_path("iris"))


def hover_output(params) -> float:
    """The normalized output that holds the vehicle: w_h = sqrt(m g / 4 / k_eta) = u s + idle."""
    return (params.hover_rotor_speed_rad_s - params.motor_armed_idle_speed_rad_s) / params.motor_cmd_speed_scale_rad_s


# ---- physics -------------------------------------------------------------------------------------

def test_iris_airframe_is_packaged_and_consistent(iris):
    assert "iris" in airframe_names()
    # thrust-to-weight of the Gazebo Iris: 4 x 5.84e-6 x 1100^2 / (1.535 x 9.81) = 1.877
    assert iris.max_thrust_total_n / iris.weight_n == pytest.approx(1.877, abs=0.002)
    fr, rl, fl, rr = iris.rotor_positions_frd_m
    assert fr[0] > 0 and fr[1] > 0 and rl[0] < 0 and rl[1] < 0 and fl[1] < 0 and rr[1] > 0
    assert resolve_params_path("no_such_airframe") == "no_such_airframe"


def test_motor_map_follows_gazebos_speed_reference(iris):
    m = MotorMap(iris)
    k = iris.rotor_thrust_coeff_n_s2_rad2
    assert m.thrust_n((0.5,) * 4, armed=False) == (0.0,) * 4
    assert m.thrust_n((0.0,) * 4, armed=True)[0] == pytest.approx(k * 100.0 ** 2)   # armed idle
    assert m.thrust_n((0.5,) * 4, armed=True)[1] == pytest.approx(k * 600.0 ** 2)
    # u = 1 asks 1100 rad/s, the speed of maximum thrust
    assert m.thrust_n((1.0, 2.0, float("nan"), -1.0), armed=True) == pytest.approx(
        (iris.max_thrust_per_motor_n, iris.max_thrust_per_motor_n, k * 100.0 ** 2, k * 100.0 ** 2))


def test_hover_output_holds_the_iris(iris):
    phys = FirmwarePhysics(iris, load_world("still"), spawn_ned_m=(0.0, 0.0, -1.0))
    u = hover_output(iris)
    assert u == pytest.approx(0.703, abs=0.001)
    phys.dynamics.motor_thrust_n = [iris.hover_thrust_per_motor_n] * 4   # motors already spun up
    for _ in range(250):
        phys.step(0.004, (u,) * 4, armed=True)
    # the thrust balances the weight: after 1 s the vehicle has not moved (the IMU noise does not
    # act on the physics)
    assert abs(phys.dynamics.pos_ned_m[2] + 1.0) < 1e-6
    assert abs(phys.dynamics.vel_ned_m_s[2]) < 1e-6
    # the accelerometer reads the specific force: -g on body z in a hover
    assert phys.accel_frd_m_s2[2] == pytest.approx(-iris.gravity_m_s2, abs=0.3)


def test_sensors_closed_forms(iris):
    # ISA: 1013.25 hPa and 15 C at sea level; 954.6 hPa and 11.8 C at 488 m
    assert isa_pressure_pa(0.0) == pytest.approx(101325.0)
    assert isa_pressure_pa(488.0) == pytest.approx(95_590.0, rel=2e-4)
    assert isa_temperature_c(488.0) == pytest.approx(15.0 - 0.0065 * 488.0)
    f = EarthField(declination_deg=0.0, inclination_deg=60.0, intensity_gauss=0.5)
    assert f.ned_gauss == pytest.approx((0.25, 0.0, 0.5 * math.sqrt(3) / 2))
    phys = FirmwarePhysics(iris, load_world("still"), spawn_yaw_rad=math.radians(90.0), earth_field=f)
    # heading east: the field's north component lies along body -y
    assert phys.mag_frd_gauss() == pytest.approx((0.0, -0.25, 0.5 * math.sqrt(3) / 2), abs=1e-9)
    # the noisy samples scatter by density / sqrt(period) about it, and never repeat exactly
    samples = [phys.mag_frd_gauss(0.02) for _ in range(2000)]
    sd = statistics.pstdev(s[0] for s in samples)
    assert sd == pytest.approx(iris.mag_noise_density_gauss_rthz / math.sqrt(0.02), rel=0.1)
    assert len(set(samples)) == len(samples)
    p = [phys.baro(488.0)[0] for _ in range(2000)]
    assert statistics.pstdev(p) * 100.0 == pytest.approx(iris.baro_noise_pa, rel=0.1)
    assert statistics.fmean(phys.baro(488.0)[1] for _ in range(2000)) == pytest.approx(488.0, abs=0.01)
    assert phys.baro(488.0, noisy=False)[1] == pytest.approx(488.0, abs=1e-6)


# ---- PX4 ---------------------------------------------------------------------------------------

class FakePx4:
    """Connects like PX4's simulator_mavlink and answers every HIL_SENSOR with HIL_ACTUATOR_CONTROLS."""

    def __init__(self, port: int, output: float, armed: bool = True) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=5.0)
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.output = output
        self.armed = armed
        self.sensors: list = []
        self.gps: list = []
        self.odometry: list = []

    def exchange(self, n: int) -> None:
        while len(self.sensors) < n:
            for msg in self.mav.parse_buffer(self.sock.recv(65536)) or ():
                if msg.get_type() == "HIL_SENSOR":
                    self.sensors.append(msg)
                    mode = mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0
                    ctl = [self.output] * 4 + [0.0] * 12
                    self.sock.sendall(mavlink.MAVLink_hil_actuator_controls_message(
                        msg.time_usec, ctl, mode, 0).pack(self.mav))
                elif msg.get_type() == "HIL_GPS":
                    self.gps.append(msg)
                elif msg.get_type() == "ODOMETRY":
                    self.odometry.append(msg)

    def close(self) -> None:
        self.sock.close()


def _start(bridge) -> threading.Thread:
    th = threading.Thread(target=bridge.run, daemon=True)
    th.start()
    return th


def test_px4_bridge_lockstep_with_a_fake_px4(iris):
    phys = FirmwarePhysics(iris, load_world("still"))
    bridge = Px4Bridge(phys, LocalProjection(HOME), listen=("127.0.0.1", 0), speed=0.0, log=lambda s: None)
    srv = threading.Thread(target=bridge.accept, daemon=True)
    srv.start()
    fake = FakePx4(bridge.port, output=hover_output(iris) * 1.1)   # 21 % more thrust than weight
    srv.join(5.0)
    th = _start(bridge)
    try:
        fake.exchange(500)                       # 2 s of simulated time
    finally:
        bridge.stop()
        th.join(5.0)
        fake.close()
    times = [m.time_usec for m in fake.sensors]
    assert times[:3] == [0, SENSOR_PERIOD_US, 2 * SENSOR_PERIOD_US]
    assert all(b - a == SENSOR_PERIOD_US for a, b in zip(times, times[1:]))
    # GNSS at 10 Hz, stamped in UTC (simulated time from a fixed epoch)
    assert [m.time_usec - GPS_UNIX_EPOCH_US for m in fake.gps][:3] == [0, GPS_PERIOD_US, 2 * GPS_PERIOD_US]
    # the motion-capture pose at 50 Hz as PX4's external vision, within a few mm of the truth
    assert len(fake.odometry) == pytest.approx(len(fake.sensors) / 5, abs=1)
    od = fake.odometry[-1]
    assert od.estimator_type == mavlink.MAV_ESTIMATOR_TYPE_VISION and od.frame_id == mavlink.MAV_FRAME_LOCAL_NED
    assert od.pose_covariance[0] == pytest.approx(iris.mocap_pos_noise_m ** 2)
    # it climbed: the outputs reached the motors
    assert phys.dynamics.pos_ned_m[2] < -0.5
    last = fake.sensors[-1]
    # the accelerometer the bridge sent is the physics' specific force (plus the IMU noise, about
    # 0.06 m/s^2 at 250 Hz), stronger than g while the vehicle climbs
    assert last.zacc == pytest.approx(phys.last_info.specific_force_frd_m_s2[2], abs=0.3)
    assert last.zacc < -iris.gravity_m_s2
    # barometer (at 50 Hz, every fifth sample) and GNSS agree with the true altitude
    baro = [m for m in fake.sensors if m.fields_updated & FIELDS_BARO == FIELDS_BARO]
    assert len(baro) == pytest.approx(len(fake.sensors) / 5, abs=1)
    assert baro[-1].pressure_alt == pytest.approx(HOME.alt_m - phys.dynamics.pos_ned_m[2], abs=0.3)
    g = fake.gps[-1]
    assert g.fix_type == 3 and g.lat == pytest.approx(HOME.lat_deg * 1e7, abs=2)
    assert g.alt / 1000.0 > HOME.alt_m + 0.4


def test_px4_bridge_disarmed_outputs_leave_the_motors_off(iris):
    phys = FirmwarePhysics(iris, load_world("still"))
    bridge = Px4Bridge(phys, LocalProjection(HOME), listen=("127.0.0.1", 0), speed=0.0, log=lambda s: None)
    srv = threading.Thread(target=bridge.accept, daemon=True)
    srv.start()
    fake = FakePx4(bridge.port, output=0.9, armed=False)
    srv.join(5.0)
    th = _start(bridge)
    try:
        fake.exchange(100)
    finally:
        bridge.stop()
        th.join(5.0)
        fake.close()
    assert phys.dynamics.pos_ned_m[2] == 0.0 and phys.thrust_cmd_n == (0.0,) * 4


# ---- ArduPilot -----------------------------------------------------------------------------------

def test_servo_packet_round_trip_and_malformed_input():
    pkt = pack_servo_packet(400, 7, (1500, 1000, 2000, 900))
    assert len(pkt) == 40
    assert parse_servo_packet(pkt) == (400, 7, (1500, 1000, 2000, 900) + (0,) * 12)
    assert motor_outputs((1500, 1000, 2000, 900)) == (0.5, 0.0, 1.0, 0.0)
    assert parse_servo_packet(b"\x00" * 40) is None            # wrong magic
    assert parse_servo_packet(pkt[:20]) is None                # truncated
    assert parse_servo_packet(pack_servo_packet(0, 1, (1000,))) is None   # no frame rate


def test_ardupilot_bridge_answers_each_packet_once_in_lockstep(iris):
    phys = FirmwarePhysics(iris, load_world("still"))
    truth_rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    truth_rx.bind(("127.0.0.1", 0))
    truth_rx.settimeout(2.0)
    truth = TruthLink(parse_link_url(f"udpout:127.0.0.1:{truth_rx.getsockname()[1]}"))
    bridge = ArduPilotBridge(phys, listen=("127.0.0.1", 0), truth=truth, log=lambda s: None)
    th = _start(bridge)
    ap = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    ap.settimeout(2.0)
    u = hover_output(iris) * 1.1
    pwm = int(round(1000 + 1000 * u))
    states = []
    try:
        for k in range(400):                     # 1 s at 400 Hz
            ap.sendto(pack_servo_packet(400, k, (pwm,) * 4), ("127.0.0.1", bridge.port))
            states.append(json.loads(ap.recv(65536)))
        ap.sendto(pack_servo_packet(400, 399, (pwm,) * 4), ("127.0.0.1", bridge.port))   # a resend
        again = json.loads(ap.recv(65536))
        raw = bridge.state_json()
        assert raw.startswith(b"\n{") and raw.endswith(b"}\n") and b" " not in raw   # SIM_JSON's parser
        ap.sendto(b"garbage", ("127.0.0.1", bridge.port))
        ap.sendto(pack_servo_packet(400, 400, (pwm,) * 4), ("127.0.0.1", bridge.port))
        after = json.loads(ap.recv(65536))
        truth_msgs = []
        mav = mavlink.MAVLink(None)
        while len(truth_msgs) < 5:
            truth_msgs += [m for m in mav.parse_buffer(truth_rx.recv(65536)) or () if m.get_type() == "DEBUG_VECT"]
    finally:
        bridge.stop()
        th.join(5.0)
        truth.close()
    assert [s["timestamp"] for s in states[:3]] == pytest.approx([0.0025, 0.005, 0.0075])
    assert again == states[-1]                   # a repeated frame is not stepped
    assert after["timestamp"] == pytest.approx(1.0025)
    assert bridge.stats.malformed == 1 and bridge.stats.repeats == 1
    s = states[-1]
    assert set(s) == {"timestamp", "imu", "position", "quaternion", "velocity"}
    assert s["position"][2] < -0.05 and s["velocity"][2] < 0.0      # climbing (NED)
    assert s["imu"]["accel_body"][2] < -iris.gravity_m_s2
    names = {m.name for m in truth_msgs}
    assert names == {"TRUE_FD", "TRUE_POS"}


# ---- command line --------------------------------------------------------------------------------

def _sitl(*args: str, timeout: float = 20.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sitl_vehicle.wire.cli", *args], capture_output=True,
                          text=True, timeout=timeout)


@pytest.mark.parametrize("argv, needle", [
    (["--firmware", "px4", "--lockstep"], "--lockstep"),
    (["--firmware", "px4", "--firmware-url", "udp:127.0.0.1:4560"], "expected tcp:HOST:PORT"),
    (["--firmware", "ardupilot", "--firmware-url", "udp:127.0.0.1:x"], "port must be a number"),
    (["--firmware", "px4", "--speed", "-1"], "--speed"),
    (["--firmware", "px4", "--params", "no_such_file.yaml"], "no_such_file.yaml"),
    (["--firmware", "ardupilot", "--link-loss", "0.1"], "radio"),
])
def test_firmware_options_bad_input_exit_2(argv, needle):
    r = _sitl(*argv)
    assert r.returncode == 2, r.stderr
    assert needle in r.stderr


def _start_sitl(*args: str) -> tuple[subprocess.Popen, int]:
    """``sitl --firmware ...`` as a child; returns it and the port its ready line names."""
    proc = subprocess.Popen([sys.executable, "-m", "sitl_vehicle.wire.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    for line in proc.stdout:
        if line.startswith("sitl ready:"):
            return proc, int(line.split(" on ", 1)[1].split(";", 1)[0].rsplit(":", 1)[1])
    raise AssertionError(f"no ready line; exit {proc.wait()}")


def test_sitl_firmware_ardupilot_answers_and_stops_on_sigterm():
    import signal
    proc, port = _start_sitl("--firmware", "ardupilot", "--firmware-url", "udp:127.0.0.1:0", "--truth-url", "none",
                             "--origin-url", "none", "--params", "iris")
    try:
        ap = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        ap.settimeout(5.0)
        for k in range(3):
            ap.sendto(pack_servo_packet(400, k, (1000,) * 4), ("127.0.0.1", port))
            state = json.loads(ap.recv(65536))
        assert state["timestamp"] == pytest.approx(3 / 400) and state["position"] == [0.0, 0.0, 0.0]
    finally:
        proc.send_signal(signal.SIGTERM)
        out = proc.communicate(timeout=10)[0]
    assert proc.returncode == 0, out
    assert "sitl stopped: firmware ardupilot" in out and "3 steps" in out


def test_sitl_firmware_px4_exits_3_when_px4_goes_away():
    proc, port = _start_sitl("--firmware", "px4", "--firmware-url", "tcp:127.0.0.1:0", "--truth-url", "none",
                             "--params", "iris", "--speed", "0")
    fake = FakePx4(port, output=0.0, armed=False)
    fake.exchange(25)
    fake.close()
    out = proc.communicate(timeout=20)[0]
    assert proc.returncode == 3, out
    assert "PX4 closed the simulator connection" in out
