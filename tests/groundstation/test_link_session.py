"""Session: heartbeats, locking onto the vehicle, commands with retries and ACKs, parameters,
message routing and counting. In-process pipes and a fake clock: no sockets, no sleeps."""

from __future__ import annotations

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import all as mavlink2

from groundstation.link.connection import Connection
from groundstation.link.session import (COMMAND_ACK_TIMEOUT_S, COMMAND_RETRIES, CommandError, NoLinkError, ParamError,
                                        Session)

from link_fakes import FakeClock, pair, param_session, session_pair, vehicle_heartbeat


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


def test_a_receive_only_source_is_handled_as_the_vehicles():
    """The truth link of windback's physics under a firmware: its DEBUG_VECTs reach the handlers
    with the vehicle's own messages; nothing is ever written to it."""
    session, vehicle, clock = session_pair()
    truth_gcs, truth_phys = pair()
    session.add_source(truth_gcs)
    seen = []
    session.on("DEBUG_VECT", seen.append)
    vehicle_heartbeat(vehicle)
    truth_phys.mav.srcSystem, truth_phys.mav.srcComponent = 1, 191
    truth_phys.send(truth_phys.mav.debug_vect_encode(b"TRUE_FD", 20000, 0.5, 0.0, -0.1))
    session.poll()
    assert [(m.name, m.x) for m in seen] == [("TRUE_FD", pytest.approx(0.5))]
    session.poll()
    session.poll()
    assert truth_phys.receive() == []              # the session sent nothing on the source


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
    session, vehicle, clock = session_pair(step=0.01)
    vehicle_heartbeat(vehicle)
    session.poll()
    pending = session.start_command(400, 1.0)
    replies = []  # (system id, value of COM_OF_LOSS_T) sent back, in order, for each PARAM_REQUEST_READ

    def send_as(system_id, msg):
        vehicle.mav.srcSystem = system_id
        vehicle.send(msg)
        vehicle.mav.srcSystem = 1

    def answer():  # runs whenever the ground station reads, as param_session's vehicle does
        for m in vehicle.receive():
            if m.get_type() == "PARAM_REQUEST_READ":
                for system_id, value in replies:
                    send_as(system_id, vehicle.mav.param_value_encode(b"COM_OF_LOSS_T", value,
                                                                      mavlink2.MAV_PARAM_TYPE_REAL32, 1, 0))
        return read()

    read = session.connection.transport.read
    session.connection.transport.read = answer
    # a second vehicle (or a companion), system 7, answering its own ground station
    send_as(7, vehicle.mav.command_ack_encode(400, mavlink2.MAV_RESULT_DENIED, 0, 0, 255, 190))
    replies[:] = [(7, 9.0)]
    with pytest.raises(ParamError, match="COM_OF_LOSS_T: no PARAM_VALUE"):
        session.read_param("COM_OF_LOSS_T", timeout_s=0.05, retries=0)
    assert not pending.done
    # the vehicle answers too, and system 7's value arrives after it
    vehicle.send(vehicle.mav.command_ack_encode(400, mavlink2.MAV_RESULT_ACCEPTED, 0, 0, 255, 190))
    replies[:] = [(1, 0.5), (7, 9.0)]
    assert session.read_param("COM_OF_LOSS_T", timeout_s=0.05, retries=0) == pytest.approx(0.5)
    assert pending.accepted


def test_message_interval_request_in_microseconds():
    session, vehicle, clock = session_pair()
    vehicle_heartbeat(vehicle)
    session.poll()
    session.set_message_interval(mavlink2.MAVLINK_MSG_ID_HIGHRES_IMU, 100.0)
    (m,) = commands(vehicle)
    assert (m.command, m.param1, m.param2) == (mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, 105.0, 10000.0)


def test_missing_parameter_is_an_error():
    session = param_session({})
    with pytest.raises(ParamError, match="GUID_OPTIONS: no PARAM_VALUE"):
        session.read_param("GUID_OPTIONS", timeout_s=0.05, retries=1)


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
