"""The server against a scripted simulator, over UDP sockets in this process: commands and
their ACKs, setpoints (validation, lockstep advance, bundle order), parameters, small services,
and the robustness rules."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

from sitl_vehicle.wire.geo import GeoPoint, LocalProjection
from sitl_vehicle.wire.link import Link, LinkUrl
from sitl_vehicle.wire.server import CAPABILITIES, VehicleServer
from wire_fakes import Client, FakeSimulator

M = mavlink


class Rig:
    def __init__(self, lockstep: bool = True, signing_key: bytes | None = None) -> None:
        self.sim = FakeSimulator()
        self.api_client = Client(signing_key)
        self.gcs_client = Client(signing_key)
        api = Link("api", LinkUrl("udpout", "127.0.0.1", self.api_client.port), signing_key=signing_key)
        gcs = Link("gcs", LinkUrl("udpout", "127.0.0.1", self.gcs_client.port), signing_key=signing_key,
                   link_id=1)
        self.server = VehicleServer(self.sim, api, gcs, LocalProjection(GeoPoint(47.0, 8.0, 400.0)),
                                    lockstep=lockstep, log=lambda text: None)
        self.api, self.gcs = self.server.endpoints

    def to_api(self, msg, client: Client | None = None) -> list:
        """Send one message to the API link, let the server handle it, return what came back."""
        c = client or self.api_client
        c.send(msg, self.api.link.local_address)
        for _ in range(100):                    # bounded: loopback delivery is immediate
            before = self.api.link.rx_datagrams
            self.server.poll(0.01)
            if self.api.link.rx_datagrams > before:
                break
        return c.read()

    def close(self) -> None:
        for c in (self.api_client, self.gcs_client):
            c.close()
        for ep in self.server.endpoints:
            ep.link.close()


@pytest.fixture
def rig():
    r = Rig()
    yield r
    r.close()


def of_type(msgs, name):
    return [m for m in msgs if m.get_type() == name]


def cmd(c: Client, command: int, *params: float, target=(1, 1)):
    p = list(params) + [0.0] * (7 - len(params))
    return c.mav.command_long_encode(target[0], target[1], command, 0, *p)


def sat(c: Client, q=(1.0, 0.0, 0.0, 0.0), thrust=0.3, mask=7, target=(1, 1)):
    return c.mav.set_attitude_target_encode(0, target[0], target[1], mask, list(q), 0.0, 0.0, 0.0, thrust)


def test_unknown_command_gets_unsupported(rig):
    acks = of_type(rig.to_api(cmd(rig.api_client, 31000)), "COMMAND_ACK")
    assert [(a.command, a.result) for a in acks] == [(31000, M.MAV_RESULT_UNSUPPORTED)]
    assert (acks[0].target_system, acks[0].target_component) == (255, 190)


def test_arm_accepted_and_refusal_has_a_reason(rig):
    acks = of_type(rig.to_api(cmd(rig.api_client, 400, 1)), "COMMAND_ACK")
    assert acks[0].result == M.MAV_RESULT_ACCEPTED and rig.sim.state.armed
    rig.sim.arm_ok = False
    rig.sim.state = rig.sim.state.__class__()
    out = rig.to_api(cmd(rig.api_client, 400, 1))
    assert of_type(out, "COMMAND_ACK")[0].result == M.MAV_RESULT_TEMPORARILY_REJECTED
    texts = [t.text for t in of_type(out, "STATUSTEXT")]
    assert texts == ["Arming denied: test"]          # the simulator's own text, not a second copy
    out = rig.to_api(cmd(rig.api_client, 400, 1, 21196))  # forced
    assert of_type(out, "COMMAND_ACK")[0].result == M.MAV_RESULT_ACCEPTED
    out = rig.to_api(cmd(rig.api_client, 400, 3))
    assert of_type(out, "COMMAND_ACK")[0].result == M.MAV_RESULT_DENIED


def test_offboard_refused_then_accepted(rig):
    out = rig.to_api(cmd(rig.api_client, 176, 1, 6, 0))
    assert of_type(out, "COMMAND_ACK")[0].result == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert "OFFBOARD refused" in of_type(out, "STATUSTEXT")[0].text
    rig.sim.offboard_ok = True
    out = rig.to_api(cmd(rig.api_client, 176, 1, 6, 0))
    assert of_type(out, "COMMAND_ACK")[0].result == M.MAV_RESULT_ACCEPTED
    assert rig.sim.state.main_mode == 6
    out = rig.to_api(cmd(rig.api_client, 176, 0, 6, 0))      # no custom-mode flag
    assert of_type(out, "COMMAND_ACK")[0].result == M.MAV_RESULT_DENIED
    out = rig.to_api(cmd(rig.api_client, 176, 1, 2, 0))      # unsupported mode: DENIED
    assert of_type(out, "COMMAND_ACK")[0].result == M.MAV_RESULT_DENIED
    out = rig.to_api(cmd(rig.api_client, 21))                  # NAV_LAND
    assert of_type(out, "COMMAND_ACK")[0].result == M.MAV_RESULT_ACCEPTED
    assert (rig.sim.state.main_mode, rig.sim.state.sub_mode) == (4, 6)


def test_command_int_is_handled_like_command_long(rig):
    c = rig.api_client
    msg = c.mav.command_int_encode(1, 1, 0, 21, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    out = rig.to_api(msg)
    assert [(a.command, a.result) for a in of_type(out, "COMMAND_ACK")] == [(21, M.MAV_RESULT_ACCEPTED)]


def test_commands_for_other_systems_or_components_get_no_ack(rig):
    out = rig.to_api(cmd(rig.api_client, 400, 1, target=(7, 1)))
    assert not of_type(out, "COMMAND_ACK") and not rig.sim.state.armed
    assert rig.server.tally.rejected["wrong_target"] == 1
    out = rig.to_api(cmd(rig.api_client, 400, 1, target=(1, 100)))   # a camera would answer
    assert not of_type(out, "COMMAND_ACK")


def test_request_message_autopilot_version_and_home(rig):
    out = rig.to_api(cmd(rig.api_client, 512, 148))
    av = of_type(out, "AUTOPILOT_VERSION")[0]
    assert av.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert av.capabilities & M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    assert av.capabilities == CAPABILITIES
    assert [m.get_type() for m in out][-1] == "COMMAND_ACK"   # message first, then the ACK (as PX4)
    out = rig.to_api(cmd(rig.api_client, 512, 242))
    home = of_type(out, "HOME_POSITION")[0]
    assert (home.latitude, home.longitude, home.altitude) == (470000000, 80000000, 400000)
    out = rig.to_api(cmd(rig.api_client, 520, 1))
    assert of_type(out, "AUTOPILOT_VERSION") and of_type(out, "COMMAND_ACK")[0].result == 0
    out = rig.to_api(cmd(rig.api_client, 512, 300))          # PROTOCOL_VERSION (hand packed)
    assert of_type(out, "COMMAND_ACK")[0].result == 0
    assert any(len(d) > 10 and d[7:10] == (300).to_bytes(3, "little") for d in rig.api_client.datagrams)
    out = rig.to_api(cmd(rig.api_client, 512, 12345))
    assert of_type(out, "COMMAND_ACK")[0].result == M.MAV_RESULT_DENIED


def test_set_message_interval_changes_only_that_link(rig):
    out = rig.to_api(cmd(rig.api_client, 511, 32, 100_000))
    assert of_type(out, "COMMAND_ACK")[0].result == M.MAV_RESULT_ACCEPTED
    assert rig.api.schedule.interval_us(32) == 100_000
    assert rig.gcs.schedule.interval_us(32) == 200_000
    out = rig.to_api(cmd(rig.api_client, 510, 32))
    assert of_type(out, "MESSAGE_INTERVAL")[0].interval_us == 100_000
    out = rig.to_api(cmd(rig.api_client, 511, 32, -1))
    assert rig.api.schedule.interval_us(32) == -1
    out = rig.to_api(cmd(rig.api_client, 511, 32, 0))
    assert rig.api.schedule.interval_us(32) == 20_000
    out = rig.to_api(cmd(rig.api_client, 511, 32, -5))
    assert of_type(out, "COMMAND_ACK")[0].result == M.MAV_RESULT_DENIED
    out = rig.to_api(cmd(rig.api_client, 511, 4242, 1000))
    assert of_type(out, "COMMAND_ACK")[0].result == M.MAV_RESULT_DENIED


def test_lockstep_advances_ten_steps_per_setpoint_and_ends_the_bundle_with_position(rig):
    out = rig.to_api(sat(rig.api_client))
    assert rig.sim.steps == 10 and rig.server.t_us == 20_000
    names = [m.get_type() for m in out]
    assert names[-1] == "LOCAL_POSITION_NED"
    assert names.count("HIGHRES_IMU") == 2 and names.count("LOCAL_POSITION_NED") == 1
    imu_t = [m.time_usec for m in of_type(out, "HIGHRES_IMU")]
    assert imu_t == [10_000, 20_000]
    assert of_type(out, "LOCAL_POSITION_NED")[0].time_boot_ms == 20
    assert len(rig.api_client.datagrams) == 1        # one bundle, one datagram
    assert rig.sim.setpoints[-1][:2] == ((1.0, 0.0, 0.0, 0.0), pytest.approx(0.3))
    # LOCAL_POSITION_NED at 30 Hz is no longer on the tick: still last of its bundle
    rig.to_api(cmd(rig.api_client, 511, 32, 33_333))
    for _ in range(3):
        names = [m.get_type() for m in rig.to_api(sat(rig.api_client))]
        if "LOCAL_POSITION_NED" in names:
            assert names[-1] == "LOCAL_POSITION_NED"


def test_lockstep_a_resent_setpoint_does_not_advance_again(rig):
    # the ground station resends its last setpoint (same time_boot_ms) when telemetry is late on
    # the wall clock; the vehicle must not run a tick ahead of it for that
    c = rig.api_client
    stamped = lambda ms, thrust=0.3: c.mav.set_attitude_target_encode(ms, 1, 1, 7, [1.0, 0, 0, 0], 0, 0, 0, thrust)
    rig.to_api(stamped(20))
    assert rig.sim.steps == 10
    out = rig.to_api(stamped(20))
    assert rig.sim.steps == 10 and not of_type(out, "LOCAL_POSITION_NED")
    assert rig.server.tally.ignored["SET_ATTITUDE_TARGET resent (lockstep: no advance)"] == 1
    rig.to_api(stamped(40))
    assert rig.sim.steps == 20
    # a client that stamps every setpoint 0 advances on each, as before
    rig.to_api(sat(c))
    rig.to_api(sat(c))
    assert rig.sim.steps == 40


def test_nan_setpoint_is_rejected_keeps_the_last_valid_and_still_advances(rig):
    rig.to_api(sat(rig.api_client, thrust=0.4))
    out = rig.to_api(sat(rig.api_client, q=(math.nan, 0, 0, 0)))
    assert rig.sim.steps == 20                    # advanced although rejected: no deadlock
    assert len(rig.sim.setpoints) == 1 and rig.server.last_setpoint.thrust_norm == pytest.approx(0.4)
    texts = [t.text for t in of_type(out, "STATUSTEXT")]
    assert texts and "rejected" in texts[0]
    # rate-limited: more bad setpoints within a second of simulated time add no text
    out = rig.to_api(sat(rig.api_client, thrust=1.5))
    assert not of_type(out, "STATUSTEXT")
    assert rig.server.tally.rejected["setpoint_invalid"] == 2


def test_setpoint_for_another_system_is_ignored_without_advancing(rig):
    out = rig.to_api(sat(rig.api_client, target=(9, 1)))
    assert rig.sim.steps == 0 and not rig.sim.setpoints
    assert of_type(out, "STATUSTEXT")


def test_setpoints_on_the_gcs_link_do_not_advance_lockstep(rig):
    rig.gcs_client.send(sat(rig.gcs_client), rig.gcs.link.local_address)
    for _ in range(100):
        rig.server.poll(0.01)
        if rig.sim.setpoints:
            break
    assert rig.sim.setpoints and rig.sim.steps == 0


def test_parameter_protocol(rig):
    c = rig.api_client
    values = of_type(rig.to_api(c.mav.param_request_list_encode(1, 1)), "PARAM_VALUE")
    assert [v.param_id for v in values] == sorted(rig.sim.params)
    assert {v.param_count for v in values} == {3} and [v.param_index for v in values] == [0, 1, 2]
    assert all(v.param_type == M.MAV_PARAM_TYPE_REAL32 for v in values)
    v = of_type(rig.to_api(c.mav.param_request_read_encode(1, 1, b"VEH_MASS_KG", -1)), "PARAM_VALUE")[0]
    assert v.param_value == pytest.approx(0.154) and v.param_index == 1
    v = of_type(rig.to_api(c.mav.param_request_read_encode(1, 1, b"", 0)), "PARAM_VALUE")[0]
    assert v.param_id == "COM_OF_LOSS_T"
    assert not of_type(rig.to_api(c.mav.param_request_read_encode(1, 1, b"NOPE", -1)), "PARAM_VALUE")
    out = rig.to_api(c.mav.param_set_encode(1, 1, b"COM_OF_LOSS_T", 1.5, M.MAV_PARAM_TYPE_REAL32))
    assert of_type(out, "PARAM_VALUE")[0].param_value == pytest.approx(1.5)
    assert rig.sim.params["COM_OF_LOSS_T"] == pytest.approx(1.5)
    gcs_echo = of_type(rig.gcs_client.read(), "PARAM_VALUE")
    assert gcs_echo and gcs_echo[-1].param_value == pytest.approx(1.5)    # every link learns it
    out = rig.to_api(c.mav.param_set_encode(1, 1, b"VEH_MASS_KG", 1.0, M.MAV_PARAM_TYPE_REAL32))
    assert of_type(out, "PARAM_VALUE")[0].param_value == pytest.approx(0.154)   # old value echoed
    assert "read-only" in of_type(out, "STATUSTEXT")[0].text


def test_ftp_is_nakked_missions_are_empty_timesync_and_ping_answered(rig):
    c = rig.api_client
    req = bytes([7, 0, 0, 4, 0, 0, 0, 0]) + bytes(4)          # seq 7, OpenFileRO
    ftp = of_type(rig.to_api(c.mav.file_transfer_protocol_encode(0, 1, 1, list(req.ljust(251, b"\0")))),
                  "FILE_TRANSFER_PROTOCOL")[0]
    p = bytes(ftp.payload)
    assert int.from_bytes(p[0:2], "little") == 8 and p[3] == 129 and p[5] == 4 and p[4] == 1 and p[12] == 10
    mc = of_type(rig.to_api(c.mav.mission_request_list_encode(1, 1, 0)), "MISSION_COUNT")[0]
    assert mc.count == 0 and mc.target_system == 255
    ts = of_type(rig.to_api(c.mav.timesync_encode(0, 123456789)), "TIMESYNC")[0]
    assert ts.ts1 == 123456789 and ts.tc1 == rig.server.t_us * 1000   # lockstep: simulated time
    ping = of_type(rig.to_api(c.mav.ping_encode(42, 3, 0, 0)), "PING")[0]
    assert (ping.time_usec, ping.seq, ping.target_system) == (42, 3, 255)


def test_request_data_stream_sets_a_group_on_that_link(rig):
    c = rig.gcs_client
    c.send(c.mav.request_data_stream_encode(1, 1, M.MAV_DATA_STREAM_ALL, 4, 1), rig.gcs.link.local_address)
    for _ in range(100):
        rig.server.poll(0.01)
        if rig.gcs.link.rx_messages:
            break
    assert rig.gcs.schedule.interval_us(105) == 250_000 and rig.gcs.schedule.interval_us(32) == 250_000
    assert rig.api.schedule.interval_us(32) == 20_000


def test_garbage_unknown_ids_and_handler_errors_never_stop_it(rig):
    c = rig.api_client
    addr = rig.api.link.local_address
    c.send_raw(b"\xfd\x05\x00\x00\x00" + bytes(range(256)), addr)
    c.send_raw(bytes([0xFD, 2, 0, 0, 0, 255, 190, 0x39, 0x30, 0x00, 1, 2, 0, 0]), addr)  # id 12345
    rig.server.poll(0.05)
    rig.sim.set_attitude_target = lambda *a: 1 / 0         # a simulator bug
    rig.to_api(sat(c))
    assert rig.server.tally.handler_errors == 1
    acks = of_type(rig.to_api(cmd(c, 31000)), "COMMAND_ACK")
    assert acks and acks[0].result == M.MAV_RESULT_UNSUPPORTED


def test_signed_mode_ignores_unsigned_setpoints():
    key = bytes(range(1, 33))
    r = Rig(signing_key=key)
    try:
        plain = Client()
        r.to_api(sat(plain), client=plain)
        assert r.sim.steps == 0 and not r.sim.setpoints
        assert r.api.link.rx_signature_rejected == 1
        r.to_api(sat(r.api_client))            # signed with the key
        assert r.sim.steps == 10 and len(r.sim.setpoints) == 1
        plain.close()
    finally:
        r.close()


def test_real_time_steps_follow_a_scripted_clock():
    clock = [50.0]
    r = Rig(lockstep=False)
    r.server.now = lambda: clock[0]
    try:
        from sitl_vehicle.wire.clock import RealTimePacer
        r.server.pacer = pacer = RealTimePacer(0.002, lambda: clock[0])
        for _ in range(250):                     # 0.5 s of wall time in 2 ms ticks
            clock[0] += 0.002
            while pacer.wait_s() <= 0:
                pacer.begin_step()
                r.server.step()
        assert r.sim.steps == 250 and pacer.late_steps == 0
        assert r.server.t_us == 500_000            # simulated time = elapsed wall time
    finally:
        r.close()


def test_legacy_set_mode_is_answered_like_do_set_mode(rig):
    c = rig.api_client
    land = (4 << 16) | (6 << 24)
    out = rig.to_api(c.mav.set_mode_encode(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, land))
    assert [(a.command, a.result) for a in of_type(out, "COMMAND_ACK")] == [(176, M.MAV_RESULT_ACCEPTED)]
    assert (rig.sim.state.main_mode, rig.sim.state.sub_mode) == (4, 6)
    out = rig.to_api(c.mav.set_mode_encode(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6 << 16))
    assert of_type(out, "COMMAND_ACK")[0].result == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert "OFFBOARD refused" in of_type(out, "STATUSTEXT")[0].text
