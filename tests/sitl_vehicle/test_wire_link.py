"""The wire's UDP link: framing identical to pymavlink, robust parsing, peer following, signing."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as mavlink

from sitl_vehicle.wire.errors import LinkUrlError
from sitl_vehicle.wire.link import DATAGRAM_LIMIT_BYTES, Link, LinkUrl, parse_link_url
from wire_fakes import Client

KEY = bytes(range(32))


@pytest.fixture
def client():
    c = Client()
    yield c
    c.close()


def _link_to(client: Client, **kw) -> Link:
    return Link("api", LinkUrl("udpout", "127.0.0.1", client.port), **kw)


def _wait_messages(link: Link, n: int = 1) -> list:
    out: list = []
    for _ in range(200):          # bounded: loopback delivery is immediate
        out += link.receive()
        if len(out) >= n:
            break
    return out


def test_parse_link_url_accepts_udpout_udpin_and_names_the_bad_part():
    assert parse_link_url("udpout:127.0.0.1:14540") == LinkUrl("udpout", "127.0.0.1", 14540)
    assert parse_link_url("udpin:0.0.0.0:14550") == LinkUrl("udpin", "0.0.0.0", 14550)
    assert parse_link_url("udp:127.0.0.1:5") == LinkUrl("udpin", "127.0.0.1", 5)
    for bad, part in (("tcp:127.0.0.1:5", "scheme"), ("udpout:127.0.0.1", "expected"),
                      ("udpout:127.0.0.1:x", "port"), ("udpout:127.0.0.1:70000", "outside")):
        with pytest.raises(LinkUrlError, match=part):
            parse_link_url(bad)


def test_fast_framing_is_byte_identical_to_pymavlink(client):
    link = _link_to(client)
    ref = mavlink.MAVLink(None, 1, 1)
    cls = mavlink.MAVLink_local_position_ned_message
    fields = (1234, 0.5, -0.25, -1.0, 0.0, 0.0, 0.0)     # trailing zeros are trimmed by both
    link.queue_payload(cls.id, cls.crc_extra, cls.unpacker.pack(*fields))
    expected = ref.local_position_ned_encode(*fields).pack(ref)
    link.flush()
    link.close()
    got = b"".join(_drain(client))
    assert got == expected


def _drain(client: Client) -> list[bytes]:
    client.read()
    return client.datagrams


def test_signed_fast_frames_verify_with_the_key(client):
    link = _link_to(client, signing_key=KEY)
    verifier = Client(signing_key=KEY)
    cls = mavlink.MAVLink_attitude_message
    link.queue_payload(cls.id, cls.crc_extra, cls.unpacker.pack(20, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0))
    link.send(link.mav.statustext_encode(6, b"hello"))
    link.flush()
    raw = b"".join(_drain(client))
    msgs = verifier.rx.parse_buffer(raw)
    assert [m.get_type() for m in msgs] == ["ATTITUDE", "STATUSTEXT"]
    assert all(m.get_signed() for m in msgs)
    verifier.close()
    link.close()


def test_garbage_and_truncated_frames_are_counted_and_valid_ones_kept(client):
    link = Link("api", LinkUrl("udpin", "127.0.0.1", 0))
    addr = link.local_address
    hb = client.mav.heartbeat_encode(6, 8, 0, 0, 4).pack(client.mav)
    client.send_raw(b"\x00\x01garbage\xfe\xfd" + hb, addr)     # garbage then a valid frame
    client.send_raw(hb[:7], addr)                               # truncated frame on its own
    bad_crc = bytearray(hb)
    bad_crc[-1] ^= 0xFF
    client.send_raw(bytes(bad_crc), addr)
    msgs = _wait_messages(link, 1)
    for _ in range(50):
        msgs += link.receive()
    assert [m.get_type() for m in msgs] == ["HEARTBEAT"]
    assert link.rx_bad >= 3
    assert link.peer == ("127.0.0.1", client.port)      # answers the port the peer writes from
    link.close()


def test_truncated_frame_does_not_swallow_the_next_datagram(client):
    link = Link("api", LinkUrl("udpin", "127.0.0.1", 0))
    addr = link.local_address
    hb = client.mav.heartbeat_encode(6, 8, 0, 0, 4).pack(client.mav)
    client.send_raw(hb[:-3], addr)
    client.send_raw(hb, addr)
    msgs = _wait_messages(link, 1)
    assert [m.get_type() for m in msgs] == ["HEARTBEAT"]
    link.close()


def test_flush_packs_frames_into_datagrams_with_last_frames_at_the_end(client):
    link = _link_to(client)
    cls = mavlink.MAVLink_debug_vect_message
    for i in range(60):
        link.queue_payload(cls.id, cls.crc_extra, cls.unpacker.pack(i + 1, 1.0, 2.0, 3.0, b"TAU_D"),
                           last=(i == 0))
    link.flush()
    _drain(client)
    assert 1 < len(client.datagrams) < 60
    assert all(len(d) <= DATAGRAM_LIMIT_BYTES for d in client.datagrams)
    msgs = [m for d in client.datagrams for m in mavlink.MAVLink(None).parse_buffer(d)]
    assert [m.time_usec for m in msgs] == list(range(2, 61)) + [1]
    link.close()


def test_signing_drops_unsigned_and_wrongly_signed_but_accepts_heartbeat(client):
    link = Link("api", LinkUrl("udpin", "127.0.0.1", 0), signing_key=KEY)
    addr = link.local_address
    cmd = client.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    client.send(cmd, addr)                                        # unsigned
    wrong = Client(signing_key=bytes(32))
    wrong.send(cmd, addr)                                         # signed with another key
    good = Client(signing_key=KEY)
    good.send(cmd, addr)                                          # signed with the key
    client.send(client.mav.heartbeat_encode(6, 8, 0, 0, 4), addr)  # unsigned heartbeat is fine
    msgs = _wait_messages(link, 2)
    for _ in range(50):
        msgs += link.receive()
    assert sorted(m.get_type() for m in msgs) == ["COMMAND_LONG", "HEARTBEAT"]
    assert [m for m in msgs if m.get_type() == "COMMAND_LONG"][0].get_signed()
    assert link.rx_signature_rejected == 2
    wrong.close()
    good.close()
    link.close()


def test_with_signing_an_unsigned_heartbeat_does_not_redirect_the_telemetry(client):
    link = Link("api", LinkUrl("udpin", "127.0.0.1", 0), signing_key=KEY)
    addr = link.local_address
    good = Client(signing_key=KEY)
    good.send(good.mav.heartbeat_encode(6, 8, 0, 0, 4), addr)
    assert _wait_messages(link, 1)
    assert link.peer == ("127.0.0.1", good.port)
    client.send(client.mav.heartbeat_encode(6, 8, 0, 0, 4), addr)   # unsigned, accepted as input
    assert _wait_messages(link, 1)
    assert link.peer == ("127.0.0.1", good.port)
    good.close()
    link.close()


def test_one_receive_call_reads_a_bounded_batch(client):
    from sitl_vehicle.wire.link import RECEIVE_BATCH_DATAGRAMS
    link = Link("api", LinkUrl("udpin", "127.0.0.1", 0))
    hb = client.mav.heartbeat_encode(6, 8, 0, 0, 4)
    for _ in range(RECEIVE_BATCH_DATAGRAMS + 10):
        client.send(hb, link.local_address)
    first = link.receive()
    rest = _wait_messages(link, 10)
    assert len(first) == RECEIVE_BATCH_DATAGRAMS and len(rest) == 10
    link.close()


def test_frames_of_unknown_ids_are_returned_but_do_not_make_their_sender_the_peer(client):
    home = Client()
    link = _link_to(home)
    unknown = bytes((0xFD, 4, 0, 0, 7, 42, 1, 0xFF, 0x0F, 0)) + b"\x01\x02\x03\x04" + b"\xaa\xbb"   # id 4095
    client.send_raw(unknown, link.local_address)
    msgs = _wait_messages(link, 1)
    assert [type(m) for m in msgs] == [mavlink.MAVLink_unknown]
    assert link.rx_unknown_ids == 1
    assert link.peer == ("127.0.0.1", home.port)
    home.close()
    link.close()


def test_a_live_peer_keeps_the_link_and_the_configured_address_always_receives(client):
    now = [100.0]
    home = Client()
    link = Link("api", LinkUrl("udpout", "127.0.0.1", home.port), now=lambda: now[0])
    hb = client.mav.heartbeat_encode(6, 8, 0, 0, 4)
    client.send(hb, link.local_address)             # a writer on another port: learned
    assert _wait_messages(link, 1)
    assert link.peer == ("127.0.0.1", client.port)
    rogue = Client()
    rogue.send(rogue.mav.heartbeat_encode(6, 8, 0, 0, 4), link.local_address)
    assert _wait_messages(link, 1)
    assert link.peer == ("127.0.0.1", client.port) and link.peer_refused == 1
    link.send(link.mav.statustext_encode(6, b"both"))
    link.flush()
    assert [m.get_type() for m in client.read()] == ["STATUSTEXT"]
    assert [m.get_type() for m in home.read()] == ["STATUSTEXT"]     # the configured port, always
    assert rogue.read() == []
    from sitl_vehicle.wire.link import PEER_HOLD_S
    now[0] += PEER_HOLD_S                                 # the learned peer fell silent
    rogue.send(rogue.mav.heartbeat_encode(6, 8, 0, 0, 4), link.local_address)
    assert _wait_messages(link, 1)
    assert link.peer == ("127.0.0.1", rogue.port)
    rogue.close()
    home.close()
    link.close()
