"""Before the flight: wait for the vehicle, ask for its streams, set the profile's parameters, and
fill in what the mission leaves to the vehicle (motor time constant, rotor drag).

``prepare(...) -> Preflight`` runs once per flight, after the connection is open and before the
state machine (``flight.FlightRunner``) streams its first setpoint. It raises ``NoLinkError``
when no HEARTBEAT comes in time and :class:`SetupRefused` when the vehicle refuses a command or
a parameter, or answers no command while it signs its own messages (it requires signing that we
do not do); everything it only warns about is in ``Preflight.warnings``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Callable

from pymavlink.dialects.v20 import all as mavlink2

from groundstation.app.mission import ROTOR_DRAG_MAX_1_S, Mission
from groundstation.link.profiles import AutopilotProfile, hover_thrust_warning, prepare_params
from groundstation.link.session import CommandError, ParamError, Session, result_name
from groundstation.link.telemetry import Telemetry
from groundstation.method.control import GRAVITY_M_S2

AIRFRAME_PARAMS = ("VEH_MOT_TAU_S", "VEH_MASS_KG", "VEH_THR_MAX_N")
"""Airframe constants a vehicle may publish as parameters (windback's SITL does; PX4 and ArduPilot do
not): the motor time constant fills in a mission that leaves it out, mass and thrust are checked."""
AIRFRAME_PARAMS_TIMEOUT_S = 0.5
"""Wall seconds to wait for the airframe parameters (a vehicle without them answers nothing)."""
AIRFRAME_MISMATCH = 0.05
"""A mission mass or maximum thrust more than 5 % from the vehicle's own figure is warned about."""
STREAM_ACK_POLL_S = 0.02
"""Wall seconds between polls while a stream request waits for its COMMAND_ACK."""
READY_POLL_S = 0.02
"""Wall seconds between polls while waiting for readiness."""
READY_SAY_EVERY_S = 5.0
"""While waiting for readiness, what is still missing is said this often (wall seconds)."""
READY_KICK_S = 0.25
"""While nothing needed has arrived, the idle setpoint is sent again this often (wall seconds):
the proof of life PX4 wants before OFFBOARD, and the step a lockstep vehicle waits for."""
PREARM_BIT = mavlink2.MAV_SYS_STATUS_PREARM_CHECK
"""SYS_STATUS sensor bit both PX4 and ArduPilot use for "pre-arm checks pass"."""


class SetupRefused(Exception):
    """The vehicle refused the set-up (a command or a parameter): the flight is aborted before take-off."""


class NotReadyError(Exception):
    """The vehicle did not become ready to fly in time (exit code 3, like no link): ``missing``
    names what never arrived."""

    def __init__(self, missing: list[str], timeout_s: float, last_text: str | None = None):
        msg = f"vehicle not ready after {timeout_s:g} s: no {'; no '.join(missing)}"
        if last_text:
            msg += f" (the vehicle last said: {last_text!r})"
        super().__init__(msg)
        self.missing = list(missing)
        self.timeout_s = timeout_s


SPOOL_TIME_MAX_S = 5.0
"""Largest spool-up time taken from the vehicle, s (ArduPilot's MOT_SPOOL_TIME range is 0..2)."""


@dataclass(frozen=True)
class Preflight:
    """What the set-up found: the mission with the vehicle's own values filled in, where the
    rotor-drag coefficient came from, the time from the arming ACK until the motors follow the
    commands (``spin_up_s``: the profile's arming delay plus the vehicle's spool-up time), and
    the warnings to show and report."""

    mission: Mission
    rotor_drag_source: str
    warnings: tuple[str, ...]
    spin_up_s: float = 0.0


def prepare(session: Session, telemetry: Telemetry, mission: Mission, profile: AutopilotProfile, url: str,
            timeout_s: float, say: Callable[[str], None], check: Callable[[], None] | None = None) -> Preflight:
    """Wait for the vehicle's HEARTBEAT (``timeout_s`` wall seconds, NoLinkError), refuse an
    armed vehicle, request the streams, set the profile's parameters, read the airframe
    parameters, and resolve the motor time constant and the rotor-drag coefficient.

    ``check`` is called while waiting (``--sitl``: raises if the child died). Raises
    SetupRefused when the vehicle refuses a command or a parameter.
    """
    try:
        warnings, airframe = _connect(session, telemetry, mission, profile, url, timeout_s, say, check)
    except (CommandError, ParamError) as exc:
        raise SetupRefused(str(exc)) from None
    if mission.vehicle.motor_time_constant_s is None and "VEH_MOT_TAU_S" in airframe:
        mission = replace(mission, vehicle=replace(mission.vehicle, motor_time_constant_s=airframe["VEH_MOT_TAU_S"]))
    mission, drag_source, drag_warning = rotor_drag(mission, profile, airframe)
    if drag_warning:
        warnings.append(drag_warning)
    elif mission.return_leg.mode == "map":
        say(f"map: the record is moved to the return's speed with rotor drag "
            f"{mission.vehicle.rotor_drag_1_s:.3g} 1/s ({drag_source})")
    spool_s = airframe.get(profile.spool_time_param, 0.0) if profile.spool_time_param else 0.0
    if not (math.isfinite(spool_s) and 0.0 <= spool_s <= SPOOL_TIME_MAX_S):
        warnings.append(f"{profile.spool_time_param} = {spool_s:g} s is outside 0..{SPOOL_TIME_MAX_S:g} s: not used")
        spool_s = 0.0
    return Preflight(mission, drag_source, tuple(warnings), profile.arming_delay_s + float(spool_s))


def _connect(session: Session, telemetry: Telemetry, mission: Mission, profile: AutopilotProfile, url: str,
             timeout_s: float, say, check) -> tuple[list[str], dict[str, float]]:
    warnings: list[str] = []
    hb = session.wait_heartbeat(timeout_s, url, check=check)
    say(f"vehicle {hb.system_id}/{hb.component_id} on {url}: {profile.mode_name(hb.custom_mode)}, "
        f"{'armed' if hb.armed else 'disarmed'}")
    if hb.autopilot != profile.mav_autopilot:
        warnings.append(f"HEARTBEAT autopilot {hb.autopilot} is not what the {profile.name} profile expects "
                        f"({profile.mav_autopilot})")
    if hb.armed:
        raise CommandError(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, None,
                           "the vehicle is already armed: windback only starts from a disarmed vehicle")
    requests = telemetry.request_streams()
    for pending in requests:
        while not pending.done:
            session.poll(STREAM_ACK_POLL_S)
    if requests and all(p.result is None for p in requests):
        signing = requires_signing(session, len(requests))
        if signing:
            raise SetupRefused(signing)
    warnings += stream_warnings(requests)
    for change in prepare_params(session, profile):
        say(f"parameter {change}")
    names = AIRFRAME_PARAMS + tuple(p for p in (profile.rotor_drag_param, profile.spool_time_param) if p)
    airframe = session.read_params(names, AIRFRAME_PARAMS_TIMEOUT_S)
    if profile.simulated_drag_params and not any(n in airframe for n in AIRFRAME_PARAMS):
        # not windback's SITL (which publishes its airframe): perhaps an autopilot simulating itself
        airframe.update(session.read_params(profile.simulated_drag_params, AIRFRAME_PARAMS_TIMEOUT_S))
    v = mission.vehicle
    for name, ours, what in (("VEH_MASS_KG", v.mass_kg, "vehicle.mass_kg"),
                             ("VEH_THR_MAX_N", v.max_thrust_n, "vehicle.max_thrust_n")):
        if name in airframe and abs(airframe[name] - ours) > AIRFRAME_MISMATCH * ours:
            warnings.append(f"the mission's {what} is {ours:g} but the vehicle reports {name} = {airframe[name]:g}")
    w = hover_thrust_warning(session, profile, v.mass_kg, v.max_thrust_n, GRAVITY_M_S2)
    if w:
        warnings.append(w)
    return warnings, airframe


def message_name(msg_id: int) -> str:
    """The MAVLink name of a message id (``HIGHRES_IMU``), or ``message N`` for an unknown one."""
    cls = mavlink2.mavlink_map.get(int(msg_id))
    return cls.msgname if cls is not None else f"message {int(msg_id)}"


def stream_warnings(requests) -> list[str]:
    """One warning per answer other than MAV_RESULT_ACCEPTED, naming every stream it came for:
    ``stream requests for HIGHRES_IMU, ATTITUDE_QUATERNION answered no COMMAND_ACK``."""
    by_result: dict[str, list[str]] = {}
    for p in requests:
        if not p.accepted:
            by_result.setdefault(result_name(p.result), []).append(message_name(p.params[0]))
    return [f"stream request{'s' if len(names) > 1 else ''} for {', '.join(names)} answered {result}"
            for result, names in by_result.items()]


def requires_signing(session: Session, unanswered: int) -> str | None:
    """Why the vehicle seems to want MAVLink 2 signing, or None: it answered none of our
    ``unanswered`` commands although its heartbeats arrive, we sign nothing, and its own
    messages are signed (PX4, ArduPilot and windback's SITL sign what they send once a key is
    set, and then ignore unsigned commands)."""
    conn = session.connection
    if conn.signing or conn.stats.signed_received == 0:
        return None
    return (f"the vehicle appears to require MAVLink 2 signing: its messages are signed and its heartbeats "
            f"arrive, but none of our {unanswered} stream requests was answered (no COMMAND_ACK) and we sign "
            "nothing; give the ground station the vehicle's key (--signing-key-file, or signing_key_file in the "
            "mission)")


def rotor_drag(mission: Mission, profile: AutopilotProfile, airframe: dict[str, float]):
    """The rotor momentum-drag coefficient the return's map lookup uses (1/s): the mission's
    ``vehicle.rotor_drag_1_s``, else the drag of an autopilot simulating its own physics (PX4 SIH:
    ``SIH_KDV / SIH_MASS``), else the autopilot's own parameter (PX4 ``EKF2_MCOEF``, ArduPilot
    ``EK3_DRAG_MCOEF``), else 0 (the record fed forward at the speed it was taken at).
    Returns ``(mission with it set, where it came from, a warning or None)``."""
    v = mission.vehicle
    if v.rotor_drag_1_s is not None:
        return mission, "mission vehicle.rotor_drag_1_s", None
    if profile.simulated_drag_params:
        kd_name, mass_name = profile.simulated_drag_params
        kd, mass = airframe.get(kd_name), airframe.get(mass_name)
        if kd is not None and mass is not None and math.isfinite(kd) and math.isfinite(mass) and kd >= 0.0 \
                and mass > 0.0 and kd / mass <= ROTOR_DRAG_MAX_1_S:
            return (replace(mission, vehicle=replace(v, rotor_drag_1_s=kd / mass)),
                    f"vehicle {kd_name} / {mass_name}, its simulated drag", None)
    name = profile.rotor_drag_param
    value = airframe.get(name) if name else None
    warning = None
    if value is None or not (math.isfinite(value) and 0.0 <= value <= ROTOR_DRAG_MAX_1_S):
        if mission.return_leg.mode == "map":
            what = f"no usable {name}" if name else "no rotor-drag parameter"
            warning = (f"the vehicle reports {what}: the map is fed forward as recorded, not moved to the "
                       "return's speed (set vehicle.rotor_drag_1_s in the mission)")
        value, source = 0.0, "none"
    else:
        source = f"vehicle {name}"
    return replace(mission, vehicle=replace(v, rotor_drag_1_s=float(value))), source, warning


def not_ready(telemetry: Telemetry) -> list[str]:
    """What the flight still needs before it may stream, enter offboard and arm (empty: ready).

    A local position (LOCAL_POSITION_NED: the autopilot's estimator has an origin and uses a
    position source) and, where the vehicle reports them (SYS_STATUS ``MAV_SYS_STATUS_PREARM_CHECK``,
    PX4 and ArduPilot do), passing pre-arm checks. Attitude and IMU, which every autopilot
    streams at once, are checked by the stream stage."""
    missing = []
    if telemetry.pos_ned_m is None:
        missing.append("LOCAL_POSITION_NED (the autopilot's estimator has no position yet)")
    if telemetry.sensor_failing(PREARM_BIT):
        missing.append("passing pre-arm checks (SYS_STATUS reports them failing)")
    return missing


def wait_ready(session: Session, telemetry: Telemetry, timeout_s: float, kick: Callable[[], None],
               say: Callable[[str], None]) -> float:
    """Poll until :func:`not_ready` is empty; returns the wall seconds waited.

    ``kick`` (resend the idle setpoint) runs every ``READY_KICK_S`` while something is missing;
    what is missing is said every ``READY_SAY_EVERY_S``, with the vehicle's latest STATUSTEXT
    (ArduPilot says why it cannot arm). Raises NotReadyError after ``timeout_s``."""
    clock = session.clock
    start = clock()
    next_kick = start + READY_KICK_S
    next_say = start + READY_SAY_EVERY_S
    while True:
        missing = not_ready(telemetry)
        if not missing:
            return clock() - start
        now = clock()
        last_text = telemetry.statustexts[-1][1] if telemetry.statustexts else None
        if now - start > timeout_s:
            raise NotReadyError(missing, timeout_s, last_text)
        if now >= next_say:
            say(f"waiting for the vehicle ({now - start:.0f} s of {timeout_s:g} s): no {'; no '.join(missing)}"
                + (f"; it says {last_text!r}" if last_text else ""))
            next_say = now + READY_SAY_EVERY_S
        if now >= next_kick:
            kick()
            next_kick = now + READY_KICK_S
        session.poll(READY_POLL_S)
