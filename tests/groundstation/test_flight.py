"""The flight state machine end to end against an in-process lockstep vehicle (fake_vehicle.py):
what it sends, what it writes, and how it aborts. No sockets except the no-link test."""

from __future__ import annotations

import csv
import json
import math
import socket

import numpy as np
import pytest
from pymavlink.dialects.v20 import all as mavlink2

from groundstation.app import cli
from groundstation.app.flight import FlyOptions, fly
from groundstation.app.mission import mission_from_dict
from groundstation.app.safety import Abort

from fake_vehicle import FakeVehicle, FakeVehicleTransport

BAND_FORCE_N = 0.3  # the fake's "jet": 0.3 N north within 0.1 m of east = 0

MISSION = {
    "name": "fake_short",
    "vehicle": {"mass_kg": 0.154, "max_thrust_n": 4.6, "motor_time_constant_s": 0.0},  # the fake has no motor lag
    "takeoff_altitude_m": 1.0,
    "route": {"a_ned_m": [0.0, -0.5, -1.0], "b_ned_m": [0.0, 0.5, -1.0]},
    "outbound": {"speed_m_s": 0.2},
    "hold_at_b_s": 0.5,
    "return": {"speed_m_s": 1.0, "mode": "map"},
    "map": {"lookahead_s": 0.0},
}


def mission(**changes):
    data = json.loads(json.dumps(MISSION))
    for dotted, value in changes.items():
        node = data
        *parents, last = dotted.split(".")
        for p in parents:
            node = node.setdefault(p, {})
        node[last] = value
    return mission_from_dict(data, "fake_short.yaml")


def run(tmp_path, m, vehicle=None, name="run", **options):
    vehicle = vehicle or FakeVehicle(spawn_ned_m=(0.0, -0.5, 0.0), band_force_ned_n=(BAND_FORCE_N, 0.0, 0.0))
    result = fly(m, FlyOptions(transport=FakeVehicleTransport(vehicle), out_dir=tmp_path / name, dashboard=False,
                               write_plots=options.pop("write_plots", False), quiet=True, **options))
    return result, vehicle


def rows(run_dir):
    with open(run_dir / "flight.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def rmse_by_hand(rs, phase):
    e2 = [sum((float(r[f"pos_{a}_m"]) - float(r[f"ref_{a}_m"])) ** 2 for a in "ned") for r in rs if r["phase"] == phase]
    return math.sqrt(sum(e2) / len(e2))


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("flight")
    return run(tmp, mission(), write_plots=True)


def test_a_flight_writes_every_file(flown):
    result, _ = flown
    assert result.exit_code == 0 and not result.aborted
    for name in ("flight.csv", "map.npz", "telemetry.tlog", "report.json"):
        assert (result.run_dir / name).stat().st_size > 0, name
    assert sorted(p.name for p in (result.run_dir / "plots").glob("*.png")) == ["error.png", "force.png",
                                                                               "topview.png"]


def test_report_rmse_is_the_rmse_of_the_log(flown):
    result, _ = flown
    report = json.loads((result.run_dir / "report.json").read_text())
    rs = rows(result.run_dir)
    assert report["aborted"] is False and report["abort_reason"] is None
    assert report["mission"] == "fake_short" and report["return_mode"] == "map"
    for leg in ("outbound", "return"):
        assert report["legs"][leg]["rmse_m"] == pytest.approx(rmse_by_hand(rs, leg), rel=1e-9)
        assert report["legs"][leg]["samples"] == sum(r["phase"] == leg for r in rs)
    assert report["legs"]["return"]["speed_m_s"] == 1.0


def test_phases_come_in_order_one_row_per_tick(flown):
    result, _ = flown
    rs = rows(result.run_dir)
    order = [p for i, p in enumerate(r["phase"] for r in rs) if i == 0 or p != rs[i - 1]["phase"]]
    assert order == ["takeoff", "outbound", "hold", "return", "land"]
    t = np.array([float(r["t_s"]) for r in rs])
    assert np.allclose(np.diff(t), 0.02)  # lockstep: exactly one row per 20 ms tick


def test_the_vehicle_was_flown_as_px4_expects(flown):
    _, vehicle = flown
    cmds = [c for c, _ in vehicle.commands]
    set_mode = [p for c, p in vehicle.commands if c == mavlink2.MAV_CMD_DO_SET_MODE]
    assert set_mode == [(1.0, 6.0, 0.0)]  # OFFBOARD, once
    assert cmds.index(mavlink2.MAV_CMD_DO_SET_MODE) < cmds.index(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM)
    assert vehicle.setpoints >= 5  # streamed before the mode switch (the fake refuses otherwise)
    assert not vehicle.armed and vehicle.pos[2] == 0.0  # landed and disarmed
    assert math.hypot(vehicle.pos[0], vehicle.pos[1] + 0.5) < 0.05  # back at A


def test_map_holds_the_outbound_with_the_band_force(flown):
    result, _ = flown
    data = np.load(result.run_dir / "map.npz")
    meta = json.loads(str(data["meta"]))
    rs = rows(result.run_dir)
    assert len(data["t_s"]) == sum(r["phase"] == "outbound" for r in rs)
    assert meta["complete"] is True and meta["mission"] == "fake_short"
    pos, force = data["pos_ned_m"], data["force_ned_n"]
    inside = np.abs(pos[:, 1]) < 0.05
    outside = np.abs(pos[:, 1]) > 0.3
    # 0.2 m/s through the 0.2 m band: a second, 12 filter time constants, so the estimate settles
    assert np.max(force[inside, 0]) == pytest.approx(BAND_FORCE_N, rel=0.05)
    assert np.max(np.abs(force[outside])) < 0.02


def test_map_mode_feeds_the_record_forward_on_the_return_only(flown):
    result, _ = flown
    rs = rows(result.run_dir)
    ff = {p: max(abs(float(r["fd_ff_n_n"])) for r in rs if r["phase"] == p) for p in ("outbound", "return")}
    assert ff["outbound"] == 0.0
    assert ff["return"] == pytest.approx(BAND_FORCE_N, rel=0.05)


def test_map_file_is_refreshed_every_vehicle_second_while_recording(tmp_path, monkeypatch):
    """The fake runs far faster than real time, so the wall-clock refresh alone would write the
    map once or twice; every vehicle second (50 samples at 50 Hz) it must be on disk."""
    from groundstation.app import mapfile
    saved = []
    real_save = mapfile.save_map

    def counting_save(path, dmap, meta=None):
        saved.append((len(dmap), (meta or {}).get("complete")))
        return real_save(path, dmap, meta)

    monkeypatch.setattr(mapfile, "save_map", counting_save)
    result, _ = run(tmp_path, mission())
    assert not result.aborted
    recording = [n for n, complete in saved if complete is False]
    assert len(recording) >= 5  # a 5.2 s outbound
    gaps = np.diff([0] + recording)
    assert gaps.max() <= 50, gaps


def test_pd_return_feeds_nothing_forward(tmp_path):
    result, _ = run(tmp_path, mission(**{"return.mode": "pd"}))
    assert not result.aborted
    assert all(float(r["fd_ff_n_n"]) == 0.0 for r in rows(result.run_dir))


def test_tracking_error_beyond_the_limit_lands_and_exits_4(tmp_path):
    result, vehicle = run(tmp_path, mission(**{"safety.max_tracking_error_m": 0.0005}))
    assert result.aborted and result.exit_code == 4
    assert "tracking error" in result.abort_reason and "max_tracking_error_m 0.0005" in result.abort_reason
    report = json.loads((result.run_dir / "report.json").read_text())
    assert report["aborted"] is True and report["abort_reason"] == result.abort_reason
    assert mavlink2.MAV_CMD_NAV_LAND in [c for c, _ in vehicle.commands]
    assert not vehicle.armed and vehicle.pos[2] == 0.0  # the fake's AUTO.LAND brought it down
    assert rows(result.run_dir)[-1]["phase"] == "land"  # setpoints kept flowing (lockstep clock ran)


def test_geofence_breach_aborts(tmp_path):
    strong = FakeVehicle(spawn_ned_m=(0.0, -0.5, 0.0), band_force_ned_n=(1.5, 0.0, 0.0))
    m = mission(**{"safety.geofence_max_ned_m": [0.1, 2.0, 0.5], "safety.max_tracking_error_m": 5.0})
    result, vehicle = run(tmp_path, m, strong)
    assert result.aborted and result.abort_reason.startswith("geofence breach")
    assert not vehicle.armed


def test_a_vehicle_whose_ground_lies_below_the_fence_floor_takes_off_and_is_warned(tmp_path):
    """PX4's local origin can sit above the ground (SIH: 0.52 m): the vehicle on the ground then
    reports itself below a +0.5 m floor. It takes off with a warning, as ArduPilot arms with its
    minimum-altitude fence left out, and the whole fence holds once it has climbed above it."""
    low = FakeVehicle(spawn_ned_m=(0.0, -0.5, 0.0), height_error=lambda t_s: 0.6)
    result, vehicle = run(tmp_path, mission(**{"return.mode": "baseline"}), low, name="low")
    assert not result.aborted, result.abort_reason
    assert any("0.10 m below the geofence floor" in w for w in result.report["warnings"])
    aside = FakeVehicle(spawn_ned_m=(0.0, -5.5, 0.0))   # 0.5 m west of the default fence's side
    result, vehicle = run(tmp_path, mission(), aside, name="aside")
    assert result.aborted and "is outside the geofence" in result.abort_reason and not vehicle.armed
    assert rows(result.run_dir) == []


def test_the_fence_floor_holds_once_the_vehicle_has_been_above_it(tmp_path):
    from groundstation.app.safety import check_in_flight
    from groundstation.app.mission import SafetySpec
    fence = SafetySpec(geofence_min_ned_m=(-1.0, -1.0, -2.0), geofence_max_ned_m=(1.0, 1.0, 0.5))
    check_in_flight(fence, (0.0, 0.0, 0.6), 0.0, floor=False)       # still climbing from below it
    with pytest.raises(Abort, match="geofence breach"):
        check_in_flight(fence, (0.0, 0.0, 0.6), 0.0, floor=True)
    with pytest.raises(Abort, match="geofence breach"):
        check_in_flight(fence, (1.5, 0.0, 0.6), 0.0, floor=False)   # the sides hold all along


def test_link_loss_aborts_and_still_writes_the_run(tmp_path):
    quiet = FakeVehicle(spawn_ned_m=(0.0, -0.5, 0.0))
    quiet.silent_after_ms = 4000
    result, _ = run(tmp_path, mission(**{"safety.link_timeout_s": 0.2}), quiet)
    assert result.aborted and result.abort_reason.startswith("link lost")
    report = json.loads((result.run_dir / "report.json").read_text())
    assert report["aborted"] is True
    rs = rows(result.run_dir)
    assert {r["phase"] for r in rs} == {"takeoff"}  # the vehicle went quiet 4 s after boot, during the take-off
    assert 3.0 < float(rs[-1]["t_s"]) < 4.0


def test_refused_offboard_aborts_before_takeoff(tmp_path):
    stubborn = FakeVehicle(refuse_offboard=True)
    result, vehicle = run(tmp_path, mission(), stubborn)
    assert result.aborted and "OFFBOARD refused" in result.abort_reason and "MAV_RESULT_DENIED" in result.abort_reason
    assert rows(result.run_dir) == [] and not vehicle.armed
    assert json.loads((result.run_dir / "report.json").read_text())["legs"] == {}


def test_arming_is_tried_again_while_the_vehicle_says_not_yet(tmp_path):
    """PX4 refuses arming (TEMPORARILY_REJECTED) for a few seconds after its estimator has a
    position: the flight tries again every ARM_RETRY_PERIOD_S and flies once it is accepted."""
    from groundstation.app.takeoff import ARM_RETRY_PERIOD_S
    slow = FakeVehicle(spawn_ned_m=(0.0, -0.5, 0.0), refuse_arm_until_ms=3500)
    result, vehicle = run(tmp_path, mission(), slow)
    assert not result.aborted, result.abort_reason
    # refused at about 0.x s, 1.x, 2.x, 3.x: accepted at the first try after 3.5 s
    assert vehicle.arm_attempts == pytest.approx(1 + 3.5 / ARM_RETRY_PERIOD_S, abs=1)


def test_arming_refused_for_good_aborts(tmp_path):
    """Past the ready timeout, or refused outright (MAV_RESULT_FAILED: not a "not yet"), the flight
    ends before take-off with the vehicle's reason."""
    never = FakeVehicle(refuse_arm_until_ms=10 ** 9)
    result, vehicle = run(tmp_path, mission(), never, ready_timeout_s=3.0)
    assert result.aborted and "arming refused" in result.abort_reason
    assert "Resolve system health failures" in result.abort_reason and not vehicle.armed
    assert vehicle.arm_attempts == pytest.approx(4, abs=1)
    failed = FakeVehicle(refuse_arm_until_ms=10 ** 9, arm_refusal=mavlink2.MAV_RESULT_FAILED)
    result, vehicle = run(tmp_path, mission(), failed, name="failed")
    assert result.aborted and "MAV_RESULT_FAILED" in result.abort_reason and vehicle.arm_attempts == 1


def test_ardupilot_arming_failed_is_tried_again_until_the_ready_timeout(tmp_path):
    """ArduPilot answers every failed arming check with FAILED, and some pass only with time
    after boot ("Arm: Accels inconsistent" for 10 s): its profile retries FAILED, and gives up with
    the vehicle's reason after the ready timeout."""
    from groundstation.app.takeoff import ARM_RETRY_PERIOD_S
    slow = FakeVehicle(spawn_ned_m=(0.0, -0.5, 0.0), autopilot="ardupilot", refuse_arm_until_ms=3500,
                       arm_refusal=mavlink2.MAV_RESULT_FAILED)
    result, vehicle = run(tmp_path, mission(autopilot="ardupilot"), slow)
    assert not result.aborted, result.abort_reason
    assert vehicle.arm_attempts == pytest.approx(1 + 3.5 / ARM_RETRY_PERIOD_S, abs=1)
    never = FakeVehicle(spawn_ned_m=(0.0, -0.5, 0.0), autopilot="ardupilot", refuse_arm_until_ms=10 ** 9,
                        arm_refusal=mavlink2.MAV_RESULT_FAILED)
    result, vehicle = run(tmp_path, mission(autopilot="ardupilot"), never, ready_timeout_s=3.0, name="never")
    assert result.aborted and "MAV_RESULT_FAILED" in result.abort_reason and " for 3 s" in result.abort_reason
    assert vehicle.arm_attempts == pytest.approx(4, abs=1)


def test_a_local_frame_that_is_not_the_worlds_is_reported(tmp_path):
    """Where the simulator sends TRUE_POS (a firmware's physics), the autopilot's local position
    at take-off is compared with it: report.json holds the offset, and one beyond
    TRUTH_FRAME_TOLERANCE_M is a warning (ArduPilot's EKF origin at the spawn point, not home)."""
    from groundstation.app.takeoff import TRUTH_FRAME_TOLERANCE_M
    same = FakeVehicle(local_frame_offset_ned_m=(0.0, 0.0, 0.0))
    result, _ = run(tmp_path, mission(), same, name="same")
    assert result.report["truth_frame_offset_m"] == pytest.approx([0.0, 0.0, 0.0], abs=1e-6)
    assert not any("local frame" in w for w in result.report["warnings"])
    shifted = FakeVehicle(local_frame_offset_ned_m=(0.0, 2.5, 0.0))
    result, _ = run(tmp_path, mission(), shifted, name="shifted")
    assert not result.aborted
    assert result.report["truth_frame_offset_m"] == pytest.approx([0.0, 2.5, 0.0], abs=1e-6)
    assert 2.5 > TRUTH_FRAME_TOLERANCE_M
    assert any("+2.50 m east" in w and "not the world's" in w for w in result.report["warnings"])
    nothing = FakeVehicle()   # no TRUE_POS (a real vehicle, windback's own SITL): nothing to say
    result, _ = run(tmp_path, mission(), nothing, name="nothing")
    assert result.report["truth_frame_offset_m"] is None


def test_oracle_needs_the_simulators_truth(tmp_path):
    real = FakeVehicle(send_true_fd=False)
    result, vehicle = run(tmp_path, mission(**{"return.mode": "oracle"}), real)
    assert result.aborted and "TRUE_FD" in result.abort_reason and not vehicle.armed


def test_oracle_uses_the_truth(tmp_path):
    # The band pushes north only. The oracle cancels the true force at once, so on the return its
    # north error is only the inner loop's lag; baseline cancels a low-passed estimate (it lags by
    # the filter as well) and pd nothing. An oracle that read anything but TRUE_FD would tie one
    # of them.
    def north_max(mode):
        result, _ = run(tmp_path, mission(**{"return.mode": mode}), name=mode)
        assert not result.aborted and result.report["return_mode"] == mode
        return max(abs(float(r["pos_n_m"]) - float(r["ref_n_m"])) for r in rows(result.run_dir)
                   if r["phase"] == "return")

    oracle, baseline, pd = north_max("oracle"), north_max("baseline"), north_max("pd")
    assert oracle < 0.5 * baseline and oracle < 0.1 * pd


def test_no_heartbeat_exits_3(tmp_path, capsys):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    path = tmp_path / "m.yaml"
    path.write_text(json.dumps(MISSION))
    code = cli.main(["fly", str(path), "--connect", f"udpin:127.0.0.1:{port}", "--heartbeat-timeout", "0.3",
                     "--no-dashboard", "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert code == 3
    assert f"no heartbeat from a vehicle on udpin:127.0.0.1:{port} within 0.3 s" in err
    # the run directory says why there is no flight, and gcs report reads it
    report = json.loads((tmp_path / "run" / "report.json").read_text())
    assert report["aborted"] is True and report["legs"] == {}
    assert report["abort_reason"].startswith(f"did not start: no heartbeat from a vehicle on udpin:127.0.0.1:{port}")
    assert cli.main(["report", str(tmp_path / "run")]) == 0
    out = capsys.readouterr().out
    assert "the flight never started" in out and "ABORTED: did not start: no heartbeat" in out


def test_airframe_parameters_fill_in_and_check_the_mission(tmp_path):
    m = mission(**{"vehicle.motor_time_constant_s": None, "vehicle.max_thrust_n": 5.0})
    result, _ = run(tmp_path, m)
    report = result.report
    assert report["vehicle"]["motor_time_constant_s"] == 0.0  # the fake's VEH_MOT_TAU_S, the mission left it out
    # 5.0 N against the fake's VEH_THR_MAX_N 4.6: 8.7 % off, beyond the 5 % tolerance
    assert any("vehicle.max_thrust_n is 5 but the vehicle reports VEH_THR_MAX_N = 4.6" in w for w in report["warnings"])
    assert not any("mass_kg" in w for w in report["warnings"])


def test_map_is_moved_to_the_return_speed_with_the_vehicles_rotor_drag(tmp_path):
    """The fake reports EKF2_MCOEF = 0.2 1/s: with no look-ahead (the mission's lookahead_s 0) the
    fed-forward force is the record minus m mu (v - v_rec) horizontally, v_rec the outbound's
    0.2 m/s east in the middle of the route; the fake has no drag, so the record's east
    component is about zero."""
    vehicle = FakeVehicle(spawn_ned_m=(0.0, -0.5, 0.0), band_force_ned_n=(BAND_FORCE_N, 0.0, 0.0))
    vehicle.params["EKF2_MCOEF"] = 0.2
    result, _ = run(tmp_path, mission(), vehicle)
    assert not result.aborted, result.abort_reason
    assert result.report["vehicle"]["rotor_drag_1_s"] == pytest.approx(0.2)
    assert result.report["vehicle"]["rotor_drag_source"] == "vehicle EKF2_MCOEF"
    rs = [r for r in rows(result.run_dir) if r["phase"] == "return"]
    middle = [r for r in rs if abs(float(r["pos_e_m"])) < 0.3]  # recorded at the outbound's full 0.2 m/s
    assert len(middle) >= 10 and min(float(r["vel_e_m_s"]) for r in middle) < -0.8
    for r in middle:
        want = -0.154 * 0.2 * (float(r["vel_e_m_s"]) - 0.2)  # up to +0.034 N: the drag the record lacks
        assert float(r["fd_ff_e_n"]) == pytest.approx(want, abs=0.004)
    # the mission's value wins over the vehicle's; 0 is the record as it was taken
    result, _ = run(tmp_path, mission(**{"vehicle.rotor_drag_1_s": 0.0}), name="zero")
    assert result.report["vehicle"]["rotor_drag_source"] == "mission vehicle.rotor_drag_1_s"
    rs = [r for r in rows(result.run_dir) if r["phase"] == "return" and abs(float(r["pos_e_m"])) > 0.25]
    assert max(abs(float(r["fd_ff_e_n"])) for r in rs) < 0.01


def test_a_vehicle_without_a_drag_parameter_is_warned_about_in_map_mode(tmp_path):
    vehicle = FakeVehicle(spawn_ned_m=(0.0, -0.5, 0.0), band_force_ned_n=(BAND_FORCE_N, 0.0, 0.0))
    del vehicle.params["EKF2_MCOEF"]
    result, _ = run(tmp_path, mission(), vehicle)
    assert not result.aborted
    assert result.report["vehicle"]["rotor_drag_1_s"] == 0.0
    assert result.report["vehicle"]["rotor_drag_source"] == "none"
    assert any("no usable EKF2_MCOEF" in w and "vehicle.rotor_drag_1_s" in w for w in result.report["warnings"])


def test_ardupilot_profile_sets_guid_options_and_flies_guided_nogps(tmp_path):
    ardu = FakeVehicle(spawn_ned_m=(0.0, -0.5, 0.0), band_force_ned_n=(BAND_FORCE_N, 0.0, 0.0), autopilot="ardupilot")
    result, vehicle = run(tmp_path, mission(autopilot="ardupilot"), ardu)
    assert not result.aborted, result.abort_reason
    assert int(vehicle.params["GUID_OPTIONS"]) & 8  # set by the ground station (the fake refuses mode 20 without)
    assert [p for c, p in vehicle.commands if c == mavlink2.MAV_CMD_DO_SET_MODE] == [(1.0, 20.0, 0.0)]
    assert not vehicle.armed and vehicle.pos[2] == 0.0
    assert result.report["warnings"] == []  # the fake's hover throttle is m g / max_thrust_n


def test_ardupilot_abort_lands_in_land_mode(tmp_path):
    ardu = FakeVehicle(spawn_ned_m=(0.0, -0.5, 0.0), autopilot="ardupilot")
    result, vehicle = run(tmp_path, mission(autopilot="ardupilot", **{"safety.max_tracking_error_m": 0.0005}), ardu)
    assert result.aborted and "tracking error" in result.abort_reason
    assert (1.0, 9.0, 0.0) in [p for c, p in vehicle.commands if c == mavlink2.MAV_CMD_DO_SET_MODE]  # LAND
    assert mavlink2.MAV_CMD_NAV_LAND not in [c for c, _ in vehicle.commands]
    assert not vehicle.armed and vehicle.pos[2] == 0.0


def test_report_and_map_show_commands_read_the_run(flown, capsys):
    result, _ = flown
    assert cli.main(["report", str(result.run_dir)]) == 0
    assert "fake_short" in capsys.readouterr().out
    assert cli.main(["map", "show", str(result.run_dir / "map.npz")]) == 0
    assert cli.main(["report", str(result.run_dir / "nope")]) == 2
    assert "nope" in capsys.readouterr().err


# --- readiness before arming (ArduPilot boots on connect and has no position for ~40 s) ------

def test_a_vehicle_without_a_position_yet_is_waited_for_not_lost(tmp_path):
    # ArduPilot-like: heartbeats at once, no LOCAL_POSITION_NED and failing pre-arm checks until
    # its EKF has an origin (here: after 8 setpoints, i.e. 8 readiness kicks, about 2 wall seconds)
    vehicle = FakeVehicle(spawn_ned_m=(0.0, -0.5, 0.0), position_after_setpoints=8, report_prearm=True)
    result, _ = run(tmp_path, mission(**{"return.mode": "baseline"}), vehicle, ready_timeout_s=20.0)
    assert not result.aborted, result.abort_reason
    assert result.report["legs"]["return"]["samples"] > 0


def test_a_vehicle_that_never_gets_ready_ends_naming_what_is_missing(tmp_path):
    from groundstation.app.preflight import NotReadyError

    vehicle = FakeVehicle(spawn_ned_m=(0.0, -0.5, 0.0), position_after_setpoints=10 ** 9, report_prearm=True)
    with pytest.raises(NotReadyError, match=r"not ready after 0.6 s: no LOCAL_POSITION_NED.*pre-arm") as exc:
        run(tmp_path, mission(), vehicle, ready_timeout_s=0.6)
    assert "EKF3 waiting for GPS" in str(exc.value)  # what the vehicle said about it
    report = json.loads((tmp_path / "run" / "report.json").read_text())
    assert report["aborted"] and "LOCAL_POSITION_NED" in report["abort_reason"]
    assert vehicle.armed is False and not any(c == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM for c, _ in vehicle.commands)


def test_a_ready_vehicle_is_not_kicked(tmp_path):
    # PX4-like: a position with the first answer; readiness adds no setpoint to the one that
    # starts the stream, so a lockstep flight's timeline is what it was without the wait
    from groundstation.app import preflight
    from groundstation.link.connection import Connection
    from groundstation.link.session import Session
    from groundstation.link.telemetry import Telemetry

    vehicle = FakeVehicle(report_prearm=True)
    session = Session(Connection(FakeVehicleTransport(vehicle)))
    telemetry = Telemetry(session)
    session.wait_heartbeat(2.0)
    kicks = []
    vehicle.handle(session.mav.set_attitude_target_encode(0, 1, 1, 7, (1, 0, 0, 0), 0, 0, 0, 0.0))
    preflight.wait_ready(session, telemetry, 2.0, lambda: kicks.append(1), lambda text: None)
    assert kicks == [] and telemetry.pos_ned_m is not None


def test_a_lost_disarm_ack_does_not_abort_a_landed_flight(tmp_path):
    # over a lossy radio the vehicle disarms but its ACK never arrives: its heartbeat says so
    vehicle = FakeVehicle(spawn_ned_m=(0.0, -0.5, 0.0), band_force_ned_n=(BAND_FORCE_N, 0.0, 0.0))
    vehicle.lose_disarm_acks = True
    result, vehicle = run(tmp_path, mission(), vehicle)
    assert not result.aborted, result.abort_reason
    assert vehicle.armed is False


@pytest.mark.parametrize("option", ["--ready-timeout", "--heartbeat-timeout"])
def test_a_timeout_that_is_not_positive_is_bad_input(tmp_path, capsys, option):
    path = tmp_path / "m.yaml"
    path.write_text(json.dumps(MISSION))
    code = cli.main(["fly", str(path), option, "0", "--no-dashboard", "--out", str(tmp_path / "run")])
    assert code == 2 and f"{option}: must be > 0, got 0.0" in capsys.readouterr().err


def test_a_vehicle_that_requires_signing_is_said_to_when_we_do_not_sign(tmp_path):
    signed = FakeVehicle(spawn_ned_m=(0.0, -0.5, 0.0), signing_key=bytes(range(32)))
    result, vehicle = run(tmp_path, mission(), signed)
    assert result.aborted and result.exit_code == 4
    assert "the vehicle appears to require MAVLink 2 signing" in result.abort_reason
    assert "--signing-key-file" in result.abort_reason
    assert vehicle.unsigned_ignored > 0 and not vehicle.armed
    assert json.loads((result.run_dir / "report.json").read_text())["abort_reason"] == result.abort_reason



class _Recorder:
    """A display that keeps every snapshot and the final one."""

    def __init__(self):
        self.final = None

    def start(self) -> None: ...

    def update(self, status) -> None: ...

    def stop(self, final=None) -> None:
        self.final = final


def test_the_final_status_shows_the_vehicle_disarmed_after_the_disarm(tmp_path):
    """The disarm's ACK ends the flight; the HEARTBEAT that says so comes later (PX4 sends it at
    1 Hz): the final frame must not show the vehicle armed in between."""
    vehicle = FakeVehicle(spawn_ned_m=(0.0, -0.5, 0.0))
    on_command = vehicle.on_command

    def no_heartbeat_after_disarm(m):
        on_command(m)
        if m.command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM and m.param1 == 0.0:
            vehicle._heartbeat_due = False  # the next HEARTBEAT only on the 1 s grid

    vehicle.on_command = no_heartbeat_after_disarm
    shown = _Recorder()
    result, vehicle = run(tmp_path, mission(), vehicle, display=shown)
    assert not result.aborted and not vehicle.armed
    assert shown.final.phase == "done" and shown.final.link.armed is False


def test_after_an_abort_the_final_status_has_the_abort_landing(tmp_path):
    shown = _Recorder()
    result, vehicle = run(tmp_path, mission(**{"safety.max_tracking_error_m": 0.0005}), display=shown)
    final = shown.final
    assert result.aborted and final.phase == "aborted" and final.link.armed is False
    assert final.abort_t_s is not None and final.abort_t_s <= final.t_s
    assert final.abort_height_m is not None and final.height_m == pytest.approx(0.0, abs=0.02)  # landed


def test_a_vertical_velocity_that_wanders_is_replaced_and_the_horizontal_kept(tmp_path):
    # PX4 SIH's kind: its vertical velocity wanders against its height (0.08 m/s at 0.07 Hz);
    # the horizontal one agrees. The flight damps on the vertical velocity with the wander
    # removed by the height's derivative, and says so.
    def wander(t_s):
        return (0.0, 0.0, 0.08 * math.sin(2 * math.pi * 0.07 * t_s))

    vehicle = FakeVehicle(spawn_ned_m=(0.0, -0.5, 0.0), velocity_error=wander)
    result, _ = run(tmp_path, mission(**{"return.mode": "baseline"}), vehicle=vehicle)
    lag = result.report["response_lag"]
    assert lag["vertical_velocity_source"] == "vehicle, wander removed"
    assert lag["vertical_velocity_disagreement_m_s"] > 0.03
    assert lag["velocity_source"] == "vehicle"
    good, _ = run(tmp_path, mission(**{"return.mode": "baseline"}), name="good")
    lag = good.report["response_lag"]
    assert lag["vertical_velocity_source"] == "vehicle" and lag["velocity_source"] == "vehicle"


def test_a_horizontal_velocity_that_wanders_is_damped_on_with_the_wander_removed(tmp_path):
    # ArduPilot's EKF3 on GNSS: its horizontal velocity right in scale, wandering against its
    # position by 0.03 m/s (0.07 Hz). Not the lagging derivative: the reported velocity with the
    # wander taken out (method.velocity.PositionVelocity.corrected).
    def wander(t_s):
        return (0.03 * math.sin(2 * math.pi * 0.07 * t_s), 0.0, 0.0)

    vehicle = FakeVehicle(spawn_ned_m=(0.0, -0.5, 0.0), velocity_error=wander)
    result, _ = run(tmp_path, mission(**{"return.mode": "baseline"}), vehicle=vehicle)
    lag = result.report["response_lag"]
    assert lag["velocity_source"] == "vehicle, wander removed"
    assert lag["velocity_disagreement_m_s"] > 0.01 and 0.8 < lag["velocity_slope"] < 1.25
    assert lag["vertical_velocity_source"] == "vehicle"


def _drifting_height(t_s):
    # PX4 SIH's kind: the height estimate drifts up 0.3 m over the flight, so the vehicle on the
    # ground reads 0.3 m above its start
    return -0.3 * min(1.0, t_s / 10.0)


def test_a_vehicle_on_the_ground_above_its_height_estimate_lands_normally(tmp_path):
    # its land detector wants 1 s at low thrust (PX4's LNDMC_TRIG_TIME); the touchdown starts the
    # thrust ramp once the vehicle rests, not after the touchdown timeout
    vehicle = FakeVehicle(spawn_ned_m=(0.0, -0.5, 0.0), height_error=_drifting_height, land_detect_s=1.0)
    result, vehicle = run(tmp_path, mission(**{"return.mode": "baseline"}), vehicle=vehicle)
    assert not result.aborted, result.abort_reason
    assert not vehicle.armed
    assert not any("with force" in w for w in result.report["warnings"])


def test_a_resting_vehicle_that_is_never_reported_landed_is_disarmed_with_force_and_said_so(tmp_path):
    vehicle = FakeVehicle(spawn_ned_m=(0.0, -0.5, 0.0), height_error=_drifting_height, land_detector=False)
    result, vehicle = run(tmp_path, mission(**{"return.mode": "baseline"}), vehicle=vehicle)
    assert not result.aborted, result.abort_reason
    assert not vehicle.armed
    assert any("disarmed with force" in w and "not descending" in w for w in result.report["warnings"])


def test_a_vehicle_that_is_not_resting_is_not_disarmed(tmp_path):
    # after the landing reference its estimate jumps 3 m up and then sinks at 0.3 m/s, velocity
    # and position agreeing: by all it reports the vehicle is still descending, high above its
    # start, and never landed. It must not be disarmed with force; the flight aborts naming the
    # height and the speed instead.
    end_s = 16.0  # the fake mission's reference ends here (take-off 5.8 s, legs, landing 2.5 s)

    def height(t_s):
        return 0.0 if t_s < end_s + 0.5 else -3.0 + 0.3 * (t_s - end_s - 0.5)

    def sinking(t_s):
        return (0.0, 0.0, 0.3 if t_s >= end_s + 0.5 else 0.0)

    vehicle = FakeVehicle(spawn_ned_m=(0.0, -0.5, 0.0), height_error=height, land_detector=False,
                          velocity_error=sinking)
    result, vehicle = run(tmp_path, mission(**{"return.mode": "baseline"}), vehicle=vehicle)
    assert result.aborted and "no landing detected" in result.abort_reason, result.abort_reason
    assert "vertical speed 0.30 m/s" in result.abort_reason
    assert not any("with force" in w for w in result.report["warnings"])


def test_an_estimate_that_climbs_at_zero_thrust_is_a_vehicle_on_the_ground(tmp_path):
    # ArduPilot's EKF3 on windback's physics after touchdown: its height estimate climbs at
    # 1 m/s (velocity and position agreeing) while the vehicle sits on the ground at zero thrust,
    # where no vehicle can climb. Not descending, a climb included, is resting: disarmed with
    # force, not aborted.
    end_s = 16.0

    def height(t_s):
        return 0.0 if t_s < end_s + 0.5 else -1.0 * (t_s - end_s - 0.5)

    def climbing(t_s):
        return (0.0, 0.0, -1.0 if t_s >= end_s + 0.5 else 0.0)

    vehicle = FakeVehicle(spawn_ned_m=(0.0, -0.5, 0.0), height_error=height, land_detector=False,
                          velocity_error=climbing)
    result, vehicle = run(tmp_path, mission(**{"return.mode": "baseline"}), vehicle=vehicle)
    assert not result.aborted, result.abort_reason
    assert not vehicle.armed
    assert any("disarmed with force" in w for w in result.report["warnings"])


def test_the_hover_at_a_measures_the_vehicles_thrust_scale_and_applies_it(tmp_path, flown):
    # the fake's motors are 10 % stronger than the mission says: it hovers on 1/1.1 of the model's
    # thrust, and the flight scales every thrust by that from the outbound on
    strong = FakeVehicle(spawn_ned_m=(0.0, -0.5, 0.0), max_thrust_n=1.1 * 4.6)
    result, _ = run(tmp_path, mission(), vehicle=strong)
    ts = result.report["vehicle"]["thrust_scale"]
    assert ts["adopted"] and ts["measured"] == pytest.approx(1 / 1.1, rel=0.01) and ts["applied"] == ts["measured"]
    # sent after the take-off: the normalized thrust of a hover is the true vehicle's m g / max
    rs = rows(result.run_dir)
    hold = [float(r["thrust_cmd_n"]) for r in rs if r["phase"] == "hold"]
    assert np.mean(hold) == pytest.approx(0.154 * 9.81, rel=0.01)  # in the model's units, m g
    # the right vehicle: measured 1 and left alone
    right = flown[0].report["vehicle"]["thrust_scale"]
    assert not right["adopted"] and right["measured"] == pytest.approx(1.0, abs=0.01) and right["applied"] == 1.0
    off, _ = run(tmp_path, mission(**{"vehicle.thrust_scale": False}), vehicle=FakeVehicle(
        spawn_ned_m=(0.0, -0.5, 0.0), max_thrust_n=1.1 * 4.6), name="off")
    assert off.report["vehicle"]["thrust_scale"] is None


def test_a_second_trip_with_the_first_ones_map_flies_on_both(tmp_path, flown):
    from groundstation.app.mapfile import load_map

    first = load_map(flown[0].run_dir / "map.npz")
    result, _ = run(tmp_path, mission(), prior_map=first)
    trips = result.report["map"]["trips"]
    assert trips["prior_samples"] == len(first) and trips["mean_trips"] == pytest.approx(2.0)
    assert trips["forgotten"] == 0  # the fake's band force is the same on both trips
    merged = load_map(result.run_dir / "map.npz")
    assert merged.extra["trips"].min() == 2.0 and merged.meta["trips"]["mean_trips"] == pytest.approx(2.0)
    assert flown[0].report["map"]["trips"] is None  # a trip without --map merges nothing


def test_a_map_option_naming_a_bad_file_is_bad_input(tmp_path, capsys):
    bad = tmp_path / "not_a_map.npz"
    bad.write_text("no npz here")
    code = cli.main(["fly", "missions/short_jet.yaml", "--map", str(bad), "--out", str(tmp_path / "run")])
    assert code == 2
    err = capsys.readouterr().err
    assert "--map" in err and "not_a_map.npz" in err
    assert not (tmp_path / "run").exists()  # nothing flown, nothing written


def test_a_kick_stamps_the_newest_position_received_even_if_the_loop_never_took_it():
    # a stop signal inside wait_tick: the position of tick 1020 arrived (telemetry has it) but the
    # clock's newest tick is still 1000; the vehicle ran 1000's setpoint and waits for 1020's
    from types import SimpleNamespace

    from groundstation.app.runner import FlightRunner

    stamps = []
    fake = SimpleNamespace(telemetry=SimpleNamespace(position_time_ms=1020),
                           clock=SimpleNamespace(last_tick_ms=1000, period_ms=20), stage="fly",
                           sender=SimpleNamespace(resend=stamps.append, last_time_ms=1000))
    FlightRunner._kick(fake)
    fake.telemetry.position_time_ms = 1000  # merely slow: the stamp repeats, the vehicle is not run ahead
    FlightRunner._kick(fake)
    # landing after an abort, the newest tick's setpoint sent: the next position may be lost
    # altogether; a tick ahead
    fake.stage = "abort_land"
    FlightRunner._kick(fake)
    # the same, but the signal came between the tick and its setpoint: that setpoint, no further
    # (one further would leave every later setpoint a tick behind the vehicle)
    fake.sender.last_time_ms = 980
    FlightRunner._kick(fake)
    fake.telemetry.position_time_ms, fake.clock.last_tick_ms = -1, None  # nothing yet: the setpoint's own stamp
    FlightRunner._kick(fake)
    assert stamps == [1020, 1000, 1020, 1000, None]


def test_trips_on_a_vehicle_that_repeats_itself_learn_the_return(tmp_path, flown):
    # the fake repeats a flight exactly: trips 1 and 2 fly the same return (nothing learnt is fed
    # before two trips), their spread is 0, so trip 3 is fed their whole mean, and the repeating
    # error it removes makes its return better than trip 1's (the learning contracts the error
    # wherever its filter passes: method.learning)
    from groundstation.app.mapfile import load_map

    first = flown[0]
    learnt = load_map(first.run_dir / "map.npz").learning
    assert learnt is not None and np.all(learnt.trips == 1)
    assert first.report["map"]["return_learning"]["learnt"] and not first.report["map"]["return_learning"]["used"]
    second, _ = run(tmp_path, mission(), name="trip2", prior_map=load_map(first.run_dir / "map.npz"))
    lr2 = second.report["map"]["return_learning"]
    assert not lr2["used"] and "fewer than 2" in lr2["reason"] and lr2["trips"] == 2
    third, _ = run(tmp_path, mission(), name="trip3", prior_map=load_map(second.run_dir / "map.npz"))
    lr3 = third.report["map"]["return_learning"]
    assert lr3["used"] and lr3["prior_trips"] == 2 and min(lr3["weights"][:2]) > 0.99
    assert lr3["max_correction_n"] > 0.0
    for earlier in (first, second):
        assert third.report["legs"]["return"]["rmse_m"] < earlier.report["legs"]["return"]["rmse_m"]
    # switched off, nothing is fed and the map carries the earlier trips' learning unchanged
    off, _ = run(tmp_path, mission(**{"map.return_learning": False}), name="off",
                 prior_map=load_map(second.run_dir / "map.npz"))
    assert off.report["map"]["return_learning"] is None
    kept = load_map(off.run_dir / "map.npz").learning
    assert np.array_equal(kept.mean_ned_n, load_map(second.run_dir / "map.npz").learning.mean_ned_n)


def test_a_learnt_return_of_another_reference_is_not_fed(tmp_path, flown):
    from groundstation.app.mapfile import load_map

    prior = load_map(flown[0].run_dir / "map.npz")
    prior.learning.trips[:] = 2   # as if two trips had learnt it
    faster, _ = run(tmp_path, mission(**{"return.speed_m_s": 0.8}), prior_map=prior)
    lr = faster.report["map"]["return_learning"]
    assert not lr["used"] and "differs" in lr["reason"]
