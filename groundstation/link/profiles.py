"""Autopilot profiles (what differs between PX4 and ArduPilot) and the attitude-setpoint sender.

Everything the flight needs to know about a particular autopilot lives in one frozen
``AutopilotProfile``; the flight itself is autopilot-neutral.

PX4 (v1.17; also ``sitl``): offboard is entered with MAV_CMD_DO_SET_MODE param1 = 1
(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), param2 = 6 (main mode OFFBOARD), param3 = 0, after
setpoints have been streaming (PX4 refuses OFFBOARD without a recent SET_*_TARGET younger than
COM_OF_LOSS_T); the HEARTBEAT then carries custom_mode = 6 << 16. SET_ATTITUDE_TARGET's thrust
0..1 is the collective thrust as a fraction of the maximum, so thrust_norm = thrust_n /
vehicle.max_thrust_n. Landing on abort: MAV_CMD_NAV_LAND (AUTO.LAND).

ArduPilot Copter (4.x): GUIDED_NOGPS is custom mode 20 (DO_SET_MODE param1 = 1, param2 = 20). It
accepts SET_ATTITUDE_TARGET only in guided modes, with the thrust-ignore bit clear and the three
body-rate bits all set or all clear (we set all three: attitude only), the quaternion of unit norm
within 1e-3. ``thrust`` is a climb-rate demand (0.5 holds altitude) unless bit 3 (value 8) of
GUID_OPTIONS is set, which makes it collective thrust: the profile requires that bit and sets it
before the flight when it is clear (it is an ordinary writable parameter; it takes effect at the
next mode change, which our GUIDED_NOGPS switch is). ArduPilot's thrust-to-throttle curve
(MOT_THST_EXPO) is not linear and its hover throttle MOT_THST_HOVER is learned: set the mission's
``vehicle.max_thrust_n`` to m g / MOT_THST_HOVER so that the hover point is right; the profile reads
MOT_THST_HOVER and warns when the mission disagrees by more than 25 %. Setpoints may go before or
after the mode switch (GUID_TIMEOUT, 3 s, levels the vehicle if they stop). Landing on abort:
DO_SET_MODE LAND (mode 9). ArduPilot disarms by itself after landing (DISARM_DELAY); our disarm
command then finds it disarmed already.

Arming and take-off, both autopilots: the vehicle is armed after the mode switch (PX4 arms in
OFFBOARD; ArduPilot arms in GUIDED_NOGPS, which needs no position estimate of its own). Neither
autopilot's take-off command is used (PX4's AUTO.TAKEOFF and ArduPilot's NAV_TAKEOFF fly their
own position controller, and GUIDED_NOGPS has none): the take-off is the reference's climb,
flown with attitude setpoints like the rest of the round trip, starting at the tick the arming
is acknowledged (ArduPilot disarms a vehicle left on the ground at low throttle after
DISARM_DELAY, 10 s; the climb begins at once). Thrust before arming is zero; PX4 spins the
motors at idle once armed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import all as mavlink2

from groundstation.link.session import ParamError, Session

PX4_OFFBOARD_MAIN_MODE = 6
PX4_MAIN_MODES = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED",
                  8: "RATTITUDE", 9: "SIMPLE", 10: "TERMINATION"}
PX4_AUTO_SUB_MODES = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND", 8: "FOLLOW_TARGET",
                      9: "PRECLAND", 10: "VTOL_TAKEOFF"}
ARDUCOPTER_MODES = {0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL",
                    7: "CIRCLE", 9: "LAND", 11: "DRIFT", 13: "SPORT", 14: "FLIP", 15: "AUTOTUNE", 16: "POSHOLD",
                    17: "BRAKE", 18: "THROW", 19: "AVOID_ADSB", 20: "GUIDED_NOGPS", 21: "SMART_RTL"}
ARDUCOPTER_GUIDED_NOGPS = 20
ARDUCOPTER_LAND = 9
GUID_OPTIONS_THRUST_BIT = 8
"""GUID_OPTIONS bit 3: SET_ATTITUDE_TARGET thrust is collective thrust, not a climb rate."""
HOVER_THRUST_MISMATCH = 0.25
"""Warn when m g / max_thrust_n differs from the autopilot's learned hover throttle by more than this fraction."""

ATTITUDE_IGNORE_BODY_RATES = (mavlink2.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
                              | mavlink2.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                              | mavlink2.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE)  # 1 | 2 | 4 = 7


@dataclass(frozen=True)
class ParamRequirement:
    """Bits that must be set in an integer parameter before the flight (set when clear)."""

    name: str
    bits: int
    why: str


NOT_YET_RESULTS = (mavlink2.MAV_RESULT_TEMPORARILY_REJECTED, mavlink2.MAV_RESULT_DENIED)
"""Command results that say "not ready yet" (a profile's default ``arm_retry_results``)."""


@dataclass(frozen=True)
class AutopilotProfile:
    """What one autopilot needs: mode numbers, how offboard is entered, setpoint encoding.

    Attributes
    ----------
    mav_autopilot : int
        MAV_AUTOPILOT expected in the vehicle's HEARTBEAT (a mismatch is reported, not fatal).
    offboard_set_mode : (param1, param2, param3) of MAV_CMD_DO_SET_MODE entering offboard control.
    offboard_custom_mode : HEARTBEAT custom_mode while in it, compared under ``custom_mode_mask``.
    land_set_mode : DO_SET_MODE params that land, or None to send MAV_CMD_NAV_LAND.
    attitude_type_mask : SET_ATTITUDE_TARGET type_mask (bits 1, 2, 4 ignore the body rates).
    stream_before_offboard_s : vehicle seconds of setpoints sent before asking for the mode.
    rotor_drag_param : the autopilot's rotor momentum-drag coefficient (1/s, linear in air speed),
        read before the flight to move the record to the return's speed (mission
        ``vehicle.rotor_drag_1_s`` overrides it).
    arming_delay_s : vehicle seconds after the arming ACK during which the motors do not spin
        whatever is commanded (ArduCopter: ``ARMING_DELAY_SEC`` = 2 s, ArduCopter/config.h).
    simulated_drag_params : (drag, mass) parameters of an autopilot that simulates its own physics
        (PX4 SIH: linear drag ``D = -SIH_KDV v`` in N/(m/s), ``SIH_MASS`` in kg): where the vehicle
        has them, their ratio is its true linear drag (1/s), used before ``rotor_drag_param``
        (the estimator's model of it).
    arm_retry_results : arming refusals that mean "not ready yet": the arming is tried again
        (app.takeoff.tick_arm) until the ready timeout. PX4 answers TEMPORARILY_REJECTED or
        DENIED while its health checks settle; ArduPilot answers every failed arming check with
        FAILED (GCS_MAVLINK::handle_command_component_arm_disarm), and some of them are only a
        matter of time after boot (``AP_Arming::ins_accels_consistent`` wants the accelerometers
        consistent for 10 s), so FAILED is one of its retries.
    spool_time_param : parameter holding the motors' spool-up time, s (ArduPilot
        ``MOT_SPOOL_TIME``, default 0.5 s): the first positive thrust after arming spools the motors
        up over this time before they follow the command. The take-off waits for both.
    """

    name: str
    mav_autopilot: int
    offboard_mode_name: str
    offboard_set_mode: tuple[float, float, float]
    offboard_custom_mode: int
    custom_mode_mask: int
    land_set_mode: tuple[float, float, float] | None
    attitude_type_mask: int
    stream_before_offboard_s: float
    required_params: tuple[ParamRequirement, ...] = ()
    hover_throttle_param: str | None = None
    rotor_drag_param: str | None = None
    simulated_drag_params: tuple[str, str] | None = None
    arming_delay_s: float = 0.0
    spool_time_param: str | None = None
    mode_names: tuple[tuple[int, str], ...] = field(default=(), repr=False)
    arm_retry_results: tuple[int, ...] = NOT_YET_RESULTS

    def is_offboard(self, custom_mode: int) -> bool:
        return (custom_mode & self.custom_mode_mask) == self.offboard_custom_mode

    def mode_name(self, custom_mode: int) -> str:
        """Readable mode of a HEARTBEAT custom_mode."""
        if self.name == "px4":
            main = (custom_mode >> 16) & 0xFF
            sub = (custom_mode >> 24) & 0xFF
            name = PX4_MAIN_MODES.get(main, f"MODE{main}")
            if main == 4 and sub:
                name += "." + PX4_AUTO_SUB_MODES.get(sub, str(sub))
            return name
        return dict(self.mode_names).get(custom_mode, f"MODE{custom_mode}")

    @staticmethod
    def thrust_norm(thrust_n: float, max_thrust_n: float) -> float:
        """Collective thrust (N) as SET_ATTITUDE_TARGET's 0..1 fraction of ``max_thrust_n``, clipped."""
        x = thrust_n / max_thrust_n
        return 0.0 if x < 0.0 else 1.0 if x > 1.0 else x


PX4 = AutopilotProfile(
    name="px4",
    mav_autopilot=mavlink2.MAV_AUTOPILOT_PX4,
    offboard_mode_name="OFFBOARD",
    offboard_set_mode=(float(mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(PX4_OFFBOARD_MAIN_MODE), 0.0),
    offboard_custom_mode=PX4_OFFBOARD_MAIN_MODE << 16,
    custom_mode_mask=0x00FF0000,
    land_set_mode=None,
    attitude_type_mask=ATTITUDE_IGNORE_BODY_RATES,
    stream_before_offboard_s=0.5,
    rotor_drag_param="EKF2_MCOEF",  # PX4 EKF2: propeller momentum drag, 1/s (default 0.15, 0..1)
    # PX4 SIH (src/modules/simulation/simulator_sih): quadx drag Fa = -SIH_KDV v_E (default 1.0 N/(m/s))
    simulated_drag_params=("SIH_KDV", "SIH_MASS"),
)

ARDUPILOT = AutopilotProfile(
    name="ardupilot",
    mav_autopilot=mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
    offboard_mode_name="GUIDED_NOGPS",
    offboard_set_mode=(float(mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(ARDUCOPTER_GUIDED_NOGPS), 0.0),
    offboard_custom_mode=ARDUCOPTER_GUIDED_NOGPS,
    custom_mode_mask=0xFFFFFFFF,
    land_set_mode=(float(mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(ARDUCOPTER_LAND), 0.0),
    attitude_type_mask=ATTITUDE_IGNORE_BODY_RATES,
    stream_before_offboard_s=0.2,
    required_params=(ParamRequirement("GUID_OPTIONS", GUID_OPTIONS_THRUST_BIT,
                                      "SET_ATTITUDE_TARGET thrust as collective thrust, not climb rate"),),
    hover_throttle_param="MOT_THST_HOVER",
    rotor_drag_param="EK3_DRAG_MCOEF",  # ArduPilot EKF3: momentum drag, 1/s (default 0: unset)
    arming_delay_s=2.0,  # ArduCopter/config.h ARMING_DELAY_SEC
    spool_time_param="MOT_SPOOL_TIME",
    mode_names=tuple(sorted(ARDUCOPTER_MODES.items())),
    arm_retry_results=NOT_YET_RESULTS + (mavlink2.MAV_RESULT_FAILED,),
)

PROFILES: dict[str, AutopilotProfile] = {"px4": PX4, "ardupilot": ARDUPILOT}
"""Autopilot profiles by mission ``autopilot`` name."""


def get_profile(name: str) -> AutopilotProfile:
    try:
        return PROFILES[name]
    except KeyError:
        raise ValueError(f"unknown autopilot {name!r}; expected one of {', '.join(PROFILES)}") from None


def prepare_params(session: Session, profile: AutopilotProfile) -> list[str]:
    """Make the vehicle's parameters what the profile requires; returns what was changed, as text.

    Raises session.ParamError when a required parameter cannot be read or set.
    """
    changes = []
    for req in profile.required_params:
        value = int(round(session.read_param(req.name)))
        if value & req.bits != req.bits:
            new = value | req.bits
            session.set_param(req.name, float(new), mavlink2.MAV_PARAM_TYPE_INT32)
            changes.append(f"{req.name} {value} -> {new} ({req.why})")
    return changes


def hover_thrust_warning(session: Session, profile: AutopilotProfile, mass_kg: float, max_thrust_n: float,
                         gravity_m_s2: float) -> str | None:
    """Compare the mission's hover fraction m g / max_thrust_n with the autopilot's learned hover throttle."""
    if profile.hover_throttle_param is None:
        return None
    try:
        hover = session.read_param(profile.hover_throttle_param)
    except ParamError:  # the autopilot does not publish it: nothing to compare
        return None
    ours = mass_kg * gravity_m_s2 / max_thrust_n
    if hover > 0 and abs(ours - hover) > HOVER_THRUST_MISMATCH * hover:
        return (f"{profile.hover_throttle_param} is {hover:.2f} but the mission's vehicle hovers at "
                f"{ours:.2f} of max_thrust_n: set vehicle.max_thrust_n to {mass_kg * gravity_m_s2 / hover:.2f} N")
    return None


class SetpointError(ValueError):
    """A setpoint that must not go out (non-finite attitude or thrust)."""


class AttitudeSetpointSender:
    """Sends SET_ATTITUDE_TARGET: attitude quaternion (FRD -> NED, [w, x, y, z]) and collective thrust.

    ``send`` normalizes ``thrust_n`` by ``max_thrust_n`` (the profile's rule) and ignores the body
    rates (type_mask from the profile). The message is encoded with keyword arguments: pymavlink
    2.4.50's ``set_attitude_target_send`` has no ``thrust_body`` parameter, so a tenth positional
    argument would silently become ``force_mavlink1`` and go out as unsigned MAVLink 1.
    """

    def __init__(self, session: Session, profile: AutopilotProfile, max_thrust_n: float):
        if not max_thrust_n > 0:
            raise ValueError(f"max_thrust_n must be > 0, got {max_thrust_n}")
        self.session = session
        self.profile = profile
        self.max_thrust_n = float(max_thrust_n)
        # every thrust is sent times this (method.hover: the vehicle's thrust against the model's)
        self.thrust_scale = 1.0
        self.sent = 0
        self.last_q_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
        self.last_thrust_n = 0.0
        self.last_thrust_norm = 0.0
        self._last_time_ms = 0

    def send(self, q_wxyz, thrust_n: float, time_boot_ms: int = 0) -> float:
        """Send one setpoint; returns the normalized thrust that went out."""
        w, x, y, z = (float(v) for v in q_wxyz)
        thrust_n = float(thrust_n)
        if not (math.isfinite(w) and math.isfinite(x) and math.isfinite(y) and math.isfinite(z)
                and math.isfinite(thrust_n)):
            raise SetpointError(f"non-finite setpoint q={q_wxyz!r} thrust_n={thrust_n!r}")
        norm = math.sqrt(w * w + x * x + y * y + z * z)
        if norm < 0.5:
            raise SetpointError(f"degenerate quaternion q={q_wxyz!r}")
        q = (w / norm, x / norm, y / norm, z / norm)
        thrust_norm = self.profile.thrust_norm(thrust_n * self.thrust_scale, self.max_thrust_n)
        session = self.session
        msg = session.mav.set_attitude_target_encode(
            time_boot_ms=int(time_boot_ms) & 0xFFFFFFFF,
            target_system=session.vehicle.system_id,
            target_component=session.vehicle.component_id,
            type_mask=self.profile.attitude_type_mask,
            q=q, body_roll_rate=0.0, body_pitch_rate=0.0, body_yaw_rate=0.0,
            thrust=thrust_norm)
        session.send(msg)
        self.sent += 1
        self.last_q_wxyz = q
        self.last_thrust_n = thrust_n
        self.last_thrust_norm = thrust_norm
        self._last_time_ms = time_boot_ms
        return thrust_norm

    def resend(self, time_boot_ms: int | None = None) -> None:
        """Send the last setpoint again (keeps a stream alive, nudges a lockstep vehicle), stamped
        ``time_boot_ms`` (default: its own stamp). A lockstep vehicle advances on a setpoint with
        a new stamp and not on one with the stamp it has already run (docs/wire.md)."""
        self.send(self.last_q_wxyz, self.last_thrust_n,
                  self._last_time_ms if time_boot_ms is None else time_boot_ms)

    @property
    def last_time_ms(self) -> int:
        """The stamp of the last setpoint sent (0 before the first)."""
        return self._last_time_ms

    @property
    def applied_thrust_n(self) -> float:
        """The collective thrust (N, in the model's units: before :attr:`thrust_scale`) the vehicle
        was last told, after normalization and clipping."""
        return self.last_thrust_norm * self.max_thrust_n / self.thrust_scale
