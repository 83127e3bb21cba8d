"""Round-trip missions: a YAML file checked completely, before anything connects, into frozen dataclasses.

The dataclasses and their defaults are here; the checking and loading is ``mission_check``
(``load_mission`` and ``mission_from_dict`` are importable from both).

Every key of DESIGN's "Missions" has a default except ``name`` and ``route``; unknown keys are
errors; every problem is a ``MissionError`` whose message names the file, the key path and the
problem, e.g. ``missions/x.yaml: return.speed_m_s: must be > 0, got -1``. Each default is
written once, as the default of its dataclass field below (the checks leave a key the file
omits to the dataclass, ``windback_schema.Record``); the vehicle, controller, estimator and map
defaults are those of the method package (``groundstation.method``), so a mission that leaves
them out flies what docs/control.md derives.

Beyond DESIGN's keys: ``vehicle.motor_time_constant_s`` (the motor lag the force estimate
assumes; left out, the vehicle's VEH_MOT_TAU_S parameter when it has one, else the method's
default), ``vehicle.rotor_drag_1_s`` (the rotor momentum-drag coefficient that moves the record
to the return's speed; left out, the autopilot's own parameter, PX4 ``EKF2_MCOEF`` or ArduPilot
``EK3_DRAG_MCOEF``, else 0), ``controller.acc_lead_s``/``vertical_acc_lead_s`` (how far ahead the reference
acceleration is fed forward), ``estimator.residual_cutoff_hz`` (eq. 10's residual filter),
``estimator.bias_cutoff_hz`` (accelerometer-bias estimate; null turns it off),
``estimator.observer``, ``position_noise_m`` and ``disturbance_walk_m_s2`` (the disturbance
observer that fuses eq. 7 with the position, ``method.observer``; false flies the paper's
low-pass filters),
``map.vertical_lookahead_s`` (look-ahead of the vertical force), ``map.lag_compensation`` and
``map.delay_compensation`` (the record moved back by its estimate's delay; docs/control.md),
``map.response_smoothing`` (the record low-passed to the vehicle's response at the return's
speed), ``map.return_learning`` (with ``--map``, the earlier trips' returns learnt) and ``signing_key_file`` (MAVLink 2
signing; a relative path is relative to the mission file).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field, replace

from groundstation.link.connection import ConnectionUrlError, parse_connection_url
from groundstation.method import control, dmap, estimation, return_modes
from groundstation.method import observer as observer_method
from windback_schema import Checker, SchemaError

Vec3 = tuple[float, float, float]

RETURN_MODES = tuple(return_modes.MODES)
"""Return-leg control variants (DESIGN's table, one class each in method.return_modes); the
outbound always flies ``baseline``."""
LOOKUPS = dmap.LOOKUPS
DEFAULT_CONNECTION = "udpin:127.0.0.1:14540"
#: Largest accepted ``vehicle.rotor_drag_1_s``, 1/s: the range PX4 gives ``EKF2_MCOEF`` (0..1).
ROTOR_DRAG_MAX_1_S = 1.0
DEFAULT_GEOFENCE_MIN_NED_M = (-5.0, -5.0, -4.0)
DEFAULT_GEOFENCE_MAX_NED_M = (5.0, 5.0, 0.5)
"""Default geofence, m NED: a 10 m x 10 m room up to 4 m; +0.5 m down leaves room for a floor below the origin."""
DEFAULT_MAX_TRACKING_ERROR_M = 0.6
DEFAULT_LINK_TIMEOUT_S = 0.5
DEFAULT_READY_TIMEOUT_S = 90.0
"""Wall seconds to wait for the vehicle to be ready to fly (``ready_timeout_s``, ``gcs fly
--ready-timeout``). ArduPilot Copter SITL boots when the first client connects and publishes
LOCAL_POSITION_NED only once EKF3 uses GPS, about 40 s later (docs/autopilot.md); this is twice
that plus margin. PX4 SITL and windback's SITL are ready at once."""
NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$")
#: Longest accepted map look-ahead, s (``map.lookahead_s``, ``map.vertical_lookahead_s``): far
#: beyond any lag of the vehicle (the default is 0.11 s).
MAX_LOOKAHEAD_S = 5.0
#: Bound (exclusive) of ``vehicle.motor_time_constant_s`` and the feed-forward leads, s: a lag of
#: a second is no multirotor's.
MAX_LAG_S = 1.0
#: Longest accepted ``safety.link_timeout_s``, s.
MAX_LINK_TIMEOUT_S = 30.0


class MissionError(SchemaError):
    """A mission file is unreadable or invalid. ``str()`` is ``FILE: KEY: PROBLEM``
    (``MissionError(path, key, problem)``, key None for the file as a whole)."""


# -- the mission ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class VehicleSpec:
    """What control and estimation assume about the airframe."""

    mass_kg: float = control.DEFAULT_MASS_KG
    max_thrust_n: float = control.DEFAULT_MAX_THRUST_TOTAL_N  # normalized thrust = thrust_n / max_thrust_n
    motor_time_constant_s: float | None = None  # None: the vehicle's VEH_MOT_TAU_S, else the method's default
    rotor_drag_1_s: float | None = None  # 1/s; None: the autopilot's drag parameter (profile), else 0
    # measure the thrust scale in the hover at A and apply it (method.hover); False: the model as given
    thrust_scale: bool = True


FIRMWARES = ("px4", "ardupilot")
"""Firmwares ``sitl --firmware`` can be the physics of (mission key ``sitl.firmware``)."""


@dataclass(frozen=True)
class SitlSpec:
    """Used only with ``gcs fly --sitl`` and ``gcs experiment``: the SITL's world and noise seed,
    the radio between it and the ground station (``sitl --link-loss/--link-delay-ms/
    --link-jitter-ms``: each datagram, both ways, lost with probability ``link_loss`` or delivered
    after ``link_delay_ms`` +- uniform ``link_jitter_ms``), and the rotor vibration in its
    accelerometer (None: the vehicle parameter file's choice)."""

    world: str = "still"
    seed: int = 0
    link_loss: float = 0.0
    link_delay_ms: float = 0.0
    link_jitter_ms: float = 0.0
    vibration: bool | None = None
    # A real firmware on windback's physics (``sitl --firmware``): "px4" or "ardupilot", started
    # from PX4_SITL_ROOTFS / ARDUPILOT_SITL_BIN; None: windback's own onboard autopilot.
    firmware: str | None = None
    # The physics' airframe (``sitl --params``, with a firmware or windback's own autopilot): a
    # packaged name or a parameter file; None: "iris" with a firmware (the airframe both
    # firmwares ship gains for), the packaged vehicle without.
    airframe: str | None = None


@dataclass(frozen=True)
class RouteSpec:
    """The route A -> B as a polyline (two points for a straight route), NED, m."""

    points_ned_m: tuple[Vec3, ...]

    @property
    def a_ned_m(self) -> Vec3:
        return self.points_ned_m[0]

    @property
    def b_ned_m(self) -> Vec3:
        return self.points_ned_m[-1]


@dataclass(frozen=True)
class OutboundSpec:
    speed_m_s: float = 0.1  # m/s, the paper's slow outbound (section IV)


@dataclass(frozen=True)
class ReturnSpec:
    speed_m_s: float = 1.0  # m/s, the paper's fast return (section IV)
    mode: str = "map"


@dataclass(frozen=True)
class ControllerSpec:
    """Cascaded PD gains per NED axis (mission keys ``kp`` 1/s^2, ``kd`` 1/s) and limits.

    Defaults from ``groundstation.method.control``; the thrust limits default to that module's
    fractions of the vehicle's maximum thrust (here the default vehicle's; a mission's loader
    derives them from its ``vehicle.max_thrust_n``).
    """

    kp_1_s2: Vec3 = control.DEFAULT_KP_1_S2
    kd_1_s: Vec3 = control.DEFAULT_KD_1_S
    max_tilt_deg: float = control.DEFAULT_MAX_TILT_DEG
    min_thrust_n: float = control.DEFAULT_MIN_THRUST_FRACTION * control.DEFAULT_MAX_THRUST_TOTAL_N
    max_thrust_n: float = control.DEFAULT_MAX_THRUST_FRACTION * control.DEFAULT_MAX_THRUST_TOTAL_N
    # reference acceleration taken this far ahead, s; None: the vehicle's response lag identified
    # in flight (method.response), control.DEFAULT_ACC_LEAD_S until it is known
    acc_lead_s: float | None = None
    vertical_acc_lead_s: float = control.DEFAULT_VERTICAL_ACC_LEAD_S
    # lead the horizontal feedback from the vehicle's identified first-order response to the
    # design's (control.FeedbackLead, method.response.LeadSchedule.feedback_lead); False: never
    feedback_lead: bool = True


@dataclass(frozen=True)
class EstimatorSpec:
    force_cutoff_hz: float = estimation.DEFAULT_FORCE_CUTOFF_HZ
    torque_cutoff_hz: float = estimation.DEFAULT_TORQUE_CUTOFF_HZ
    residual_cutoff_hz: float = estimation.DEFAULT_RESIDUAL_CUTOFF_HZ
    bias_cutoff_hz: float | None = estimation.DEFAULT_BIAS_CUTOFF_HZ  # accelerometer bias; None: off
    # the live estimate: the disturbance observer (method.observer), or False for the paper's
    # eq. (7) low-pass and eq. (10) residual low-pass
    observer: bool = True
    # noise of the position the vehicle reports, m per sample; None: the observer does not use it
    position_noise_m: float | None = observer_method.DEFAULT_POSITION_NOISE_M
    disturbance_walk_m_s2: float = observer_method.DEFAULT_DISTURBANCE_WALK_M_S2  # change per tick, rms


@dataclass(frozen=True)
class MapSpec:
    """Map lookup on the return (``groundstation.method.dmap`` defaults)."""

    lookup: str = dmap.DEFAULT_LOOKUP
    k: int = dmap.DEFAULT_K
    max_distance_m: float = dmap.DEFAULT_MAX_DISTANCE_M
    # horizontal look-ahead, s; None: the vehicle's response lag identified in flight, else
    # dmap.DEFAULT_LOOKAHEAD_S
    lookahead_s: float | None = None
    vertical_lookahead_s: float = dmap.DEFAULT_VERTICAL_LOOKAHEAD_S
    # how the feed-forward meets the response lag: "shift" (the record one lag ahead), "invert"
    # (its first-order inverse, f + tau df/dt; dmap.MapFeedForward), or "auto": invert where the
    # vehicle's lag was identified and adopted (a vehicle slower than the design), else shift
    lag_compensation: str = "auto"
    # move the record back along the path by the outbound estimate's delay before the return
    # (the force recorded at a place is the one met a delay earlier; docs/control.md "Where the
    # record was taken"); false feeds it where it was recorded
    delay_compensation: bool = True
    # low-pass the record along the path to the vehicle's response at the return's speed (a
    # Gaussian of sigma sqrt(ln 2) v_return tau, dmap.response_smoothing_sigma_m; docs/control.md
    # "Smoothing the record to the vehicle's response"), tau the vehicle's lag where the lag
    # compensation is the shift and the design's where it is the inverse; false feeds it as recorded
    response_smoothing: bool = True
    # with --map, feed forward what the feedback still did on the earlier trips' returns, shrunk
    # to the part that repeats (method.learning; docs/control.md "Learning the return over trips")
    return_learning: bool = True


@dataclass(frozen=True)
class SafetySpec:
    geofence_min_ned_m: Vec3 = DEFAULT_GEOFENCE_MIN_NED_M
    geofence_max_ned_m: Vec3 = DEFAULT_GEOFENCE_MAX_NED_M
    max_tracking_error_m: float = DEFAULT_MAX_TRACKING_ERROR_M
    link_timeout_s: float = DEFAULT_LINK_TIMEOUT_S

    def inside(self, pos_ned_m, floor: bool = True) -> bool:
        """Within the geofence; ``floor`` False leaves its floor (the largest down) out: a vehicle
        on the ground below it before take-off, or landing to that ground (safety.check_in_flight)."""
        lo, hi = self.geofence_min_ned_m, self.geofence_max_ned_m
        return (all(lo[i] <= pos_ned_m[i] <= hi[i] for i in range(2))
                and lo[2] <= pos_ned_m[2] and (not floor or pos_ned_m[2] <= hi[2]))


@dataclass(frozen=True)
class Mission:
    """A validated mission. ``path`` is the file it came from (for messages and relative paths)."""

    name: str
    path: str
    route: RouteSpec
    connection: str = DEFAULT_CONNECTION
    autopilot: str = "px4"
    vehicle: VehicleSpec = field(default_factory=VehicleSpec)
    sitl: SitlSpec = field(default_factory=SitlSpec)
    takeoff_altitude_m: float = 1.0
    outbound: OutboundSpec = field(default_factory=OutboundSpec)
    hold_at_b_s: float = 2.0
    return_leg: ReturnSpec = field(default_factory=ReturnSpec)
    controller: ControllerSpec = field(default_factory=ControllerSpec)
    estimator: EstimatorSpec = field(default_factory=EstimatorSpec)
    map: MapSpec = field(default_factory=MapSpec)
    safety: SafetySpec = field(default_factory=SafetySpec)
    signing_key_file: str | None = None
    ready_timeout_s: float = DEFAULT_READY_TIMEOUT_S

    def with_return_mode(self, mode: str) -> "Mission":
        if mode not in RETURN_MODES:
            raise MissionError(self.path, "return.mode", f"must be one of {', '.join(RETURN_MODES)}, got {mode!r}")
        return replace(self, return_leg=replace(self.return_leg, mode=mode))

    def with_sitl(self, world: str | None = None, seed: int | None = None) -> "Mission":
        return replace(self, sitl=replace(self.sitl, world=self.sitl.world if world is None else world,
                                          seed=self.sitl.seed if seed is None else int(seed)))

    def with_link(self, loss: float | None = None, delay_ms: float | None = None, jitter_ms: float | None = None,
                  vibration: bool | None = None, origin: str = "the command line") -> "Mission":
        """The SITL's radio and vibration overridden where given (checked like the mission's keys)."""
        s = self.sitl
        spec = replace(s, link_loss=s.link_loss if loss is None else loss,
                       link_delay_ms=s.link_delay_ms if delay_ms is None else delay_ms,
                       link_jitter_ms=s.link_jitter_ms if jitter_ms is None else jitter_ms,
                       vibration=s.vibration if vibration is None else vibration)
        from groundstation.app.mission_check import check_link  # the checks live there

        check_link(Checker(origin, MissionError), spec, "sitl")
        return replace(self, sitl=spec)

    def with_connection(self, url: str, origin: str = "--connect") -> "Mission":
        try:
            parse_connection_url(url)
        except ConnectionUrlError as exc:
            raise MissionError(origin, None, f"bad connection URL: {exc.problem}") from None
        return replace(self, connection=url)

    def leg_speeds(self) -> dict[str, float]:
        return {"outbound": self.outbound.speed_m_s, "return": self.return_leg.speed_m_s}


def controller_gains(mission: Mission) -> control.ControllerGains:
    """The method package's ControllerGains for this mission."""
    spec = mission.controller
    return control.ControllerGains(kp_1_s2=spec.kp_1_s2, kd_1_s=spec.kd_1_s, max_tilt_deg=spec.max_tilt_deg,
                                   min_thrust_n=spec.min_thrust_n, max_thrust_n=spec.max_thrust_n)


# the loader, re-exported here (it builds the dataclasses above, so it is imported after them)
from groundstation.app.mission_check import load_mission, mission_from_dict  # noqa: E402,F401
