"""Link layer: framing, loss counting, signing, the tlog, heartbeats, commands with retries, parameters,
setpoint encoding, URLs and profiles. In-process pipes and a fake clock: no sockets, no sleeps."""

from __future__ import annotations

import math

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import all as mavlink2

from groundstation.link.connection import (Connection, ConnectionUrlError, LinkError, load_signing_key, loopback_pair,
                                           parse_connection_url)
from groundstation.link.profiles import (ARDUPILOT, PX4, AttitudeSetpointSender, SetpointError, get_profile,
                                         hover_thrust_warning, prepare_params)
from groundstation.link.session import (COMMAND_ACK_TIMEOUT_S, COMMAND_RETRIES, CommandError, NoLinkError, ParamError,
                                        Session)


class FakeClock:
    """Monotonic seconds that advance by ``step`` at every reading (so polling loops terminate)."""

    def __init__(self, step: float = 0.0):
        self.t = 100.0
        self.step = step

    def __call__(self) -> float:
        self.t += self.step
        return self.t


def pair(**gcs_kwargs):
    a, b = loopback_pair()
    gcs = Connection(a, **gcs_kwargs)
    vehicle = Connection(b, source_system=1, source_component=1)
    return gcs, vehicle


def vehicle_heartbeat(vehicle: Connection, armed: bool = False, custom_mode: int = 0):
    base = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink2.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    vehicle.send(vehicle.mav.heartbeat_encode(mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, base,
                                              custom_mode, mavlink2.MAV_STATE_STANDBY))


# -- connection ----------------------------------------------------------------------------------
def test_messages_cross_the_pipe_as_mavlink2_with_our_ids():
    gcs, vehicle = pair()
    gcs.send(gcs.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
    frames = vehicle.transport._inbox.copy()
    msgs = vehicle.receive()
    assert [m.get_type() for m in msgs] == ["COMMAND_LONG"]
    assert frames[0][0] == 0xFD  # MAVLink 2 magic
    assert (msgs[0]._header.srcSystem, msgs[0]._header.srcComponent) == (255, 190)
    assert gcs.stats.packets_sent == 1 and vehicle.stats.packets_received == 1


@pytest.mark.parametrize("decode_only", [False, True], ids=["all", "decode_ids"])
def test_a_byte_stream_cut_anywhere_yields_every_message_once(decode_only):
    # TCP and serial deliver bytes, not frames: chunks end mid-frame and hold several frames
    gcs, vehicle = pair()
    if decode_only:
        gcs.decode_ids = frozenset({mavlink2.MAVLINK_MSG_ID_ATTITUDE})
    for i in range(5):
        vehicle.send(vehicle.mav.attitude_encode(i, 0.1 * i, 0, 0, 0, 0, 0))
    stream = b"".join(gcs.transport._inbox)
    gcs.transport._inbox.clear()
    got = []
    for start in range(0, len(stream), 23):  # 23 bytes: never a frame boundary (ATTITUDE frames are 40)
        gcs.transport._inbox.append(stream[start:start + 23])
        got += gcs.receive()
    assert [m.time_boot_ms for m in got] == [0, 1, 2, 3, 4]
    assert gcs.stats.packets_lost == 0 and gcs.stats.bad_data == 0


def test_sequence_gaps_count_as_lost_packets():
    gcs, vehicle = pair()
    for i in range(4):
        vehicle.send(vehicle.mav.heartbeat_encode(2, 12, 0, 0, 3))
    vehicle.transport.drop_next_writes = 3  # three frames vanish on the way
    for i in range(6):
        vehicle.send(vehicle.mav.heartbeat_encode(2, 12, 0, 0, 3))
    gcs.receive()
    # 10 sent, frames 5-7 lost: 7 received, one gap of 3
    assert gcs.stats.packets_received == 7
    assert gcs.stats.packets_lost == 3
    assert gcs.stats.loss_fraction == pytest.approx(0.3)


def test_sequence_wraparound_is_not_loss():
    gcs, vehicle = pair()
    for _ in range(600):  # seq wraps 255 -> 0 twice
        vehicle.send(vehicle.mav.heartbeat_encode(2, 12, 0, 0, 3))
        gcs.receive()
    assert gcs.stats.packets_received == 600 and gcs.stats.packets_lost == 0


def test_corrupt_frame_is_counted_and_dropped():
    gcs, vehicle = pair()
    vehicle.send(vehicle.mav.heartbeat_encode(2, 12, 0, 0, 3))
    frame = bytearray(gcs.transport._inbox.pop())
    frame[-1] ^= 0xFF  # break the CRC
    gcs.transport._inbox.append(bytes(frame))
    assert gcs.receive() == []
    assert gcs.stats.bad_data == 1


def test_tlog_holds_both_directions_and_pymavlink_reads_it(tmp_path):
    path = tmp_path / "telemetry.tlog"
    gcs, vehicle = pair(tlog_path=path)
    gcs.send(gcs.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
    vehicle.send(vehicle.mav.command_ack_encode(400, 0, 0, 0, 255, 190))
    gcs.receive()
    gcs.close()
    log = mavutil.mavlink_connection(str(path))
    types = []
    while True:
        m = log.recv_match()
        if m is None:
            break
        types.append(m.get_type())
    assert types == ["COMMAND_LONG", "COMMAND_ACK"]


KEY = bytes(range(32))


def test_signed_link_accepts_the_right_key_and_drops_a_wrong_one():
    gcs, vehicle = pair(signing_key=KEY, accept_unsigned=False)
    vehicle.setup_signing(KEY)
    vehicle.send(vehicle.mav.heartbeat_encode(2, 12, 0, 0, 3))
    msgs = gcs.receive()
    assert len(msgs) == 1 and msgs[0].get_signed()
    vehicle.setup_signing(bytes(32))  # wrong key
    vehicle.send(vehicle.mav.heartbeat_encode(2, 12, 0, 0, 3))
    assert gcs.receive() == [] and gcs.stats.bad_data == 1


def test_unsigned_frames_pass_only_when_allowed():
    strict, vehicle = pair(signing_key=KEY, accept_unsigned=False)
    vehicle.send(vehicle.mav.heartbeat_encode(2, 12, 0, 0, 3))
    assert strict.receive() == []
    lenient, vehicle2 = pair(signing_key=KEY, accept_unsigned=True)
    vehicle2.send(vehicle2.mav.heartbeat_encode(2, 12, 0, 0, 3))
    assert len(lenient.receive()) == 1 and lenient.stats.unsigned_received == 1


def test_what_we_send_is_signed_with_the_key():
    gcs, vehicle = pair(signing_key=KEY)
    vehicle.setup_signing(KEY, accept_unsigned=False)
    gcs.send(gcs.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
    msgs = vehicle.receive()
    assert len(msgs) == 1 and msgs[0].get_signed()


@pytest.mark.parametrize("url, kind, port", [
    ("udpin:127.0.0.1:14540", "udpin", 14540), ("udpout:10.0.0.2:14550", "udpout", 14550),
    ("udpin:0.0.0.0:0", "udpin", 0), ("tcp:127.0.0.1:5760", "tcp", 5760), ("udp:localhost:14550", "udp", 14550),
])
def test_good_urls(url, kind, port):
    spec = parse_connection_url(url)
    assert (spec.kind, spec.port) == (kind, port) and str(spec) == url


def test_serial_urls():
    assert parse_connection_url("/dev/ttyACM0").device == "/dev/ttyACM0"
    spec = parse_connection_url("/dev/ttyUSB0,921600")
    assert (spec.kind, spec.device, spec.baud) == ("serial", "/dev/ttyUSB0", 921600)


@pytest.mark.parametrize("url, problem", [
    ("", "empty"), ("udpin:14540", "expected udpin:HOST:PORT"), ("udpin:127.0.0.1:x", "integer"),
    ("udpout:127.0.0.1:0", "1..65535"), ("tcp://127.0.0.1:5760", "without '//'"), ("14540", "expected"),
    ("/dev/ttyUSB0,fast", "baud rate"),
])
def test_bad_urls(url, problem):
    with pytest.raises(ConnectionUrlError, match=problem):
        parse_connection_url(url)


def test_signing_key_file_forms(tmp_path):
    hexfile = tmp_path / "k.hex"
    hexfile.write_text(KEY.hex() + "\n")
    raw = tmp_path / "k.bin"
    raw.write_bytes(KEY)
    bad = tmp_path / "k.txt"
    bad.write_text("secret")
    assert load_signing_key(hexfile) == KEY
    assert load_signing_key(raw) == KEY
    with pytest.raises(LinkError, match="64 hexadecimal"):
        load_signing_key(bad)
    with pytest.raises(LinkError, match="cannot read"):
        load_signing_key(tmp_path / "missing")


# -- session -------------------------------------------------------------------------------------
def session_pair(step: float = 0.0):
    gcs, vehicle = pair()
    clock = FakeClock(step)
    return Session(gcs, clock=clock), vehicle, clock


def sent(vehicle: Connection, mtype: str):
    return [m for m in vehicle.receive() if m.get_type() == mtype]


def test_heartbeat_goes_out_once_per_second():
    session, vehicle, clock = session_pair()
    session.poll()
    first = sent(vehicle, "HEARTBEAT")
    assert len(first) == 1
    assert (first[0].type, first[0].autopilot) == (mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID)
    clock.t += 0.5
    session.poll()
    assert sent(vehicle, "HEARTBEAT") == []
    clock.t += 0.5
    session.poll()
    assert len(sent(vehicle, "HEARTBEAT")) == 1


def test_locks_onto_the_vehicle_and_ignores_other_systems():
    session, vehicle, clock = session_pair()
    seen = []
    session.on("ATTITUDE", seen.append)
    # a second ground station's heartbeat must not be taken for the vehicle
    vehicle.mav.srcSystem, vehicle.mav.srcComponent = 254, 190
    vehicle.send(vehicle.mav.heartbeat_encode(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 4))
    session.poll()
    assert session.vehicle.heartbeats == 0
    vehicle.mav.srcSystem, vehicle.mav.srcComponent = 1, 1
    vehicle_heartbeat(vehicle, armed=True, custom_mode=6 << 16)
    session.poll()
    assert (session.vehicle.system_id, session.vehicle.component_id) == (1, 1)
    assert session.vehicle.armed and session.vehicle.custom_mode == 393216
    vehicle.mav.srcSystem = 7
    vehicle.send(vehicle.mav.attitude_encode(0, 0, 0, 0, 0, 0, 0))
    vehicle.mav.srcSystem = 1
    vehicle.send(vehicle.mav.attitude_encode(0, 0.1, 0, 0, 0, 0, 0))
    session.poll()
    assert [m.roll for m in seen] == [pytest.approx(0.1)]


def test_no_heartbeat_raises_nolink_naming_the_url():
    session, vehicle, clock = session_pair(step=0.05)
    with pytest.raises(NoLinkError, match=r"no heartbeat from a vehicle on udpin:1.2.3.4:5 within 2 s"):
        session.wait_heartbeat(2.0, "udpin:1.2.3.4:5")


def commands(vehicle: Connection):
    return [m for m in vehicle.receive() if m.get_type() == "COMMAND_LONG"]


def test_unanswered_command_is_retransmitted_with_confirmation_incremented():
    session, vehicle, clock = session_pair()
    vehicle_heartbeat(vehicle)
    session.poll()
    pending = session.start_command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    first = commands(vehicle)
    assert [(m.command, m.confirmation, m.param1) for m in first] == [(400, 0, 1.0)]
    assert (first[0].target_system, first[0].target_component) == (1, 1)
    clock.t += COMMAND_ACK_TIMEOUT_S * 0.9
    session.poll()
    assert commands(vehicle) == []  # not yet
    clock.t += COMMAND_ACK_TIMEOUT_S * 0.2
    session.poll()
    assert [m.confirmation for m in commands(vehicle)] == [1]
    vehicle.send(vehicle.mav.command_ack_encode(400, mavlink2.MAV_RESULT_ACCEPTED, 0, 0, 255, 190))
    session.poll()
    assert pending.done and pending.accepted
    pending.check()


def test_command_gives_up_after_the_retries():
    session, vehicle, clock = session_pair()
    vehicle_heartbeat(vehicle)
    session.poll()
    pending = session.start_command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    for _ in range(COMMAND_RETRIES + 2):
        clock.t += COMMAND_ACK_TIMEOUT_S + 0.01
        session.poll()
    confirmations = [m.confirmation for m in commands(vehicle)]
    assert confirmations == [0, 1, 2, 3][: COMMAND_RETRIES + 1]
    assert pending.done and pending.result is None
    with pytest.raises(CommandError, match="MAV_CMD_COMPONENT_ARM_DISARM not acknowledged: no COMMAND_ACK") as info:
        pending.check()
    assert info.value.command == 400 and info.value.result is None


def test_denied_command_raises_with_the_result():
    session, vehicle, clock = session_pair()
    vehicle_heartbeat(vehicle)
    session.poll()

    def deny():
        for m in commands(vehicle):
            vehicle.send(vehicle.mav.command_ack_encode(m.command, mavlink2.MAV_RESULT_DENIED, 0, 0, 255, 190))

    with pytest.raises(CommandError, match="MAV_CMD_DO_SET_MODE refused: MAV_RESULT_DENIED") as info:
        session.command(mavlink2.MAV_CMD_DO_SET_MODE, 1, 6, 0, idle=deny)
    assert info.value.result == mavlink2.MAV_RESULT_DENIED


def test_in_progress_stops_retransmission_until_the_final_ack():
    session, vehicle, clock = session_pair()
    vehicle_heartbeat(vehicle)
    session.poll()
    pending = session.start_command(mavlink2.MAV_CMD_NAV_LAND)
    commands(vehicle)
    vehicle.send(vehicle.mav.command_ack_encode(21, mavlink2.MAV_RESULT_IN_PROGRESS, 30, 0, 255, 190))
    session.poll()
    clock.t += 3 * COMMAND_ACK_TIMEOUT_S
    session.poll()
    assert commands(vehicle) == [] and not pending.done and pending.progress == 30
    vehicle.send(vehicle.mav.command_ack_encode(21, mavlink2.MAV_RESULT_ACCEPTED, 100, 0, 255, 190))
    session.poll()
    assert pending.accepted


def test_ack_for_another_ground_station_is_ignored():
    session, vehicle, clock = session_pair()
    vehicle_heartbeat(vehicle)
    session.poll()
    pending = session.start_command(400, 1.0)
    vehicle.send(vehicle.mav.command_ack_encode(400, mavlink2.MAV_RESULT_ACCEPTED, 0, 0, 254, 190))
    session.poll()
    assert not pending.done


def test_ack_and_param_value_from_another_system_are_ignored():
    session, vehicle, clock = session_pair()
    vehicle_heartbeat(vehicle)
    session.poll()
    pending = session.start_command(400, 1.0)
    vehicle.mav.srcSystem = 7  # a second vehicle (or a companion) answering its own ground station
    vehicle.send(vehicle.mav.command_ack_encode(400, mavlink2.MAV_RESULT_DENIED, 0, 0, 255, 190))
    vehicle.send(vehicle.mav.param_value_encode(b"COM_OF_LOSS_T", 9.0, mavlink2.MAV_PARAM_TYPE_REAL32, 1, 0))
    session.poll()
    assert not pending.done and "COM_OF_LOSS_T" not in session._params
    vehicle.mav.srcSystem = 1
    vehicle.send(vehicle.mav.command_ack_encode(400, mavlink2.MAV_RESULT_ACCEPTED, 0, 0, 255, 190))
    vehicle.send(vehicle.mav.param_value_encode(b"COM_OF_LOSS_T", 0.5, mavlink2.MAV_PARAM_TYPE_REAL32, 1, 0))
    session.poll()
    assert pending.accepted and session._params["COM_OF_LOSS_T"] == pytest.approx(0.5)


def test_message_interval_request_in_microseconds():
    session, vehicle, clock = session_pair()
    vehicle_heartbeat(vehicle)
    session.poll()
    session.set_message_interval(mavlink2.MAVLINK_MSG_ID_HIGHRES_IMU, 100.0)
    (m,) = commands(vehicle)
    assert (m.command, m.param1, m.param2) == (mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, 105.0, 10000.0)


class ParamVehicle:
    """Answers PARAM_REQUEST_READ / PARAM_SET from a dict, as an autopilot does (echo on set)."""

    def __init__(self, vehicle: Connection, params: dict, read_only=()):
        self.vehicle, self.params, self.read_only = vehicle, params, set(read_only)

    def __call__(self):
        for m in self.vehicle.receive():
            if m.get_type() == "PARAM_SET" and m.param_id not in self.read_only:
                self.params[m.param_id] = m.param_value
            if m.get_type() in ("PARAM_SET", "PARAM_REQUEST_READ") and m.param_id in self.params:
                self.vehicle.send(self.vehicle.mav.param_value_encode(
                    m.param_id.encode(), self.params[m.param_id], mavlink2.MAV_PARAM_TYPE_INT32, len(self.params), 0))


def param_session(params, read_only=()):
    session, vehicle, clock = session_pair(step=0.01)
    vehicle_heartbeat(vehicle)
    session.poll()
    responder = ParamVehicle(vehicle, params, read_only)
    original = session.connection.transport.read

    def read():  # the vehicle answers whenever the ground station looks
        responder()
        return original()
    session.connection.transport.read = read
    return session


def test_ardupilot_profile_sets_guid_options_bit_3():
    params = {"GUID_OPTIONS": 1.0}
    session = param_session(params)
    changes = prepare_params(session, ARDUPILOT)
    assert params["GUID_OPTIONS"] == 9.0  # bit 0 kept, bit 3 (8) added
    assert changes and "GUID_OPTIONS 1 -> 9" in changes[0]
    assert prepare_params(session, ARDUPILOT) == []  # already set: nothing to change
    assert prepare_params(session, PX4) == []  # PX4 needs nothing


def test_read_only_parameter_is_an_error():
    session = param_session({"GUID_OPTIONS": 0.0}, read_only={"GUID_OPTIONS"})
    with pytest.raises(ParamError, match="GUID_OPTIONS: set to 8, vehicle reports 0"):
        prepare_params(session, ARDUPILOT)


def test_missing_parameter_is_an_error():
    session = param_session({})
    with pytest.raises(ParamError, match="GUID_OPTIONS: no PARAM_VALUE"):
        session.read_param("GUID_OPTIONS", timeout_s=0.05, retries=1)


def test_hover_throttle_mismatch_is_warned_with_the_thrust_to_set():
    # the mission hovers at 0.154 * 9.81 / 4.6 = 0.328 of max_thrust_n
    assert hover_thrust_warning(param_session({"MOT_THST_HOVER": 0.35}), ARDUPILOT, 0.154, 4.6) is None  # 7 % off
    w = hover_thrust_warning(param_session({"MOT_THST_HOVER": 0.5}), ARDUPILOT, 0.154, 4.6)  # 34 % off
    assert w is not None and "MOT_THST_HOVER is 0.50" in w
    assert "set vehicle.max_thrust_n to 3.02 N" in w  # 0.154 * 9.81 / 0.5 = 3.021 N
    assert hover_thrust_warning(param_session({}), ARDUPILOT, 0.154, 4.6) is None  # not published: no comparison
    assert hover_thrust_warning(param_session({"MOT_THST_HOVER": 0.5}), PX4, 0.154, 4.6) is None  # PX4 has none


# -- profiles and setpoints ----------------------------------------------------------------------
def test_profiles_hold_the_documented_numbers():
    assert PX4.offboard_set_mode == (1.0, 6.0, 0.0)
    assert PX4.offboard_custom_mode == 393216 and PX4.is_offboard(393216)
    assert not PX4.is_offboard((4 << 16) | (3 << 24))
    assert PX4.mode_name((4 << 16) | (6 << 24)) == "AUTO.LAND"
    assert ARDUPILOT.offboard_set_mode == (1.0, 20.0, 0.0) and ARDUPILOT.is_offboard(20)
    assert ARDUPILOT.mode_name(20) == "GUIDED_NOGPS" and ARDUPILOT.land_set_mode[1] == 9.0
    assert PX4.attitude_type_mask == ARDUPILOT.attitude_type_mask == 7  # the three body-rate bits
    assert get_profile("px4") is PX4
    with pytest.raises(ValueError, match="unknown autopilot"):
        get_profile("inav")


def test_setpoint_is_mavlink2_signed_normalized_and_ignores_rates():
    gcs, vehicle = pair(signing_key=KEY)
    vehicle.setup_signing(KEY, accept_unsigned=False)
    session = Session(gcs, clock=FakeClock(), target_system=1)
    sender = AttitudeSetpointSender(session, PX4, max_thrust_n=4.6)
    norm = sender.send((2.0, 0.0, 0.0, 0.0), 2.3, time_boot_ms=1234)  # unnormalized q on purpose
    frame = vehicle.transport._inbox[0]
    (m,) = vehicle.receive()
    assert frame[0] == 0xFD and m.get_signed()  # not the MAVLink 1 fallback of a stray positional arg
    assert m.get_type() == "SET_ATTITUDE_TARGET"
    assert m.type_mask == 7 and m.time_boot_ms == 1234
    assert list(m.q) == [1.0, 0.0, 0.0, 0.0]
    assert m.thrust == pytest.approx(0.5) and norm == pytest.approx(0.5)  # 2.3 N / 4.6 N
    assert sender.applied_thrust_n == pytest.approx(2.3)


def test_setpoint_thrust_is_clipped_and_nan_refused():
    session = Session(pair()[0], clock=FakeClock(), target_system=1)
    sender = AttitudeSetpointSender(session, PX4, 4.6)
    assert sender.send((1, 0, 0, 0), 10.0) == 1.0
    assert sender.send((1, 0, 0, 0), -1.0) == 0.0
    with pytest.raises(SetpointError):
        sender.send((1, 0, 0, math.nan), 1.0)
    with pytest.raises(SetpointError):
        sender.send((1, 0, 0, 0), math.inf)


def test_undecoded_types_are_counted_logged_and_not_delivered(tmp_path):
    path = tmp_path / "t.tlog"
    gcs, vehicle = pair(tlog_path=path)
    session = Session(gcs, clock=FakeClock())
    got = []
    session.on("ATTITUDE_QUATERNION", got.append)
    ids = session.decode_only_handled()
    assert mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION in ids and mavlink2.MAVLINK_MSG_ID_ATTITUDE not in ids
    vehicle.send(vehicle.mav.attitude_encode(0, 0, 0, 0, 0, 0, 0))  # not handled: skipped
    vehicle.send(vehicle.mav.attitude_quaternion_encode(0, 1, 0, 0, 0, 0, 0, 0))
    vehicle.transport.drop_next_writes = 1
    vehicle.send(vehicle.mav.attitude_encode(0, 0, 0, 0, 0, 0, 0))  # lost on the way
    vehicle.send(vehicle.mav.attitude_encode(0, 0, 0, 0, 0, 0, 0))
    session.poll()
    assert len(got) == 1
    assert gcs.stats.packets_received == 3 and gcs.stats.packets_lost == 1  # skipped frames still count
    assert session.counts_by_type()["ATTITUDE"] == 2
    gcs.close()
    log = mavutil.mavlink_connection(str(path))
    logged = []
    while (m := log.recv_match()) is not None:
        logged.append(m.get_type())
    assert logged.count("ATTITUDE") == 2 and logged.count("ATTITUDE_QUATERNION") == 1


FAST_SAMPLES = {
    "LOCAL_POSITION_NED": lambda mav: mav.local_position_ned_encode(123456, 1.5, -2.25, -1.0, 0.1, -0.2, 0.0),
    "ATTITUDE_QUATERNION": lambda mav: mav.attitude_quaternion_encode(99, 0.9, 0.1, -0.2, 0.3, 0.01, 0.02, 0.03,
                                                                      [0.0, 0.0, 0.0, 0.0]),
    "HIGHRES_IMU": lambda mav: mav.highres_imu_encode(2**40 + 7, 0.1, -0.2, -9.81, 0.01, 0.02, 0.03, 0.2, 0.0, 0.4,
                                                      1013.25, 0.0, 488.0, 15.0, 0x1FFF, 0),
    "DEBUG_VECT": lambda mav: mav.debug_vect_encode(b"TAU_D", 5000, 1e-3, -2e-3, 0.0),
    "EXTENDED_SYS_STATE": lambda mav: mav.extended_sys_state_encode(0, mavlink2.MAV_LANDED_STATE_IN_AIR),
}


@pytest.mark.parametrize("mtype", sorted(FAST_SAMPLES))
def test_fast_decoder_agrees_with_pymavlink(mtype):
    gcs, vehicle = pair()
    gcs.decode_ids = frozenset({getattr(mavlink2, f"MAVLINK_MSG_ID_{mtype}")})
    msg = FAST_SAMPLES[mtype](vehicle.mav)
    vehicle.send(msg)
    frame = gcs.transport._inbox[0]
    if mtype in ("ATTITUDE_QUATERNION", "HIGHRES_IMU"):
        assert frame[1] < msg.unpacker.size  # trailing zeros left out (MAVLink 2): the decoder must pad
    (fast,) = gcs.receive()
    (ref,) = Connection(loopback_pair()[0]).mav.parse_buffer(frame)
    assert type(fast).__name__ == "FastMessage" and fast.get_type() == ref.get_type() == mtype
    for name in ref.fieldnames:
        assert getattr(fast, name) == getattr(ref, name), name
    assert (fast._header.srcSystem, fast._header.srcComponent, fast._header.seq) == (1, 1, 0)


def test_fast_decoder_rejects_a_bad_crc_and_signed_links_use_pymavlink():
    gcs, vehicle = pair()
    gcs.decode_ids = frozenset({mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED})
    vehicle.send(FAST_SAMPLES["LOCAL_POSITION_NED"](vehicle.mav))
    frame = bytearray(gcs.transport._inbox.pop())
    frame[12] ^= 0x01  # a payload bit flips
    gcs.transport._inbox.append(bytes(frame))
    assert gcs.receive() == [] and gcs.stats.bad_data == 1
    signed, vehicle2 = pair(signing_key=KEY, accept_unsigned=False)
    vehicle2.setup_signing(KEY)
    signed.decode_ids = frozenset({mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED})
    vehicle2.send(FAST_SAMPLES["LOCAL_POSITION_NED"](vehicle2.mav))
    (m,) = signed.receive()
    assert type(m).__name__ != "FastMessage" and m.get_signed()
