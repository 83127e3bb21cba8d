"""Telemetry streams: what each message carries, default rates per link, and the schedule.

Every stream message is built from one ``VehicleSnapshot`` (the simulator's state after a
500 Hz step) and the simulated time ``t_us`` of that step; no wall-clock data goes into a
stream message. Payloads are packed directly with the pymavlink message class's own
``struct.Struct`` (wire field order), so a 20 ms bundle costs a few microseconds per message.

Schedules run on simulated time in integer microseconds since boot: a stream with interval
T is due at every step whose time reaches the next multiple of T (so the 50 Hz streams fall
exactly on the 20 ms ticks of lockstep). HEARTBEAT is not here: it follows the wall clock
(see ``server``).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Any, Callable

from pymavlink.dialects.v20 import common as mavlink

from sitl_vehicle.physics.rotation import quat_to_euler, rotate_ned_to_frd
from sitl_vehicle.wire.geo import LocalProjection

#: Shortest stream interval (us): one 500 Hz simulation step. Shorter requests are clamped.
MIN_INTERVAL_US = 2000

# MAV_SYS_STATUS_SENSOR bits the vehicle reports present, enabled and healthy.
SYS_STATUS_SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mavlink.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mavlink.MAV_SYS_STATUS_AHRS
    | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
    | mavlink.MAV_SYS_STATUS_PREARM_CHECK
)

#: Earth magnetic field near the default home (Zurich), NED, gauss: about 21 uT north,
#: 1 uT east, 43 uT down (NOAA WMM, rounded). Rotated into FRD for HIGHRES_IMU's magnetometer.
MAG_FIELD_NED_GAUSS = (0.21, 0.01, 0.43)

#: Constant air temperature reported by HIGHRES_IMU (deg C).
AIR_TEMPERATURE_C = 15.0

# HIGHRES_IMU.fields_updated: accel 0-2, gyro 3-5, mag 6-8, abs_pressure 9, pressure_alt 11,
# temperature 12.
HIGHRES_IMU_FIELDS = 0x01FF | (1 << 9) | (1 << 11) | (1 << 12)

# PX4 main modes and the MAV_MODE_FLAG bits PX4 sets for each in HEARTBEAT.base_mode
# (besides CUSTOM_MODE_ENABLED and SAFETY_ARMED).
_F = mavlink
_AUTO_FLAGS = _F.MAV_MODE_FLAG_AUTO_ENABLED | _F.MAV_MODE_FLAG_STABILIZE_ENABLED | _F.MAV_MODE_FLAG_GUIDED_ENABLED
MODE_FLAGS_BY_MAIN_MODE = {
    1: _F.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | _F.MAV_MODE_FLAG_STABILIZE_ENABLED,   # MANUAL
    2: _F.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | _F.MAV_MODE_FLAG_STABILIZE_ENABLED,   # ALTCTL
    3: _F.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | _F.MAV_MODE_FLAG_STABILIZE_ENABLED
       | _F.MAV_MODE_FLAG_GUIDED_ENABLED,                                           # POSCTL
    4: _AUTO_FLAGS,                                                                  # AUTO.*
    5: _F.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED,                                        # ACRO
    6: _AUTO_FLAGS,                                                                  # OFFBOARD
    7: _F.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | _F.MAV_MODE_FLAG_STABILIZE_ENABLED,   # STABILIZED
}


@dataclass(frozen=True)
class StreamContext:
    """What the builders need besides the snapshot: the geodetic frame of NED (0, 0, 0)."""

    projection: LocalProjection


Builder = Callable[[Any, int, StreamContext], bytes]


@dataclass(frozen=True)
class StreamDef:
    """One telemetry stream.

    ``api_hz`` / ``gcs_hz`` are the default rates on the API (offboard) and GCS links
    (0 = off by default; SET_MESSAGE_INTERVAL can enable it). ``last`` frames go after all
    others of a bundle (LOCAL_POSITION_NED: the ground station takes it as the end of a tick).
    """

    name: str
    msg_id: int
    crc_extra: int
    build: Builder
    api_hz: float
    gcs_hz: float
    last: bool = False


def _cls(msg_id: int) -> type:
    return mavlink.mavlink_map[msg_id]


# -- helpers ----------------------------------------------------------------------------------
def pressure_hpa(alt_amsl_m: float) -> float:
    """ISA static pressure (hPa) at ``alt_amsl_m``: 1013.25 (1 - 2.25577e-5 h)^5.25588."""
    return 1013.25 * (1.0 - 2.25577e-5 * alt_amsl_m) ** 5.25588


def _clamp_i16(v: float) -> int:
    i = int(round(v))
    return 32767 if i > 32767 else -32768 if i < -32768 else i


# -- builders (one per message; field order = wire order of the pymavlink Struct) -------------
_S_HEARTBEAT = _cls(0).unpacker
_S_SYS_STATUS = _cls(1).unpacker
_S_ATTITUDE = _cls(30).unpacker
_S_ATT_Q = _cls(31).unpacker
_S_LPN = _cls(32).unpacker
_S_GPI = _cls(33).unpacker
_S_VFR_HUD = _cls(74).unpacker
_S_ATT_TARGET = _cls(83).unpacker
_S_HIGHRES_IMU = _cls(105).unpacker
_S_HOME = _cls(242).unpacker
_S_EXT_SYS = _cls(245).unpacker
_S_DEBUG_VECT = _cls(250).unpacker
_S_ACT_OUT = _cls(375).unpacker
_ZEROS_28 = (0.0,) * 28


def heartbeat_fields(s: Any) -> tuple[int, int, int]:
    """(base_mode, custom_mode, system_status) of HEARTBEAT, PX4 conventions."""
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MODE_FLAGS_BY_MAIN_MODE.get(s.main_mode, 0)
    if s.armed:
        base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    if s.failsafe:
        status = mavlink.MAV_STATE_CRITICAL
    elif s.armed:
        status = mavlink.MAV_STATE_ACTIVE
    else:
        status = mavlink.MAV_STATE_STANDBY
    return base, int(s.custom_mode), status


def build_heartbeat(s: Any, t_us: int, ctx: StreamContext) -> bytes:
    base, custom, status = heartbeat_fields(s)
    return _S_HEARTBEAT.pack(custom, mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, base, status, 3)


def build_sys_status(s: Any, t_us: int, ctx: StreamContext) -> bytes:
    mv = int(round(s.battery_voltage_v * 1000.0))
    mv = 0xFFFF if not 0 <= mv < 0xFFFF else mv
    return _S_SYS_STATUS.pack(SYS_STATUS_SENSORS, SYS_STATUS_SENSORS, SYS_STATUS_SENSORS, 0, mv, -1,
                              0, 0, 0, 0, 0, 0, -1, 0, 0, 0)


def build_attitude(s: Any, t_us: int, ctx: StreamContext) -> bytes:
    roll, pitch, yaw = quat_to_euler(s.q_wxyz)
    p, q, r = s.rate_frd_rad_s
    return _S_ATTITUDE.pack(t_us // 1000, roll, pitch, yaw, p, q, r)


def build_attitude_quaternion(s: Any, t_us: int, ctx: StreamContext) -> bytes:
    w, x, y, z = s.q_wxyz
    p, q, r = s.rate_frd_rad_s
    return _S_ATT_Q.pack(t_us // 1000, w, x, y, z, p, q, r, 0.0, 0.0, 0.0, 0.0)


def build_local_position_ned(s: Any, t_us: int, ctx: StreamContext) -> bytes:
    n, e, d = s.pos_ned_m
    vn, ve, vd = s.vel_ned_m_s
    return _S_LPN.pack(t_us // 1000, n, e, d, vn, ve, vd)


def _heading_cdeg(q: tuple[float, float, float, float]) -> int:
    """Heading 0..35999 centidegrees (the yaw of quat_to_euler, ZYX as MAVLink ATTITUDE)."""
    return int(round(math.degrees(quat_to_euler(q)[2]) * 100.0)) % 36000


def build_global_position_int(s: Any, t_us: int, ctx: StreamContext) -> bytes:
    n, e, d = s.pos_ned_m
    vn, ve, vd = s.vel_ned_m_s
    lat, lon = ctx.projection.lat_lon_deg(n, e)
    alt_mm = int(round(ctx.projection.alt_amsl_m(d) * 1000.0))
    return _S_GPI.pack(t_us // 1000, int(round(lat * 1e7)), int(round(lon * 1e7)), alt_mm,
                       int(round(-d * 1000.0)), _clamp_i16(vn * 100.0), _clamp_i16(ve * 100.0),
                       _clamp_i16(vd * 100.0), _heading_cdeg(s.q_wxyz))


def build_vfr_hud(s: Any, t_us: int, ctx: StreamContext) -> bytes:
    vn, ve, vd = s.vel_ned_m_s
    ground_speed = math.hypot(vn, ve)
    throttle = int(round(100.0 * s.att_target_thrust_norm)) if s.armed else 0
    return _S_VFR_HUD.pack(ground_speed, ground_speed, ctx.projection.alt_amsl_m(s.pos_ned_m[2]), -vd,
                           _heading_cdeg(s.q_wxyz) // 100, max(0, min(100, throttle)))


def build_attitude_target(s: Any, t_us: int, ctx: StreamContext) -> bytes:
    w, x, y, z = s.att_target_q_wxyz
    rates = s.att_target_rate_frd_rad_s
    if rates is None:
        mask = 0x07  # body rates not set
        rates = (0.0, 0.0, 0.0)
    else:
        mask = 0
    return _S_ATT_TARGET.pack(t_us // 1000, w, x, y, z, rates[0], rates[1], rates[2],
                              s.att_target_thrust_norm, mask)


def build_highres_imu(s: Any, t_us: int, ctx: StreamContext) -> bytes:
    ax, ay, az = s.accel_frd_m_s2
    gx, gy, gz = s.gyro_frd_rad_s
    mx, my, mz = rotate_ned_to_frd(s.q_wxyz, MAG_FIELD_NED_GAUSS)
    alt = ctx.projection.alt_amsl_m(s.pos_ned_m[2])
    return _S_HIGHRES_IMU.pack(int(round(s.imu_t_s * 1e6)), ax, ay, az, gx, gy, gz, mx, my, mz,
                               pressure_hpa(alt), 0.0, alt, AIR_TEMPERATURE_C, HIGHRES_IMU_FIELDS, 0)


def build_extended_sys_state(s: Any, t_us: int, ctx: StreamContext) -> bytes:
    return _S_EXT_SYS.pack(mavlink.MAV_VTOL_STATE_UNDEFINED, s.landed_state)


def build_home_position(s: Any, t_us: int, ctx: StreamContext) -> bytes:
    o = ctx.projection.origin
    return _S_HOME.pack(int(round(o.lat_deg * 1e7)), int(round(o.lon_deg * 1e7)), int(round(o.alt_m * 1000.0)),
                        0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, t_us)


def build_tau_d(s: Any, t_us: int, ctx: StreamContext) -> bytes:
    x, y, z = s.tau_d_est_frd_nm
    return _S_DEBUG_VECT.pack(t_us, x, y, z, b"TAU_D")


def build_true_fd(s: Any, t_us: int, ctx: StreamContext) -> bytes:
    x, y, z = s.true_fd_ned_n
    return _S_DEBUG_VECT.pack(t_us, x, y, z, b"TRUE_FD")


def build_actuator_output_status(s: Any, t_us: int, ctx: StreamContext) -> bytes:
    return _S_ACT_OUT.pack(t_us, 0x0F, *s.motor_thrust_norm, *_ZEROS_28)


def _d(name: str, msg_id: int, build: Builder, api_hz: float, gcs_hz: float, last: bool = False) -> StreamDef:
    return StreamDef(name, msg_id, _cls(msg_id).crc_extra, build, api_hz, gcs_hz, last)


#: The streams in bundle order (LOCAL_POSITION_NED last). Default API-link rates follow the
#: windback contract (LOCAL_POSITION_NED, ATTITUDE_QUATERNION 50 Hz, HIGHRES_IMU 100 Hz,
#: DEBUG_VECTs 50 Hz) and PX4's onboard profile elsewhere; GCS-link rates follow PX4's
#: "normal" (ground-station) profile roughly.
STREAMS: tuple[StreamDef, ...] = (
    _d("SYS_STATUS", 1, build_sys_status, 5.0, 1.0),
    _d("EXTENDED_SYS_STATE", 245, build_extended_sys_state, 5.0, 1.0),
    _d("HOME_POSITION", 242, build_home_position, 0.0, 0.5),
    _d("VFR_HUD", 74, build_vfr_hud, 4.0, 4.0),
    _d("ATTITUDE_TARGET", 83, build_attitude_target, 10.0, 2.0),
    _d("ACTUATOR_OUTPUT_STATUS", 375, build_actuator_output_status, 50.0, 5.0),
    _d("DEBUG_VECT TAU_D", 250, build_tau_d, 50.0, 0.0),
    _d("DEBUG_VECT TRUE_FD", 250, build_true_fd, 50.0, 0.0),
    _d("HIGHRES_IMU", 105, build_highres_imu, 100.0, 0.0),
    _d("ATTITUDE", 30, build_attitude, 50.0, 15.0),
    _d("ATTITUDE_QUATERNION", 31, build_attitude_quaternion, 50.0, 10.0),
    _d("GLOBAL_POSITION_INT", 33, build_global_position_int, 50.0, 5.0),
    _d("LOCAL_POSITION_NED", 32, build_local_position_ned, 50.0, 5.0, last=True),
)

#: HEARTBEAT: built like a stream, scheduled on the wall clock (1 Hz default on both links).
HEARTBEAT = StreamDef("HEARTBEAT", 0, _cls(0).crc_extra, build_heartbeat, 1.0, 1.0)

#: Message ids that REQUEST_MESSAGE can emit from the state (streams and HEARTBEAT).
STATE_MESSAGES: dict[int, tuple[StreamDef, ...]] = {}
for _sd in STREAMS + (HEARTBEAT,):
    STATE_MESSAGES[_sd.msg_id] = STATE_MESSAGES.get(_sd.msg_id, ()) + (_sd,)

#: REQUEST_DATA_STREAM groups (MAV_DATA_STREAM_*) -> stream message ids, ArduPilot's grouping.
DATA_STREAM_GROUPS: dict[int, tuple[int, ...]] = {
    mavlink.MAV_DATA_STREAM_RAW_SENSORS: (105,),
    mavlink.MAV_DATA_STREAM_EXTENDED_STATUS: (1, 245),
    mavlink.MAV_DATA_STREAM_RC_CHANNELS: (375,),
    mavlink.MAV_DATA_STREAM_RAW_CONTROLLER: (83,),
    mavlink.MAV_DATA_STREAM_POSITION: (32, 33),
    mavlink.MAV_DATA_STREAM_EXTRA1: (30, 31),
    mavlink.MAV_DATA_STREAM_EXTRA2: (74,),
    mavlink.MAV_DATA_STREAM_EXTRA3: (250,),
}
DATA_STREAM_GROUPS[mavlink.MAV_DATA_STREAM_ALL] = tuple(
    i for ids in DATA_STREAM_GROUPS.values() for i in ids)


def interval_us_from_hz(hz: float) -> int:
    """Stream interval (us) for a rate (Hz); 0 Hz means off (returned as -1)."""
    if hz <= 0.0:
        return -1
    return max(MIN_INTERVAL_US, int(round(1e6 / hz)))


class StreamSchedule:
    """The sim-time schedule of every stream on one link.

    Parameters
    ----------
    role : "api" | "gcs"
        Picks the default rates (StreamDef.api_hz / gcs_hz).
    """

    def __init__(self, role: str, streams: tuple[StreamDef, ...] = STREAMS) -> None:
        if role not in ("api", "gcs"):
            raise ValueError(f"stream role {role!r} (api or gcs)")
        self.role = role
        self.streams = streams
        self._default_us = [interval_us_from_hz(sd.api_hz if role == "api" else sd.gcs_hz) for sd in streams]
        self._interval_us = list(self._default_us)
        self._next_us = [0] * len(streams)
        self.next_any_us = 0
        self._reschedule_all(0)

    def _next_multiple(self, i: int, t_us: int) -> int:
        iv = self._interval_us[i]
        return (t_us // iv + 1) * iv if iv > 0 else 1 << 62

    def _reschedule_all(self, t_us: int) -> None:
        for i in range(len(self.streams)):
            self._next_us[i] = self._next_multiple(i, t_us)
        self.next_any_us = min(self._next_us, default=1 << 62)

    def indices_for(self, msg_id: int) -> list[int]:
        return [i for i, sd in enumerate(self.streams) if sd.msg_id == msg_id]

    def set_interval(self, msg_id: int, interval_us: int, t_us: int) -> bool:
        """MAV_CMD_SET_MESSAGE_INTERVAL semantics: -1 off, 0 default, >0 interval in us
        (clamped to MIN_INTERVAL_US). Applies to every stream of that message id; the next
        sample falls on the next multiple of the interval after ``t_us``. False if the
        message is not a stream here."""
        idx = self.indices_for(msg_id)
        if not idx:
            return False
        for i in idx:
            if interval_us == 0:
                self._interval_us[i] = self._default_us[i]
            elif interval_us < 0:
                self._interval_us[i] = -1
            else:
                self._interval_us[i] = max(MIN_INTERVAL_US, int(interval_us))
            self._next_us[i] = self._next_multiple(i, t_us)
        self.next_any_us = min(self._next_us)
        return True

    def interval_us(self, msg_id: int) -> int:
        """Current interval of a stream message (us), -1 if off, 0 if not a stream here."""
        idx = self.indices_for(msg_id)
        if not idx:
            return 0
        return self._interval_us[idx[0]]

    def due(self, t_us: int) -> list[int]:
        """Indices (bundle order) of the streams due at step time ``t_us``; advances them."""
        out = []
        nxt = self._next_us
        for i in range(len(nxt)):
            if nxt[i] <= t_us:
                out.append(i)
                nxt[i] = self._next_multiple(i, t_us)
        self.next_any_us = min(nxt)
        return out


_S_PROTOCOL_VERSION = struct.Struct("<HHH8B8B")
PROTOCOL_VERSION_MSG_ID = 300
PROTOCOL_VERSION_CRC_EXTRA = 217  # MAVLINK_MSG_ID_PROTOCOL_VERSION_CRC (not in pymavlink's dialects)


def build_protocol_version() -> bytes:
    """PROTOCOL_VERSION (300): MAVLink 2.0 (version 200, min 100, max 200), hashes unknown (0)."""
    return _S_PROTOCOL_VERSION.pack(200, 100, 200, *([0] * 16))
