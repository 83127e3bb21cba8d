"""Connection: framing, loss counting, signing, the tlog, URLs, signing-key files and the fast
decoder. In-process pipes: no sockets, no sleeps."""

from __future__ import annotations

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import all as mavlink2

from groundstation.link.connection import (Connection, ConnectionUrlError, LinkError, SigningKeyError,
                                           load_signing_key, loopback_pair, parse_connection_url)

from link_fakes import KEY, deliver, pair, peek_frames, take_frames


def test_messages_cross_the_pipe_as_mavlink2_with_our_ids():
    gcs, vehicle = pair()
    gcs.send(gcs.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
    frames = peek_frames(vehicle)
    msgs = vehicle.receive()
    assert [m.get_type() for m in msgs] == ["COMMAND_LONG"]
    assert frames[0][0] == 0xFD  # MAVLink 2 magic
    assert (msgs[0].get_srcSystem(), msgs[0].get_srcComponent()) == (255, 190)
    assert gcs.stats.packets_sent == 1 and vehicle.stats.packets_received == 1


@pytest.mark.parametrize("decode_only", [False, True], ids=["all", "decode_ids"])
def test_a_byte_stream_cut_anywhere_yields_every_message_once(decode_only):
    # TCP and serial deliver bytes, not frames: chunks end mid-frame and hold several frames
    gcs, vehicle = pair()
    if decode_only:
        gcs.decode_ids = frozenset({mavlink2.MAVLINK_MSG_ID_ATTITUDE})
    for i in range(5):
        vehicle.send(vehicle.mav.attitude_encode(i, 0.1 * i, 0, 0, 0, 0, 0))
    stream = b"".join(take_frames(gcs))
    got = []
    for start in range(0, len(stream), 23):  # 23 bytes: never a frame boundary (ATTITUDE frames are 40)
        deliver(gcs, stream[start:start + 23])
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
    (frame,) = take_frames(gcs)
    deliver(gcs, frame[:-1] + bytes([frame[-1] ^ 0xFF]))  # break the CRC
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
    with pytest.raises(SigningKeyError, match="holds 6 bytes, neither 64 hexadecimal characters nor 32 raw"):
        load_signing_key(bad)
    with pytest.raises(SigningKeyError, match="cannot read the signing key"):
        load_signing_key(tmp_path / "missing")
    assert not issubclass(SigningKeyError, LinkError)  # bad input (exit 2), not a link that failed (3)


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
    (frame,) = peek_frames(gcs)
    if mtype in ("ATTITUDE_QUATERNION", "HIGHRES_IMU"):
        assert frame[1] < msg.unpacker.size  # trailing zeros left out (MAVLink 2): the decoder must pad
    (fast,) = gcs.receive()
    (ref,) = Connection(loopback_pair()[0]).mav.parse_buffer(frame)
    assert type(fast).__name__ == "FastMessage" and fast.get_type() == ref.get_type() == mtype
    for name in ref.fieldnames:
        assert getattr(fast, name) == getattr(ref, name), name
    assert (fast.get_srcSystem(), fast.get_srcComponent(), fast.get_seq()) == (1, 1, 0)


def test_fast_decoder_rejects_a_bad_crc_and_signed_links_use_pymavlink():
    gcs, vehicle = pair()
    gcs.decode_ids = frozenset({mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED})
    vehicle.send(FAST_SAMPLES["LOCAL_POSITION_NED"](vehicle.mav))
    (frame,) = take_frames(gcs)
    deliver(gcs, frame[:12] + bytes([frame[12] ^ 0x01]) + frame[13:])  # a payload bit flips
    assert gcs.receive() == [] and gcs.stats.bad_data == 1
    signed, vehicle2 = pair(signing_key=KEY, accept_unsigned=False)
    vehicle2.setup_signing(KEY)
    signed.decode_ids = frozenset({mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED})
    vehicle2.send(FAST_SAMPLES["LOCAL_POSITION_NED"](vehicle2.mav))
    (m,) = signed.receive()
    assert type(m).__name__ != "FastMessage" and m.get_signed()
