"""The server's guards against other senders (issue 13, items 4 and 5): a second system while one
flies in OFFBOARD, and signed frames that are unsigned, wrongly signed, replayed or forged to
poison a stream's timestamp."""

from __future__ import annotations

import struct

from pymavlink.dialects.v20 import common as mavlink

from sitl_vehicle.wire.geo import GeoPoint, LocalProjection
from sitl_vehicle.wire.link import Link, LinkUrl
from sitl_vehicle.wire.server import VehicleServer
from test_wire_server import Rig, cmd, of_type, sat
from wire_fakes import Client

M = mavlink
KEY = bytes(range(7, 39))
ROGUE_SYSID = 42


def _offboard(rig: Rig) -> None:
    rig.sim.offboard_ok = True
    acks = of_type(rig.to_api(cmd(rig.api_client, M.MAV_CMD_DO_SET_MODE, 1, 6)), "COMMAND_ACK")
    assert acks[0].result == M.MAV_RESULT_ACCEPTED
    assert rig.server.controller_sysid == 255


def _rogue() -> Client:
    c = Client()
    c.mav.srcSystem = ROGUE_SYSID
    return c


def _from_rogue(rig: Rig, rogue: Client, msg) -> list:
    """Send ``msg`` from the rogue; what the flying ground station (the API peer) received."""
    rig.to_api(msg, rogue)
    return rig.api_client.read()


def test_a_second_system_is_refused_while_one_flies_offboard():
    rig, rogue = Rig(), _rogue()
    try:
        _offboard(rig)
        rig.to_api(sat(rig.api_client, thrust=0.4))
        steps, setpoints = rig.sim.steps, len(rig.sim.setpoints)
        seen = _from_rogue(rig, rogue, sat(rogue, thrust=0.9))
        assert len(rig.sim.setpoints) == setpoints and rig.sim.steps == steps   # not applied, no lockstep advance
        texts = [m.text for m in of_type(seen, "STATUSTEXT")]
        assert any(f"from system {ROGUE_SYSID} refused: system 255 flies" in t for t in texts), texts
        seen = _from_rogue(rig, rogue, cmd(rogue, M.MAV_CMD_COMPONENT_ARM_DISARM, 0))
        acks = of_type(seen, "COMMAND_ACK")
        assert [(a.result, a.target_system) for a in acks] == [(M.MAV_RESULT_DENIED, ROGUE_SYSID)]
        seen = _from_rogue(rig, rogue, cmd(rogue, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION))
        assert [a.result for a in of_type(seen, "COMMAND_ACK")] == [M.MAV_RESULT_ACCEPTED]   # reading is fine
        assert rig.server.tally.rejected["other_sender"] == 2
        rig.to_api(cmd(rig.api_client, M.MAV_CMD_NAV_LAND))       # the controller lands: the hold ends
        seen = _from_rogue(rig, rogue, cmd(rogue, M.MAV_CMD_COMPONENT_ARM_DISARM, 0))
        assert [a.result for a in of_type(seen, "COMMAND_ACK")] == [M.MAV_RESULT_ACCEPTED]
    finally:
        rogue.close()
        rig.close()


def test_allow_other_senders_accepts_them_as_px4_does():
    rig, rogue = Rig(), _rogue()
    rig.server.allow_other_senders = True
    try:
        _offboard(rig)
        _from_rogue(rig, rogue, sat(rogue, thrust=0.75))
        assert rig.sim.setpoints[-1][1] == 0.75
        assert rig.server.tally.rejected["other_sender"] == 0
    finally:
        rogue.close()
        rig.close()


def _signed_rig() -> tuple[VehicleServer, Link, Client]:
    from wire_fakes import FakeSimulator
    client = Client(KEY)
    api = Link("api", LinkUrl("udpout", "127.0.0.1", client.port), signing_key=KEY)
    server = VehicleServer(FakeSimulator(), api, None, LocalProjection(GeoPoint(47.0, 8.0, 400.0)), lockstep=True,
                           log=lambda text: None)
    return server, api, client


def _deliver(server: VehicleServer, link: Link, data: bytes, sender: Client) -> None:
    sender.send_raw(data, link.local_address)
    before = link.rx_datagrams
    for _ in range(100):   # bounded: loopback delivery is immediate
        server.poll(0.01)
        if link.rx_datagrams > before:
            return


def test_unsigned_wrongly_signed_and_replayed_setpoints_are_refused_and_counted():
    server, api, client = _signed_rig()
    wrong, plain = Client(bytes(32)), Client()
    try:
        frame = sat(client).pack(client.mav)
        _deliver(server, api, frame, client)
        assert len(server.sim.setpoints) == 1
        _deliver(server, api, frame, client)                                  # the same frame again
        _deliver(server, api, sat(plain).pack(plain.mav), plain)              # unsigned
        _deliver(server, api, sat(wrong).pack(wrong.mav), wrong)              # another key
        assert len(server.sim.setpoints) == 1
        assert (api.rx_replayed, api.rx_unsigned_rejected, api.rx_bad_signature) == (1, 1, 1)
        assert server.summary()["rejected"] == {"replayed": 1, "unsigned": 1, "bad_signature": 1}
    finally:
        for c in (client, wrong, plain):
            c.close()
        api.close()


def test_a_forged_far_future_timestamp_does_not_lock_out_the_genuine_sender():
    """pymavlink's own check stores the timestamp before it checks the hash: one forged frame
    with the ground station's (link, system, component) and timestamp 2^48 - 1 refused every
    genuine frame after it."""
    server, api, client = _signed_rig()
    forger = Client()
    try:
        frame = bytearray(sat(client).pack(client.mav))
        frame[-12:-6] = struct.pack("<Q", (1 << 48) - 1)[:6]                  # timestamp, hash left wrong
        _deliver(server, api, bytes(frame), forger)
        _deliver(server, api, sat(client).pack(client.mav), client)
        assert api.rx_bad_signature == 1
        assert len(server.sim.setpoints) == 1
    finally:
        forger.close()
        client.close()
        api.close()
