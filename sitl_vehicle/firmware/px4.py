"""PX4 firmware on windback's physics: the simulator end of PX4's ``simulator_mavlink``.

PX4 started with an airframe that has no simulator of its own (``PX4_SIM_MODEL=none_iris``)
connects to a simulator on TCP port 4560 and speaks MAVLink there, as Gazebo classic and
jMAVSim did (docs/wire.md "Firmware bridges"):

- simulator -> PX4: HIL_SENSOR (IMU, magnetometer, barometer) every SENSOR_PERIOD_US of
  simulated time, HIL_GPS every GPS_PERIOD_US, and the motion-capture pose as ODOMETRY
  (MAV_ESTIMATOR_TYPE_VISION, frame LOCAL_NED, PX4's external-vision input) every
  ODOMETRY_PERIOD_US; PX4's clock follows HIL_SENSOR's ``time_usec`` (lockstep: PX4 does not
  run ahead of the simulator). Whether PX4's estimator fuses GNSS or the pose is PX4's own
  choice (EKF2_GPS_CTRL, EKF2_EV_CTRL); ``gcs fly --sitl`` sets the paper's rig, the pose;
- PX4 -> simulator: HIL_ACTUATOR_CONTROLS, motor outputs 0..1 in ``controls[0..3]`` (PX4 motor
  order), armed when ``mode`` has MAV_MODE_FLAG_SAFETY_ARMED.

One exchange: send the sensors at t, wait for the actuator outputs PX4 computed from them, step
the physics to t + SENSOR_PERIOD_US with those outputs. Before PX4's first actuator message the
physics steps with the motors off without waiting (PX4 starts its outputs only after boot), as
Gazebo's plugin does (at real-time pace). With ``speed`` > 0 the loop keeps simulated time at ``speed`` times the
wall clock (1: real time, what a ground station on the other side expects); 0 runs as fast as
PX4 answers.
"""

from __future__ import annotations

import math
import select
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from sitl_vehicle.firmware import FirmwareLinkError
from sitl_vehicle.firmware.physics import FirmwarePhysics
from sitl_vehicle.firmware.truth import TruthLink
from sitl_vehicle.wire.geo import LocalProjection

_PEER_GONE = (BrokenPipeError, ConnectionResetError, ConnectionAbortedError)
"""What a send or a read raises once PX4 has closed its end of the simulator connection."""

SENSOR_PERIOD_US = 4000
"""HIL_SENSOR period, us: 250 Hz, the IMU rate of PX4's Gazebo Iris and PX4's simulator default."""
GPS_PERIOD_US = 100_000
"""HIL_GPS period, us: 10 Hz, the rate of PX4's Gazebo GPS plugin."""
ACTUATOR_WAIT_S = 5.0
"""Wall seconds to wait for PX4's actuator outputs once they have started before giving up on
the connection (PX4 stopped or hung)."""
#: HIL_SENSOR fields_updated: accel (bits 0-2), gyro (3-5), mag (6-8), abs pressure (9),
#: pressure altitude (11), temperature (12). Differential pressure (bit 10) is not sent.
FIELDS_IMU = 0x3F
FIELDS_MAG = 0x1C0
FIELDS_BARO = (1 << 9) | (1 << 11) | (1 << 12)
MAG_PERIOD_US = 20_000
"""Magnetometer update period, us (50 Hz, Gazebo's magnetometer plugin rate)."""
BARO_PERIOD_US = 20_000
"""Barometer update period, us (50 Hz, Gazebo's barometer plugin rate)."""
ODOMETRY_PERIOD_US = 20_000
"""Motion-capture pose period, us: 50 Hz, what a companion computer typically relays from a
motion-capture system to PX4 (the rig samples at 200 Hz; PX4's estimator fuses at most 50 Hz of
external vision usefully, its EKF2 predicting at 100 Hz)."""
GPS_UNIX_EPOCH_US = 1_767_225_600_000_000
"""HIL_GPS ``time_usec`` is UTC for PX4 (its GPS time): simulated time counted from
2026-01-01 00:00 UTC, a fixed epoch so that a run does not depend on the wall clock."""
GPS_EPH_CM = 30
GPS_EPV_CM = 40
"""Reported GNSS accuracy, cm (an RTK-grade fix, as the true position is sent without noise)."""
GPS_SATELLITES = 12


@dataclass
class BridgeStats:
    exchanges: int = 0
    actuator_messages: int = 0
    first_actuator_t_s: float | None = None
    armed: bool = False

    @property
    def firmware_messages(self) -> int:
        return self.actuator_messages


class Px4Bridge:
    """The PX4 simulator_mavlink peer (module docstring).

    Parameters
    ----------
    physics : the vehicle to simulate.
    projection : home, for GNSS latitude/longitude and the barometer's altitude.
    listen : (host, port) to accept PX4 on (PX4 connects to 4560 by default).
    speed : simulated seconds per wall second (0: as fast as PX4 answers).
    truth : optional truth link.
    log : called with one line of text for the console.
    """

    def __init__(self, physics: FirmwarePhysics, projection: LocalProjection,
                 listen: tuple[str, int] = ("127.0.0.1", 4560), speed: float = 1.0,
                 truth: TruthLink | None = None, log: Callable[[str], None] = print) -> None:
        self.physics = physics
        self.projection = projection
        self.listen = listen
        self.speed = float(speed)
        self.truth = truth
        self.log = log
        self.stats = BridgeStats()
        self.t_us = 0
        self._mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=mavlink.MAV_COMP_ID_ALL)
        self._mav.robust_parsing = True
        self._controls: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
        self._stop = False
        self._conn: socket.socket | None = None
        srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        srv.bind(listen)                 # raises OSError (the port is taken): the caller says so
        srv.listen(1)
        self._server: socket.socket | None = srv

    def stop(self) -> None:
        self._stop = True

    # ---- messages ---------------------------------------------------------------------------
    def _sensor_msg(self) -> mavlink.MAVLink_hil_sensor_message:
        p = self.physics
        t = self.t_us
        a = p.accel_frd_m_s2
        g = p.gyro_frd_rad_s
        fields = FIELDS_IMU
        m = (0.0, 0.0, 0.0)
        hpa = alt = temp = 0.0
        if t % MAG_PERIOD_US == 0:
            fields |= FIELDS_MAG
            m = p.mag_frd_gauss(MAG_PERIOD_US / 1e6)
        if t % BARO_PERIOD_US == 0:
            fields |= FIELDS_BARO
            hpa, alt, temp = p.baro(self.projection.origin.alt_m)
        return mavlink.MAVLink_hil_sensor_message(
            t, a[0], a[1], a[2], g[0], g[1], g[2], m[0], m[1], m[2], hpa, 0.0, alt, temp, fields, 0)

    def _gps_msg(self) -> mavlink.MAVLink_hil_gps_message:
        d = self.physics.dynamics
        n, e, z = d.pos_ned_m
        vn, ve, vd = d.vel_ned_m_s
        lat, lon = self.projection.lat_lon_deg(n, e)
        alt = self.projection.alt_amsl_m(z)
        ground = math.hypot(vn, ve)
        cog = math.degrees(math.atan2(ve, vn)) % 360.0 if ground > 0.05 else 0.0
        return mavlink.MAVLink_hil_gps_message(
            GPS_UNIX_EPOCH_US + self.t_us, 3, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000.0)),
            GPS_EPH_CM, GPS_EPV_CM, int(round(ground * 100.0)),
            int(round(vn * 100.0)), int(round(ve * 100.0)), int(round(vd * 100.0)),
            int(round(cog * 100.0)) % 36000, GPS_SATELLITES)

    def _odometry_msg(self) -> mavlink.MAVLink_odometry_message:
        pos, q = self.physics.mocap_pose()
        p = self.physics.params
        var_p = p.mocap_pos_noise_m ** 2
        var_a = math.radians(p.mocap_att_noise_deg) ** 2
        cov = [float("nan")] * 21
        cov[0] = cov[6] = cov[11] = var_p          # x, y, z (upper triangle, row-major)
        cov[15] = cov[18] = cov[20] = var_a        # roll, pitch, yaw
        nan = float("nan")
        return mavlink.MAVLink_odometry_message(
            self.t_us, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD,
            pos[0], pos[1], pos[2], list(q), nan, nan, nan, nan, nan, nan,
            cov, [nan] * 21, 0, mavlink.MAV_ESTIMATOR_TYPE_VISION, 100)

    def _send(self, msg) -> None:
        assert self._conn is not None
        try:
            self._conn.sendall(msg.pack(self._mav))
        except _PEER_GONE:
            # PX4 exited: whether a send or the next read notices first is a race of the two
            # ends; either way it is the same event
            raise FirmwareLinkError("PX4 closed the simulator connection") from None
        except OSError as exc:
            raise FirmwareLinkError(f"PX4's simulator connection failed: {exc}") from None

    # ---- connection ---------------------------------------------------------------------------
    def accept(self, timeout_s: float | None = None) -> None:
        """Listen and wait for PX4 to connect (until ``stop()`` or ``timeout_s``)."""
        srv = self._server
        assert srv is not None
        self.log(f"sitl firmware px4: waiting for PX4 on tcp {self.listen[0]}:{srv.getsockname()[1]}")
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while not self._stop:
            r, _, _ = select.select([srv], [], [], 0.2)
            if r:
                conn, addr = srv.accept()
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                self._conn = conn
                self.log(f"sitl firmware px4: PX4 connected from {addr[0]}:{addr[1]}")
                return
            if deadline is not None and time.monotonic() > deadline:
                raise FirmwareLinkError(f"PX4 did not connect to tcp {self.listen[0]}:{self.listen[1]} "
                                        f"within {timeout_s:g} s")

    @property
    def port(self) -> int:
        return self._server.getsockname()[1] if self._server is not None else self.listen[1]

    def _read_actuators(self, wait_s: float) -> bool:
        """Read what PX4 sent; True once a HIL_ACTUATOR_CONTROLS arrived (within wait_s)."""
        conn = self._conn
        assert conn is not None
        deadline = time.monotonic() + wait_s
        got = False
        while True:
            remaining = deadline - time.monotonic()
            r, _, _ = select.select([conn], [], [], min(0.2, max(0.0, remaining)) if not got else 0.0)
            if not r:
                if got or remaining <= 0.0 or self._stop:
                    return got
                continue
            try:
                data = conn.recv(65536)
            except _PEER_GONE:
                raise FirmwareLinkError("PX4 closed the simulator connection") from None
            except OSError as exc:
                raise FirmwareLinkError(f"PX4's simulator connection failed: {exc}") from None
            if not data:
                raise FirmwareLinkError("PX4 closed the simulator connection")
            for msg in self._mav.parse_buffer(data) or ():
                if msg.get_msgId() == mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS:
                    self._controls = tuple(msg.controls[:4])
                    armed = bool(msg.mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                    if armed != self.stats.armed:
                        self.log(f"sitl firmware px4: motors {'armed' if armed else 'disarmed'} at "
                                 f"t = {self.t_us / 1e6:.3f} s")
                    self.stats.armed = armed
                    self.stats.actuator_messages += 1
                    if self.stats.first_actuator_t_s is None:
                        self.stats.first_actuator_t_s = self.t_us / 1e6
                    got = True

    # ---- the loop -------------------------------------------------------------------------------
    def run(self) -> None:
        """Exchange sensors and actuator outputs until ``stop()`` or PX4 disconnects."""
        if self._conn is None:
            self.accept()
            if self._conn is None:
                return
        p = self.physics
        dt_s = SENSOR_PERIOD_US / 1e6
        wall0 = time.monotonic()
        t0_us = self.t_us
        try:
            while not self._stop:
                self._send(self._sensor_msg())
                if self.t_us % GPS_PERIOD_US == 0:
                    self._send(self._gps_msg())
                if self.t_us % ODOMETRY_PERIOD_US == 0:
                    self._send(self._odometry_msg())
                if self.truth is not None:
                    self.truth.maybe_send(self.t_us, p)
                started = self.stats.first_actuator_t_s is not None
                if not self._read_actuators(ACTUATOR_WAIT_S if started else 0.0) and started:
                    if self._stop:
                        break
                    raise FirmwareLinkError(f"PX4 sent no actuator outputs for {ACTUATOR_WAIT_S:g} s")
                p.step(dt_s, self._controls, self.stats.armed)
                self.t_us += SENSOR_PERIOD_US
                self.stats.exchanges += 1
                if self.speed > 0.0:
                    ahead = (self.t_us - t0_us) / 1e6 / self.speed - (time.monotonic() - wall0)
                    if ahead > 0.0:
                        time.sleep(ahead)
                elif not started:
                    time.sleep(dt_s)     # PX4 boots on the wall clock's pace until it answers
        finally:
            self.close()

    def close(self) -> None:
        for s in (self._conn, self._server):
            if s is not None:
                try:
                    s.close()
                except OSError:
                    pass
        self._conn = None
        self._server = None
