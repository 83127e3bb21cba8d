"""Stream messages decode (with pymavlink) to the values a hand computation gives, and the
sim-time schedule produces the rates asked for, aligned to the 20 ms ticks."""

from __future__ import annotations

import math
import struct
from dataclasses import replace

import pytest
from pymavlink.dialects.v20 import common as mavlink

from sitl_vehicle.wire import streams as st
from sitl_vehicle.wire.geo import EARTH_RADIUS_M, GeoPoint, LocalProjection
from wire_fakes import FakeSnapshot, q_from_euler

HOME = GeoPoint(47.397742, 8.545594, 488.0)
CTX = st.StreamContext(LocalProjection(HOME))


def decode(sd: st.StreamDef, snap, t_us: int):
    """Frame the builder's payload as pymavlink would and decode it back."""
    cls = mavlink.mavlink_map[sd.msg_id]
    payload = sd.build(snap, t_us, CTX)
    assert len(payload) == cls.unpacker.size
    return mavlink.MAVLink(None).decode(bytearray(_frame(sd.msg_id, sd.crc_extra, payload)))


def _frame(msg_id: int, crc_extra: int, payload: bytes) -> bytes:
    n = len(payload)
    while n > 1 and payload[n - 1] == 0:
        n -= 1
    body = struct.pack("<BBBBBBBHB", 0xFD, n, 0, 0, 0, 1, 1, msg_id & 0xFFFF, msg_id >> 16) + payload[:n]
    crc = mavlink.x25crc(body[1:] + bytes((crc_extra,))).crc
    return body + struct.pack("<H", crc)


def by_name(name: str) -> st.StreamDef:
    return next(sd for sd in st.STREAMS + (st.HEARTBEAT,) if sd.name == name)


def test_attitude_carries_zyx_euler_and_body_rates():
    q = q_from_euler(0.1, -0.2, 0.3)
    snap = FakeSnapshot(q_wxyz=q, rate_frd_rad_s=(0.01, 0.02, -0.03))
    m = decode(by_name("ATTITUDE"), snap, 123_456_000)
    assert m.time_boot_ms == 123_456
    assert (m.roll, m.pitch, m.yaw) == pytest.approx((0.1, -0.2, 0.3), abs=1e-6)
    assert (m.rollspeed, m.pitchspeed, m.yawspeed) == pytest.approx((0.01, 0.02, -0.03), abs=1e-7)
    mq = decode(by_name("ATTITUDE_QUATERNION"), snap, 20_000)
    assert (mq.q1, mq.q2, mq.q3, mq.q4) == pytest.approx(q, abs=1e-7)
    assert mq.time_boot_ms == 20


def test_local_position_ned_is_the_snapshot_in_metres_ned():
    snap = FakeSnapshot(pos_ned_m=(1.5, -2.25, -1.0), vel_ned_m_s=(0.1, 0.2, -0.3))
    m = decode(by_name("LOCAL_POSITION_NED"), snap, 40_000)
    assert m.time_boot_ms == 40
    assert (m.x, m.y, m.z, m.vx, m.vy, m.vz) == pytest.approx((1.5, -2.25, -1.0, 0.1, 0.2, -0.3), abs=1e-6)
    assert by_name("LOCAL_POSITION_NED").last


def test_global_position_int_north_offset_is_an_arc_along_the_meridian():
    # 100 m north: latitude grows by 100 / R radians, longitude unchanged (closed form).
    snap = FakeSnapshot(pos_ned_m=(100.0, 0.0, -2.0), vel_ned_m_s=(0.5, -0.25, 0.1), q_wxyz=q_from_euler(0, 0, 0.3))
    m = decode(by_name("GLOBAL_POSITION_INT"), snap, 2_000_000)
    lat = HOME.lat_deg + math.degrees(100.0 / EARTH_RADIUS_M)
    assert m.lat == round(lat * 1e7)
    assert m.lon == round(HOME.lon_deg * 1e7)
    assert m.alt == 490_000 and m.relative_alt == 2_000
    assert (m.vx, m.vy, m.vz) == (50, -25, 10)
    assert m.hdg == round(math.degrees(0.3) * 100)
    assert m.time_boot_ms == 2000


def test_global_position_int_east_offset_follows_the_parallel():
    snap = FakeSnapshot(pos_ned_m=(0.0, 100.0, 0.0))
    m = decode(by_name("GLOBAL_POSITION_INT"), snap, 0)
    dlon = math.degrees(100.0 / (EARTH_RADIUS_M * math.cos(math.radians(HOME.lat_deg))))
    assert m.lon / 1e7 == pytest.approx(HOME.lon_deg + dlon, abs=2e-7)
    assert m.lat / 1e7 == pytest.approx(HOME.lat_deg, abs=2e-7)


def test_highres_imu_is_the_imu_sample_with_its_own_time_and_a_rotated_field():
    yaw90 = (math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4))
    snap = FakeSnapshot(accel_frd_m_s2=(0.1, -0.2, -9.7), gyro_frd_rad_s=(0.3, 0.2, 0.1), imu_t_s=1.234,
                        q_wxyz=yaw90)
    m = decode(by_name("HIGHRES_IMU"), snap, 1_240_000)
    assert m.time_usec == 1_234_000
    assert (m.xacc, m.yacc, m.zacc) == pytest.approx((0.1, -0.2, -9.7), abs=1e-6)
    assert (m.xgyro, m.ygyro, m.zgyro) == pytest.approx((0.3, 0.2, 0.1), abs=1e-7)
    # heading east: body x sees the field's east part, body y (right = south) minus its north part
    n, e, d = st.MAG_FIELD_NED_GAUSS
    assert (m.xmag, m.ymag, m.zmag) == pytest.approx((e, -n, d), abs=1e-6)
    assert m.pressure_alt == pytest.approx(488.0)
    assert m.fields_updated & 0x3F == 0x3F


def test_isa_pressure_matches_the_standard_atmosphere_table():
    assert st.pressure_hpa(0.0) == pytest.approx(1013.25)
    assert st.pressure_hpa(1000.0) == pytest.approx(898.75, abs=0.05)   # ISA table value


def test_heartbeat_flags_follow_px4():
    hb = by_name("HEARTBEAT")
    m = decode(hb, FakeSnapshot(), 0)
    assert (m.type, m.autopilot) == (mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4)
    assert m.base_mode == 1 | 4 | 8 | 16            # custom mode enabled + PX4's AUTO flags
    assert m.custom_mode == (4 << 16) | (3 << 24)   # AUTO.LOITER
    assert m.system_status == mavlink.MAV_STATE_STANDBY
    armed = FakeSnapshot(armed=True, main_mode=6, sub_mode=0, custom_mode=6 << 16)
    m = decode(hb, armed, 0)
    assert m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert m.custom_mode == 393216 and m.system_status == mavlink.MAV_STATE_ACTIVE
    m = decode(hb, replace(armed, failsafe=True), 0)
    assert m.system_status == mavlink.MAV_STATE_CRITICAL


def test_actuators_debug_vectors_and_targets():
    snap = FakeSnapshot(motor_thrust_norm=(0.1, 0.2, 0.3, 0.4), tau_d_est_frd_nm=(1e-3, -2e-3, 3e-4),
                        true_fd_ned_n=(0.5, 0.0, -0.1), att_target_thrust_norm=0.33,
                        att_target_q_wxyz=q_from_euler(0.05, 0, 0), landed_state=2)
    m = decode(by_name("ACTUATOR_OUTPUT_STATUS"), snap, 60_000)
    assert m.active == 0x0F and m.time_usec == 60_000
    assert m.actuator[:4] == pytest.approx([0.1, 0.2, 0.3, 0.4], abs=1e-7) and not any(m.actuator[4:])
    m = decode(by_name("DEBUG_VECT TAU_D"), snap, 60_000)
    assert (m.name, m.time_usec) == ("TAU_D", 60_000)
    assert (m.x, m.y, m.z) == pytest.approx((1e-3, -2e-3, 3e-4), rel=1e-6)
    m = decode(by_name("DEBUG_VECT TRUE_FD"), snap, 60_000)
    assert m.name == "TRUE_FD" and (m.x, m.z) == pytest.approx((0.5, -0.1), rel=1e-6)
    m = decode(by_name("ATTITUDE_TARGET"), snap, 60_000)
    assert m.thrust == pytest.approx(0.33) and m.q == pytest.approx(list(q_from_euler(0.05, 0, 0)), abs=1e-7)
    m = decode(by_name("EXTENDED_SYS_STATE"), snap, 0)
    assert m.landed_state == mavlink.MAV_LANDED_STATE_IN_AIR
    m = decode(by_name("SYS_STATUS"), snap, 0)
    assert m.voltage_battery == 7900 and m.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK
    m = decode(by_name("HOME_POSITION"), snap, 0)
    assert (m.latitude, m.longitude, m.altitude) == (473977420, 85455940, 488000)


def _count_dues(sched: st.StreamSchedule, seconds: float) -> dict[str, list[int]]:
    times: dict[str, list[int]] = {}
    for k in range(1, int(seconds * 500) + 1):
        t_us = k * 2000
        if t_us >= sched.next_any_us:
            for i in sched.due(t_us):
                times.setdefault(sched.streams[i].name, []).append(t_us)
    return times


def test_default_api_rates_over_one_second_of_steps():
    times = _count_dues(st.StreamSchedule("api"), 1.0)
    assert len(times["LOCAL_POSITION_NED"]) == 50
    assert len(times["ATTITUDE_QUATERNION"]) == 50
    assert len(times["HIGHRES_IMU"]) == 100
    assert len(times["DEBUG_VECT TAU_D"]) == 50 and len(times["DEBUG_VECT TRUE_FD"]) == 50
    assert len(times["SYS_STATUS"]) == 5
    assert "HOME_POSITION" not in times
    # 50 Hz falls exactly on the 20 ms ticks
    assert times["LOCAL_POSITION_NED"] == [20_000 * k for k in range(1, 51)]


def test_set_interval_off_default_clamped_and_per_message_id():
    sched = st.StreamSchedule("api")
    assert sched.set_interval(32, 100_000, 0)               # 10 Hz
    assert len(_count_dues(sched, 1.0)["LOCAL_POSITION_NED"]) == 10
    sched = st.StreamSchedule("api")
    assert sched.set_interval(32, -1, 0)
    assert "LOCAL_POSITION_NED" not in _count_dues(sched, 1.0)
    assert sched.interval_us(32) == -1
    assert sched.set_interval(32, 0, 0) and sched.interval_us(32) == 20_000   # back to default
    assert sched.set_interval(105, 100, 0) and sched.interval_us(105) == st.MIN_INTERVAL_US
    assert sched.set_interval(250, 200_000, 0)             # both DEBUG_VECTs share the id
    times = _count_dues(sched, 1.0)
    assert len(times["DEBUG_VECT TAU_D"]) == 5 and len(times["DEBUG_VECT TRUE_FD"]) == 5
    assert not sched.set_interval(9999, 1000, 0)
    assert sched.interval_us(9999) == 0


def test_gcs_role_is_leaner_and_roles_are_checked():
    gcs = _count_dues(st.StreamSchedule("gcs"), 2.0)
    assert "HIGHRES_IMU" not in gcs and len(gcs["LOCAL_POSITION_NED"]) == 10
    assert len(gcs["HOME_POSITION"]) == 1
    with pytest.raises(ValueError):
        st.StreamSchedule("other")


def test_local_position_ned_is_last_in_the_bundle_order():
    assert st.STREAMS[-1].name == "LOCAL_POSITION_NED"
    assert [sd.name for sd in st.STREAMS if sd.last] == ["LOCAL_POSITION_NED"]


def test_every_builder_accepts_the_real_simulator_snapshot():
    """The fake's fields are the facade's: every stream builds from a real Simulator snapshot."""
    from sitl_vehicle.params import load_params
    from sitl_vehicle.physics.wind import load_world
    from sitl_vehicle.simulator import Simulator
    sim = Simulator(load_params(), load_world("still"))
    for _ in range(5):
        sim.step()
    snap = sim.snapshot()
    for sd in st.STREAMS + (st.HEARTBEAT,):
        m = decode(sd, snap, 10_000)
        assert m.get_msgId() == sd.msg_id
    assert decode(by_name("HIGHRES_IMU"), snap, 10_000).time_usec == 10_000   # sample of step 5
    assert decode(by_name("HEARTBEAT"), snap, 0).custom_mode == sim.custom_mode
