"""Preflight: what the set-up takes from the vehicle (motor lag, rotor drag) and in which order of precedence."""

from __future__ import annotations

import pytest

from groundstation.app import preflight
from groundstation.app.mission import mission_from_dict
from groundstation.link.connection import Connection
from groundstation.link.profiles import get_profile
from groundstation.link.session import NoLinkError, Session
from groundstation.link.telemetry import Telemetry

from fake_vehicle import FakeVehicle, FakeVehicleTransport

BASE = {"name": "pre", "route": {"a_ned_m": [0.0, -0.5, -1.0], "b_ned_m": [0.0, 0.5, -1.0]}}


def mission(vehicle=None, mode="map"):
    data = dict(BASE, vehicle=vehicle or {}, **{"return": {"mode": mode}})
    return mission_from_dict(data, "pre.yaml")


def session_for(vehicle):
    session = Session(Connection(FakeVehicleTransport(vehicle)))
    return session, Telemetry(session)


def test_the_missions_rotor_drag_wins_over_the_vehicles():
    m, source, warning = preflight.rotor_drag(mission({"rotor_drag_1_s": 0.3}), get_profile("px4"), {"EKF2_MCOEF": 0.15})
    assert m.vehicle.rotor_drag_1_s == 0.3 and source == "mission vehicle.rotor_drag_1_s" and warning is None


def test_the_autopilots_own_parameter_is_used_when_the_mission_leaves_it_out():
    m, source, warning = preflight.rotor_drag(mission(), get_profile("px4"), {"EKF2_MCOEF": 0.15})
    assert m.vehicle.rotor_drag_1_s == 0.15 and source == "vehicle EKF2_MCOEF" and warning is None
    m, source, _ = preflight.rotor_drag(mission(), get_profile("ardupilot"), {"EK3_DRAG_MCOEF": 0.2})
    assert m.vehicle.rotor_drag_1_s == 0.2 and source == "vehicle EK3_DRAG_MCOEF"


def test_px4_sih_s_simulated_drag_is_the_vehicle_s_own():
    # SIH's quadx drag is Fa = -SIH_KDV v (N/(m/s)): over SIH_MASS it is the vehicle's 1/s, exactly,
    # where EKF2_MCOEF is only the estimator's model of it
    sih = {"EKF2_MCOEF": 0.15, "SIH_KDV": 1.0, "SIH_MASS": 1.25}
    m, source, warning = preflight.rotor_drag(mission(), get_profile("px4"), sih)
    assert m.vehicle.rotor_drag_1_s == pytest.approx(0.8) and "SIH_KDV" in source and warning is None
    # an unusable pair (mass 0, or a drag beyond the mission key's range) falls back to EKF2_MCOEF
    for bad in ({"SIH_MASS": 0.0}, {"SIH_KDV": 5.0}):
        m, source, _ = preflight.rotor_drag(mission(), get_profile("px4"), dict(sih, **bad))
        assert m.vehicle.rotor_drag_1_s == 0.15 and source == "vehicle EKF2_MCOEF"
    assert preflight.rotor_drag(mission({"rotor_drag_1_s": 0.3}), get_profile("px4"), sih)[0].vehicle.rotor_drag_1_s == 0.3


@pytest.mark.parametrize("params", [{}, {"EKF2_MCOEF": -1.0}, {"EKF2_MCOEF": float("nan")}, {"EKF2_MCOEF": 5.0}])
def test_no_usable_parameter_means_no_speed_correction_and_a_warning_for_map(params):
    m, source, warning = preflight.rotor_drag(mission(), get_profile("px4"), params)
    assert m.vehicle.rotor_drag_1_s == 0.0 and source == "none"
    assert "EKF2_MCOEF" in warning and "vehicle.rotor_drag_1_s" in warning
    assert preflight.rotor_drag(mission(mode="baseline"), get_profile("px4"), params)[2] is None


def test_prepare_takes_the_motor_lag_and_the_drag_from_the_vehicle():
    vehicle = FakeVehicle()
    vehicle.params["VEH_MOT_TAU_S"] = 0.03
    vehicle.params["EKF2_MCOEF"] = 0.1
    session, telemetry = session_for(vehicle)
    ready = preflight.prepare(session, telemetry, mission(), get_profile("px4"), "fake", 2.0, lambda text: None)
    # parameters travel as float32 (PARAM_VALUE)
    assert ready.mission.vehicle.motor_time_constant_s == pytest.approx(0.03, rel=1e-6)
    assert ready.mission.vehicle.rotor_drag_1_s == pytest.approx(0.1, rel=1e-6)
    assert ready.rotor_drag_source == "vehicle EKF2_MCOEF"


def test_prepare_warns_when_the_mission_and_the_vehicle_disagree_on_the_mass():
    session, telemetry = session_for(FakeVehicle(mass_kg=0.2))
    ready = preflight.prepare(session, telemetry, mission({"mass_kg": 0.154}), get_profile("px4"), "fake", 2.0,
                              lambda text: None)
    assert any("vehicle.mass_kg is 0.154" in w and "VEH_MASS_KG = 0.2" in w for w in ready.warnings)


def test_prepare_refuses_an_armed_vehicle():
    vehicle = FakeVehicle()
    vehicle.armed = True
    session, telemetry = session_for(vehicle)
    with pytest.raises(preflight.SetupRefused, match="already armed"):
        preflight.prepare(session, telemetry, mission(), get_profile("px4"), "fake", 2.0, lambda text: None)


def test_the_check_callback_stops_the_wait_for_a_heartbeat():
    class Silent(FakeVehicle):
        def heartbeat(self):  # a vehicle that never announces itself
            pass

    class ChildDied(Exception):
        pass

    calls = []

    def check():
        calls.append(1)
        if len(calls) == 3:
            raise ChildDied("sitl exited")

    session, telemetry = session_for(Silent())
    with pytest.raises(ChildDied):
        preflight.prepare(session, telemetry, mission(), get_profile("px4"), "fake", 5.0, lambda text: None, check=check)
    session, telemetry = session_for(Silent())
    with pytest.raises(NoLinkError):
        preflight.prepare(session, telemetry, mission(), get_profile("px4"), "fake", 0.2, lambda text: None)


class _Pending:
    def __init__(self, msg_id, result):
        self.params = (float(msg_id),)
        self.result = result
        self.done = True
        self.accepted = result == 0  # MAV_RESULT_ACCEPTED


def test_unanswered_stream_requests_are_one_warning_naming_the_messages():
    requests = [_Pending(32, None), _Pending(105, None), _Pending(31, 0), _Pending(83, 4), _Pending(9999, None)]
    assert preflight.stream_warnings(requests) == [
        "stream requests for LOCAL_POSITION_NED, HIGHRES_IMU, message 9999 answered no COMMAND_ACK",
        "stream request for ATTITUDE_TARGET answered MAV_RESULT_FAILED"]


def test_signing_is_named_only_when_the_vehicle_signs_and_we_do_not():
    vehicle = FakeVehicle(signing_key=bytes(range(32)))
    session = Session(Connection(FakeVehicleTransport(vehicle)))
    session.wait_heartbeat(5.0)
    assert session.connection.stats.signed_received > 0
    assert "appears to require MAVLink 2 signing" in preflight.requires_signing(session, 5)
    assert "none of our 5 stream requests" in preflight.requires_signing(session, 5)
    session.connection.setup_signing(bytes(range(32)))  # we sign: a deaf vehicle is something else
    assert preflight.requires_signing(session, 5) is None
    unsigned = Session(Connection(FakeVehicleTransport(FakeVehicle())))
    unsigned.wait_heartbeat(5.0)
    assert unsigned.connection.stats.signed_received == 0 and preflight.requires_signing(unsigned, 5) is None
