"""Mission files: every shipped one loads; every bad one is refused before connecting, exit 2, with
a one-line message naming the file, the key path and the problem."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import yaml

from groundstation.app import cli
from groundstation.app.mission import DEFAULT_READY_TIMEOUT_S, Mission, MissionError, load_mission, mission_from_dict
from groundstation.method import control, dmap, estimation

MISSIONS = Path(__file__).resolve().parents[2] / "missions"

GOOD = {
    "name": "t",
    "route": {"a_ned_m": [0.0, -1.25, -1.0], "b_ned_m": [0.0, 1.25, -1.0]},
}


def _write(tmp_path: Path, data, name: str = "bad.yaml") -> Path:
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
    return path


def _with(**changes):
    """GOOD with nested keys replaced: _with(**{"return.speed_m_s": -1})."""
    data = yaml.safe_load(yaml.safe_dump(GOOD))
    for dotted, value in changes.items():
        node = data
        parts = dotted.split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        if value is _DELETE:
            node.pop(parts[-1], None)
        else:
            node[parts[-1]] = value
    return data


_DELETE = object()

BAD = [
    # (id, mission data or YAML text, key named in the message, problem text in the message)
    ("unknown-top-key", _with(colour="red"), "colour", "unknown key"),
    ("unknown-nested-key", _with(**{"return.speeed_m_s": 1.0}), "return.speeed_m_s", "unknown key"),
    ("wrong-type", _with(**{"outbound.speed_m_s": "fast"}), "outbound.speed_m_s", "must be a number"),
    ("bool-as-number", _with(takeoff_altitude_m=True), "takeoff_altitude_m", "must be a number"),
    ("non-positive-speed", _with(**{"return.speed_m_s": -1}), "return.speed_m_s", "must be > 0, got -1"),
    ("zero-speed", _with(**{"outbound.speed_m_s": 0}), "outbound.speed_m_s", "must be > 0, got 0"),
    ("waypoint-outside-geofence",
     _with(route={"waypoints_ned_m": [[0, -1, -1], [0, 0, -1], [6.0, 1, -1]]}),
     "route.waypoints_ned_m[2]", "outside the geofence"),
    ("b-outside-custom-geofence",
     _with(**{"safety.geofence_max_ned_m": [1.0, 1.0, 0.5]}), "route.b_ned_m", "outside the geofence"),
    ("missing-route", _with(route=_DELETE), "route", "missing"),
    ("missing-b", _with(**{"route.b_ned_m": _DELETE}), "route.b_ned_m", "missing"),
    ("both-route-forms", _with(**{"route.waypoints_ned_m": [[0, 0, -1], [0, 1, -1]]}), "route", "not both"),
    ("a-equals-b", _with(**{"route.b_ned_m": [0.0, -1.25, -1.0]}), "route.b_ned_m", "repeats the previous point"),
    ("one-waypoint", _with(route={"waypoints_ned_m": [[0, 0, -1]]}), "route.waypoints_ned_m", "at least 2"),
    ("bad-mode", _with(**{"return.mode": "fastest"}), "return.mode", "must be one of pd, baseline, map, oracle"),
    ("bad-lookup", _with(**{"map.lookup": "linear"}), "map.lookup", "must be one of nearest, idw"),
    ("bad-k", _with(**{"map.k": 0}), "map.k", "must be >= 1"),
    ("delay-compensation-not-a-flag", _with(**{"map.delay_compensation": "yes"}), "map.delay_compensation",
     "must be true or false"),
    ("response-smoothing-not-a-flag", _with(**{"map.response_smoothing": 1}), "map.response_smoothing",
     "must be true or false"),
    ("wrong-vector-length", _with(**{"route.a_ned_m": [0.0, 1.0]}), "route.a_ned_m", "must have 3 components, got 2"),
    ("vector-not-a-list", _with(**{"controller.kp": 4.0}), "controller.kp", "must be a list of 3 numbers"),
    ("non-finite", "name: t\nroute: {a_ned_m: [0, -1, -1], b_ned_m: [0, 1, -1]}\nhold_at_b_s: .nan\n",
     "hold_at_b_s", "must be a finite number"),
    ("non-finite-in-vector", "name: t\nroute: {a_ned_m: [0, -1, -1], b_ned_m: [0, .inf, -1]}\n",
     "route.b_ned_m[1]", "must be a finite number"),
    ("bad-connection", _with(connection="udp://127.0.0.1:14540"), "connection", "without '//'"),
    ("unknown-scheme", _with(connection="carrier:pigeon:1"), "connection", "expected udpin:HOST:PORT"),
    ("bad-port", _with(connection="udpout:127.0.0.1:99999"), "connection", "port must be in 1..65535"),
    ("bad-autopilot", _with(autopilot="betaflight"), "autopilot", "must be one of px4, ardupilot"),
    ("missing-name", _with(name=_DELETE), "name", "missing"),
    ("name-with-slash", _with(name="a/b"), "name", "letters, digits"),
    ("geofence-inverted", _with(**{"safety.geofence_min_ned_m": [0, 0, 0], "safety.geofence_max_ned_m": [0, 1, 1]}),
     "safety.geofence_max_ned_m", "must exceed geofence_min_ned_m"),
    ("thrust-below-weight", _with(**{"vehicle.max_thrust_n": 1.0}), "vehicle.max_thrust_n", "to hover"),
    ("tilt-out-of-range", _with(**{"controller.max_tilt_deg": 95}), "controller.max_tilt_deg", "must be < 90"),
    ("waypoint-underground", _with(**{"route.a_ned_m": [0.0, -1.0, 0.5]}), "route.a_ned_m", "above the ground"),
    ("cutoff-above-nyquist", _with(**{"estimator.force_cutoff_hz": 30}), "estimator.force_cutoff_hz", "Nyquist"),
    ("section-not-a-mapping", _with(outbound=0.1), "outbound", "must be a mapping"),
    ("negative-seed", _with(**{"sitl.seed": -3}), "sitl.seed", "must be >= 0"),
    ("negative-rotor-drag", _with(**{"vehicle.rotor_drag_1_s": -0.1}), "vehicle.rotor_drag_1_s", "must be >= 0"),
    ("rotor-drag-beyond-px4-range", _with(**{"vehicle.rotor_drag_1_s": 1.5}), "vehicle.rotor_drag_1_s",
     "must be <= 1"),
]


@pytest.mark.parametrize("data, key, problem", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_mission_exits_2_naming_file_key_and_problem(tmp_path, capsys, data, key, problem):
    path = _write(tmp_path, data)
    code = cli.main(["fly", str(path), "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert err.count("\n") == 0, err  # one line
    assert f"{path}: {key}: " in err, err
    assert problem in err, err
    assert not (tmp_path / "run").exists()  # refused before anything was created or connected


def test_bad_missions_give_distinct_messages(tmp_path):
    messages = set()
    for i, (_, data, _, _) in enumerate(BAD):
        with pytest.raises(MissionError) as info:
            load_mission(_write(tmp_path, data, f"m{i}.yaml"))
        messages.add(str(info.value).split(": ", 1)[1])
    assert len(messages) == len(BAD)


@pytest.mark.parametrize("text, problem", [
    ("name: t\nroute: [unclosed\n", "not valid YAML (line 3"),
    ("- a\n- b\n", "a mission must be a mapping"),
    ("", "a mission must be a mapping"),
])
def test_unreadable_mission_names_the_file(tmp_path, capsys, text, problem):
    path = _write(tmp_path, text)
    assert cli.main(["fly", str(path)]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and problem in err, err


def test_missing_file(tmp_path, capsys):
    path = tmp_path / "nope.yaml"
    assert cli.main(["fly", str(path)]) == 2
    assert f"{path}: no such file" in capsys.readouterr().err


def test_bad_option_values_exit_2(tmp_path, capsys):
    path = _write(tmp_path, GOOD, "good.yaml")
    assert cli.main(["fly", str(path), "--return-mode", "fastest"]) == 2  # argparse choices
    assert cli.main(["fly", str(path), "--lockstep"]) == 2  # lockstep without --sitl
    assert "--lockstep" in capsys.readouterr().err
    assert cli.main(["fly", str(path), "--connect", "carrier-pigeon"]) == 2
    assert "--connect" in capsys.readouterr().err
    # --sitl listens on a free port of its own: a --connect beside it would be silently ignored
    assert cli.main(["fly", str(path), "--sitl", "--connect", "udpin:127.0.0.1:14540"]) == 2
    assert "--connect: not with --sitl" in capsys.readouterr().err


@pytest.mark.parametrize("path", sorted(MISSIONS.glob("*.yaml")), ids=lambda p: p.name)
def test_shipped_missions_load(path):
    m = load_mission(path)
    assert m.name == path.stem
    assert m.safety.inside(m.route.a_ned_m) and m.safety.inside(m.route.b_ned_m)


def test_paper_missions_fly_the_paper_speeds_and_worlds():
    for name, world in (("jet_roundtrip", "jet"), ("complex_roundtrip", "complex"), ("still_roundtrip", "still")):
        m = load_mission(MISSIONS / f"{name}.yaml")
        assert m.outbound.speed_m_s == 0.1 and m.return_leg.speed_m_s == 1.0  # paper section IV
        assert m.route.a_ned_m == (0.0, -1.25, -1.0) and m.route.b_ned_m == (0.0, 1.25, -1.0)  # DESIGN's route
        assert m.sitl.world == world


def test_defaults_are_design_and_method_values():
    m = mission_from_dict(GOOD, "good.yaml")
    assert isinstance(m, Mission)
    assert m.connection == "udpin:127.0.0.1:14540" and m.autopilot == "px4"
    assert (m.vehicle.mass_kg, m.vehicle.max_thrust_n) == (0.154, 4.6)  # paper Table I
    assert m.controller.kp_1_s2 == tuple(control.DEFAULT_KP_1_S2)
    assert m.controller.kd_1_s == tuple(control.DEFAULT_KD_1_S)
    assert m.controller.max_tilt_deg == control.DEFAULT_MAX_TILT_DEG
    assert m.controller.max_thrust_n == pytest.approx(control.DEFAULT_MAX_THRUST_FRACTION * 4.6)
    assert m.estimator.force_cutoff_hz == estimation.DEFAULT_FORCE_CUTOFF_HZ
    assert m.estimator.torque_cutoff_hz == estimation.DEFAULT_TORQUE_CUTOFF_HZ
    assert (m.map.lookup, m.map.k, m.map.max_distance_m) == (
        dmap.DEFAULT_LOOKUP, dmap.DEFAULT_K, dmap.DEFAULT_MAX_DISTANCE_M)
    # the look-ahead and the acceleration lead default to the vehicle's identified response lag
    assert m.map.lookahead_s is None and m.controller.acc_lead_s is None
    assert m.map.delay_compensation is True  # the record moved back by its estimate's delay
    assert m.map.response_smoothing is True  # the record low-passed to the vehicle's response
    assert m.ready_timeout_s == DEFAULT_READY_TIMEOUT_S
    assert (m.outbound.speed_m_s, m.return_leg.speed_m_s, m.return_leg.mode) == (0.1, 1.0, "map")
    assert (m.safety.max_tracking_error_m, m.safety.link_timeout_s) == (0.6, 0.5)


def test_controller_thrust_limits_scale_with_the_vehicle():
    m = mission_from_dict(_with(**{"vehicle.max_thrust_n": 10.0}), "v.yaml")
    assert m.controller.max_thrust_n == pytest.approx(control.DEFAULT_MAX_THRUST_FRACTION * 10.0)
    assert m.controller.min_thrust_n == pytest.approx(control.DEFAULT_MIN_THRUST_FRACTION * 10.0)


def test_waypoints_route_and_overrides():
    m = mission_from_dict(_with(route={"waypoints_ned_m": [[0, -1, -1], [0.5, 0, -1.2], [0, 1, -1]]}), "w.yaml")
    assert len(m.route.points_ned_m) == 3 and m.route.b_ned_m == (0.0, 1.0, -1.0)
    assert m.with_return_mode("baseline").return_leg.mode == "baseline"
    assert m.with_sitl(world="jet", seed=7).sitl.seed == 7
    with pmx() as info:
        m.with_connection("nonsense")
    assert "--connect" in str(info.value)
    assert math.isclose(m.route.points_ned_m[1][2], -1.2)


def pmx():
    return pytest.raises(MissionError)


# --- the SITL's radio and vibration (sitl: block, gcs --link-*) ---------------------------------

def test_the_sitl_block_takes_a_radio_and_vibration(tmp_path):
    m = mission_from_dict({**GOOD, "sitl": {"world": "jet", "link_loss": 0.1, "link_delay_ms": 20,
                                               "link_jitter_ms": 10, "vibration": True}}, "m.yaml")
    assert (m.sitl.link_loss, m.sitl.link_delay_ms, m.sitl.link_jitter_ms, m.sitl.vibration) == (0.1, 20.0, 10.0, True)
    assert m.with_sitl("still", 3).sitl.link_delay_ms == 20.0  # a new world or seed keeps the radio


@pytest.mark.parametrize("sitl,key,words", [
    ({"link_loss": 1.0}, "sitl.link_loss", "must be < 1"),
    ({"link_delay_ms": -1}, "sitl.link_delay_ms", "must be >= 0"),
    ({"link_delay_ms": 5, "link_jitter_ms": 10}, "sitl.link_jitter_ms", "must not exceed link_delay_ms 5"),
    ({"vibration": "yes"}, "sitl.vibration", "must be true or false"),
])
def test_a_bad_radio_names_its_key(sitl, key, words):
    with pytest.raises(MissionError, match=f"m.yaml: {key}: {words}"):
        mission_from_dict({**GOOD, "sitl": sitl}, "m.yaml")


def test_the_command_line_radio_is_checked_like_the_missions():
    m = mission_from_dict(GOOD, "m.yaml")
    assert m.with_link(0.2, 50, 20).sitl.link_jitter_ms == 20
    with pytest.raises(MissionError, match="sitl.link_jitter_ms: must not exceed link_delay_ms 0"):
        m.with_link(jitter_ms=3)


def test_map_lag_compensation_is_auto_shift_or_invert():
    assert mission_from_dict(GOOD, "good.yaml").map.lag_compensation == "auto"
    m = mission_from_dict({**GOOD, "map": {"lag_compensation": "invert"}}, "m.yaml")
    assert m.map.lag_compensation == "invert"
    with pytest.raises(MissionError, match=r"m.yaml: map.lag_compensation: must be one of auto, shift, invert, got 'predict'"):
        mission_from_dict({**GOOD, "map": {"lag_compensation": "predict"}}, "m.yaml")
