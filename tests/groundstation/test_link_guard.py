"""The connection's guards against a hostile vehicle link (issue 13): with a key, unsigned, wrongly
signed and replayed telemetry is refused and counted, a forged far-future timestamp cannot lock the
vehicle out; on UDP a frame cut short by its datagram's end cannot swallow the next datagram."""

from __future__ import annotations

import struct

from pymavlink.dialects.v20 import all as mavlink2

from groundstation.link.connection import Connection, loopback_pair

from link_fakes import KEY, deliver


def _signed_pair(vehicle_key: bytes | None = KEY):
    a, b = loopback_pair()
    gcs = Connection(a, signing_key=KEY)
    vehicle = Connection(b, source_system=1, source_component=1, signing_key=vehicle_key)
    return gcs, vehicle


def _position(vehicle: Connection, t_ms: int = 20) -> bytes:
    vehicle.send(vehicle.mav.local_position_ned_encode(t_ms, 1.0, 2.0, -1.0, 0.0, 0.0, 0.0))
    (frame,) = _sent(vehicle)
    return frame


def _sent(vehicle: Connection) -> list[bytes]:
    """What ``vehicle`` wrote, taken off the pipe before the ground station reads it."""
    frames = []
    inbox = vehicle.transport.peer._inbox
    while inbox:
        frames.append(inbox.popleft())
    return frames


def test_unsigned_wrongly_signed_and_replayed_telemetry_is_refused_and_counted():
    gcs, vehicle = _signed_pair()
    _, plain = _signed_pair(vehicle_key=None)
    _, wrong = _signed_pair(vehicle_key=bytes(32))
    good = _position(vehicle, 20)
    for frame in (good, good, _position(plain, 40), _position(wrong, 60)):   # the second is a replay
        deliver(gcs, frame)
    msgs = gcs.receive()
    assert [m.time_boot_ms for m in msgs] == [20]
    s = gcs.stats
    assert (s.replayed, s.unsigned_rejected, s.bad_signature, s.unsigned_received) == (1, 1, 1, 0)


def test_a_forged_far_future_timestamp_does_not_lock_out_the_vehicle():
    gcs, vehicle = _signed_pair()
    forged = bytearray(_position(vehicle, 20))
    forged[-12:-6] = struct.pack("<Q", (1 << 48) - 1)[:6]        # the vehicle's stream, hash left wrong
    genuine = _position(vehicle, 40)
    deliver(gcs, bytes(forged))
    deliver(gcs, genuine)
    assert [m.time_boot_ms for m in gcs.receive()] == [40]
    assert gcs.stats.bad_signature == 1


def test_unsigned_radio_status_is_accepted_with_a_key():
    gcs, _ = _signed_pair()
    radio = mavlink2.MAVLink(None, srcSystem=51, srcComponent=68)   # a SiK radio injects it unsigned
    deliver(gcs, radio.radio_status_encode(200, 190, 100, 10, 20, 0, 0).pack(radio))
    assert [m.get_type() for m in gcs.receive()] == ["RADIO_STATUS"]
    assert gcs.stats.unsigned_received == 1


def test_a_udp_datagram_cut_mid_frame_does_not_swallow_the_next_one():
    a, b = loopback_pair()
    a.datagrams = True
    gcs, vehicle = Connection(a), Connection(b, source_system=1, source_component=1)
    vehicle.send(vehicle.mav.local_position_ned_encode(20, 1.0, 2.0, -1.0, 0.0, 0.0, 0.0))
    (whole,) = _sent(vehicle)
    deliver(gcs, whole[:15])     # a datagram that ends inside a frame (a hostile or broken sender)
    deliver(gcs, whole)
    assert [m.time_boot_ms for m in gcs.receive()] == [20]
    assert gcs.stats.bad_data == 1
