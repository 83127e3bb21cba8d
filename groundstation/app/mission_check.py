"""Checking and loading a mission file: the ``mission.Mission`` dataclasses from YAML, every key checked.

Every problem is a ``MissionError`` whose message names the file, the key path and the problem,
e.g. ``missions/x.yaml: return.speed_m_s: must be > 0, got -1``; each default is the dataclass
field's (``mission.py``), so it is written once. ``load_mission`` and ``mission_from_dict`` are
re-exported by ``groundstation.app.mission``.
"""

from __future__ import annotations

import math
import os
from dataclasses import replace
from pathlib import Path
from typing import Any

from groundstation.app.mission import (LOOKUPS, MAX_LAG_S, MAX_LINK_TIMEOUT_S, MAX_LOOKAHEAD_S, NAME_RE,
                                       FIRMWARES, RETURN_MODES, ROTOR_DRAG_MAX_1_S, ControllerSpec, EstimatorSpec, MapSpec,
                                       Mission, MissionError, OutboundSpec, ReturnSpec, RouteSpec, SafetySpec,
                                       SitlSpec, VehicleSpec)
from groundstation.link.connection import ConnectionUrlError, SigningKeyError, load_signing_key, parse_connection_url
from groundstation.link.profiles import PROFILES
from groundstation.method import control
from groundstation.method.dmap import LAG_COMPENSATIONS
from windback_schema import (Checker, Choice, Integer, Nullable, Number, Record, Text, Triple, kind,
                             read_yaml)


# -- checking ------------------------------------------------------------------------------------
TOP_KEYS = ("name", "connection", "autopilot", "vehicle", "sitl", "takeoff_altitude_m", "route", "outbound",
            "hold_at_b_s", "return", "controller", "estimator", "map", "safety", "signing_key_file",
            "ready_timeout_s")
ROUTE_KEYS = ("a_ned_m", "b_ned_m", "waypoints_ned_m")
_ROUTE_MISSING = "missing (give a_ned_m and b_ned_m, or waypoints_ned_m)"
_POINT = Triple()
_GAINS = Triple(Number(ge=0.0))


def _name(c: Checker, value: Any, key: str) -> str:
    name = Text()(c, value, key)
    if not NAME_RE.match(name):
        raise c.fail(key, f"use letters, digits, '_', '-' and '.' only (it names the run directory), got {name!r}")
    return name


def _connection(c: Checker, value: Any, key: str) -> str:
    url = Text()(c, value, key)
    try:
        parse_connection_url(url)
    except ConnectionUrlError as exc:
        raise c.fail(key, exc.problem) from None
    return url


def _vehicle(c: Checker, value: Any, key: str) -> VehicleSpec:
    vehicle = _VEHICLE(c, value, key)
    hover_n = vehicle.mass_kg * control.GRAVITY_M_S2
    if vehicle.max_thrust_n <= hover_n:
        raise c.fail(f"{key}.max_thrust_n", f"must exceed the weight mass_kg * {control.GRAVITY_M_S2} = "
                                            f"{hover_n:.3g} N to hover, got {vehicle.max_thrust_n:g}")
    return vehicle


def _boolean(c: Checker, value: Any, key: str) -> bool | None:
    if value is None or isinstance(value, bool):
        return value
    raise c.fail(key, f"must be true or false, got {kind(value)}")


def _flag(c: Checker, value: Any, key: str) -> bool:
    if isinstance(value, bool):
        return value
    raise c.fail(key, f"must be true or false, got {kind(value)}")


def check_link(c: Checker, spec: SitlSpec, key: str) -> SitlSpec:
    """The SITL radio's own rule (``sitl --link-jitter-ms``): the jitter may not exceed the delay."""
    for name, lo, hi in (("link_loss", 0.0, 1.0), ("link_delay_ms", 0.0, math.inf), ("link_jitter_ms", 0.0, math.inf)):
        v = getattr(spec, name)
        if not (math.isfinite(v) and lo <= v < hi):
            raise c.fail(f"{key}.{name}", f"must be in [{lo:g}, {hi:g}), got {v}")
    if spec.link_jitter_ms > spec.link_delay_ms:
        raise c.fail(f"{key}.link_jitter_ms", f"must not exceed link_delay_ms {spec.link_delay_ms:g}, "
                                              f"got {spec.link_jitter_ms:g}")
    return spec


def _route(c: Checker, value: Any, key: str) -> RouteSpec:
    r = c.mapping(value, key)
    c.only(r, key, ROUTE_KEYS)
    if "waypoints_ned_m" in r:
        if "a_ned_m" in r or "b_ned_m" in r:
            raise c.fail(key, "give either a_ned_m and b_ned_m, or waypoints_ned_m, not both")
        wps = r["waypoints_ned_m"]
        if not isinstance(wps, (list, tuple)) or len(wps) < 2:
            raise c.fail(f"{key}.waypoints_ned_m", f"must be a list of at least 2 points (A ... B), got {kind(wps)}")
        points = tuple(_POINT(c, p, f"{key}.waypoints_ned_m[{i}]") for i, p in enumerate(wps))
    else:
        for k in ("a_ned_m", "b_ned_m"):
            if k not in r:
                raise c.fail(f"{key}.{k}", _ROUTE_MISSING)
        points = (_POINT(c, r["a_ned_m"], f"{key}.a_ned_m"), _POINT(c, r["b_ned_m"], f"{key}.b_ned_m"))
    point_keys = _point_keys(key, r)
    for i in range(1, len(points)):
        if math.dist(points[i - 1], points[i]) < 1e-6:
            raise c.fail(point_keys[i], f"repeats the previous point {list(points[i - 1])}")
    for k, p in zip(point_keys, points):
        if p[2] >= 0.0:
            raise c.fail(k, f"must be above the ground (NED down < 0), got {list(p)}")
    return RouteSpec(points)


def _point_keys(key: str, route: dict) -> list[str]:
    """The key path of each point of a checked route."""
    if "waypoints_ned_m" in route:
        return [f"{key}.waypoints_ned_m[{i}]" for i in range(len(route["waypoints_ned_m"]))]
    return [f"{key}.a_ned_m", f"{key}.b_ned_m"]


def _estimator(c: Checker, value: Any, key: str) -> EstimatorSpec:
    estimator = _ESTIMATOR(c, value, key)
    loop_hz = 1.0 / control.TICK_S
    nyquist = 0.5 * loop_hz
    for k in ("force_cutoff_hz", "torque_cutoff_hz", "residual_cutoff_hz", "bias_cutoff_hz"):
        cutoff = getattr(estimator, k)
        if cutoff is not None and cutoff >= nyquist:
            raise c.fail(f"{key}.{k}", f"must be below the {loop_hz:g} Hz loop's Nyquist frequency {nyquist:g} Hz, "
                                       f"got {cutoff:g}")
    return estimator


def _safety(c: Checker, value: Any, key: str) -> SafetySpec:
    safety = _SAFETY(c, value, key)
    lo, hi = safety.geofence_min_ned_m, safety.geofence_max_ned_m
    for i, axis in enumerate("ned"):
        if not lo[i] < hi[i]:
            raise c.fail(f"{key}.geofence_max_ned_m", f"must exceed geofence_min_ned_m on every axis; "
                                                      f"{axis}: {hi[i]:g} <= {lo[i]:g}")
    return safety


def _signing_key_file(c: Checker, value: Any, key: str) -> str | None:
    """An existing file that holds a signing key; a relative path is relative to the mission file."""
    if value is None:
        return None
    p = Path(Text()(c, value, key))
    if not p.is_absolute():
        p = Path(c.path).parent / p
    if not p.is_file():
        raise c.fail(key, f"no such file: {p}")
    try:
        load_signing_key(p)
    except SigningKeyError as exc:
        raise c.fail(key, str(exc)) from None
    return str(p)


_VEHICLE = Record(VehicleSpec, {
    "mass_kg": Number(gt=0.0),
    "max_thrust_n": Number(gt=0.0),
    "motor_time_constant_s": Nullable(Number(ge=0.0, lt=MAX_LAG_S)),
    "rotor_drag_1_s": Nullable(Number(ge=0.0, le=ROTOR_DRAG_MAX_1_S)),
    "thrust_scale": _flag,
})
_SITL_RECORD = Record(SitlSpec, {"world": Text(), "seed": Integer(ge=0), "link_loss": Number(ge=0.0, lt=1.0),
                                 "link_delay_ms": Number(ge=0.0), "link_jitter_ms": Number(ge=0.0),
                                 "vibration": _boolean, "firmware": Nullable(Choice(FIRMWARES)),
                                 "airframe": Nullable(Text())})


def _sitl(c: Checker, value: Any, key: str) -> SitlSpec:
    return check_link(c, _SITL_RECORD(c, value, key), key)
_OUTBOUND = Record(OutboundSpec, {"speed_m_s": Number(gt=0.0)})
_RETURN = Record(ReturnSpec, {"speed_m_s": Number(gt=0.0), "mode": Choice(RETURN_MODES)})
_CONTROLLER = Record(ControllerSpec, {
    "kp": _GAINS,
    "kd": _GAINS,
    "max_tilt_deg": Number(gt=0.0, lt=90.0),
    "acc_lead_s": Nullable(Number(ge=0.0, lt=MAX_LAG_S)),
    "vertical_acc_lead_s": Number(ge=0.0, lt=MAX_LAG_S),
    "feedback_lead": _flag,
}, names={"kp": "kp_1_s2", "kd": "kd_1_s"},
    allowed=("kp", "kd", "max_tilt_deg", "min_thrust_n", "max_thrust_n", "acc_lead_s", "vertical_acc_lead_s",
             "feedback_lead"))
_ESTIMATOR = Record(EstimatorSpec, {
    "force_cutoff_hz": Number(gt=0.0),
    "torque_cutoff_hz": Number(gt=0.0),
    "residual_cutoff_hz": Number(gt=0.0),
    "bias_cutoff_hz": Nullable(Number(gt=0.0)),
    "observer": _flag,
    "position_noise_m": Nullable(Number(gt=0.0)),
    "disturbance_walk_m_s2": Number(gt=0.0),
})
_MAP = Record(MapSpec, {
    "lookup": Choice(LOOKUPS),
    "k": Integer(ge=1),
    "max_distance_m": Number(gt=0.0),
    "lookahead_s": Nullable(Number(ge=0.0, le=MAX_LOOKAHEAD_S)),
    "vertical_lookahead_s": Number(ge=0.0, le=MAX_LOOKAHEAD_S),
    "lag_compensation": Choice(("auto",) + LAG_COMPENSATIONS),
    "delay_compensation": _flag,
    "response_smoothing": _flag,
    "return_learning": _flag,
})
_SAFETY = Record(SafetySpec, {
    "geofence_min_ned_m": _POINT,
    "geofence_max_ned_m": _POINT,
    "max_tracking_error_m": Number(gt=0.0),
    "link_timeout_s": Number(gt=0.0, le=MAX_LINK_TIMEOUT_S),
})
_MISSION = Record(Mission, {
    "name": _name,
    "connection": _connection,
    "autopilot": Choice(tuple(PROFILES)),
    "vehicle": _vehicle,
    "sitl": _sitl,
    "takeoff_altitude_m": Number(gt=0.0),
    "route": _route,
    "outbound": _OUTBOUND,
    "hold_at_b_s": Number(ge=0.0),
    "return": _RETURN,
    "estimator": _estimator,
    "map": _MAP,
    "safety": _safety,
    "signing_key_file": _signing_key_file,
    "ready_timeout_s": Number(gt=0.0),
}, names={"return": "return_leg"}, allowed=TOP_KEYS)  # the controller depends on the vehicle: see below


# -- loading -------------------------------------------------------------------------------------
def load_mission(path: str | os.PathLike) -> Mission:
    """Read and validate a mission file; raises MissionError (file, key path, problem)."""
    return mission_from_dict(read_yaml(path, MissionError, what="mission YAML file"), str(path))


def mission_from_dict(data: Any, path: str = "<mission>") -> Mission:
    """Validate an already parsed mission (``path`` names it in messages)."""
    c = Checker(path, MissionError)
    if not isinstance(data, dict):
        raise c.fail(None, f"a mission must be a mapping of keys, got {kind(data)}")
    if "name" not in data:
        raise c.fail("name", "missing (every mission needs a name)")
    if "route" not in data:
        raise c.fail("route", _ROUTE_MISSING)
    mission = _MISSION(c, data, None, path=path)
    mission = replace(mission, controller=_load_controller(c, data.get("controller"), mission.vehicle))
    safety = mission.safety
    lo, hi = safety.geofence_min_ned_m, safety.geofence_max_ned_m
    for k, p in zip(_point_keys("route", data["route"]), mission.route.points_ned_m):
        if not safety.inside(p):
            raise c.fail(k, f"{list(p)} is outside the geofence {list(lo)} .. {list(hi)}")
    fw = mission.sitl.firmware
    if fw is not None and mission.autopilot != fw:
        raise c.fail("sitl.firmware", f"{fw} firmware is flown with autopilot: {fw}, got autopilot: {mission.autopilot}")
    if -mission.takeoff_altitude_m < lo[2]:
        raise c.fail("takeoff_altitude_m", f"{mission.takeoff_altitude_m:g} m climbs above the geofence's top "
                                           f"(geofence_min_ned_m[2] = {lo[2]:g})")
    return mission


def _load_controller(c: Checker, value: Any, vehicle: VehicleSpec) -> ControllerSpec:
    """The controller section; its thrust limits default to the method's fractions of this
    mission's ``vehicle.max_thrust_n`` and are checked against the vehicle's weight."""
    data = c.mapping(value, "controller")
    lo = Number(gt=0.0)(c, data.get("min_thrust_n", control.DEFAULT_MIN_THRUST_FRACTION * vehicle.max_thrust_n),
                        "controller.min_thrust_n")
    hi = Number(gt=lo, le=vehicle.max_thrust_n)(
        c, data.get("max_thrust_n", control.DEFAULT_MAX_THRUST_FRACTION * vehicle.max_thrust_n),
        "controller.max_thrust_n")
    hover_n = vehicle.mass_kg * control.GRAVITY_M_S2
    if hi <= hover_n:
        raise c.fail("controller.max_thrust_n", f"must exceed the weight {hover_n:.3g} N to hover, got {hi:g}")
    if lo >= hover_n:
        raise c.fail("controller.min_thrust_n", f"must be below the weight {hover_n:.3g} N to descend, got {lo:g}")
    return _CONTROLLER(c, data, "controller", min_thrust_n=lo, max_thrust_n=hi)
