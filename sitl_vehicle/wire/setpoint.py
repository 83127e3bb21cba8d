"""SET_ATTITUDE_TARGET -> a validated attitude setpoint (pure; PX4 offboard semantics).

type_mask bits (MAVLink ATTITUDE_TARGET_TYPEMASK): 1, 2, 4 ignore the body roll, pitch and
yaw rate; 64 ignore thrust; 128 ignore the attitude. An ignored field keeps its last valid
value, except that an ignored attitude with body rates given makes a rates-only setpoint
(q None: the rates are the rate setpoint, as in PX4). ``q`` is [w, x, y, z], body FRD -> NED; ``thrust`` is collective thrust as a fraction
0..1 of the vehicle's maximum total thrust (PX4 maps it to thrust_body [0, 0, -thrust] on a
multicopter, and so does windback). The MAVLink 2 extension ``thrust_body`` is not read
(PX4 multicopters ignore it too; pymavlink 2.4.50 cannot even send it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

IGNORE_ROLL_RATE = 1
IGNORE_PITCH_RATE = 2
IGNORE_YAW_RATE = 4
IGNORE_RATES = IGNORE_ROLL_RATE | IGNORE_PITCH_RATE | IGNORE_YAW_RATE
IGNORE_THRUST = 64
IGNORE_ATTITUDE = 128

#: Largest accepted deviation of |q| from 1 (float32 transport keeps |q| within ~1e-7 of 1;
#: ArduPilot uses the same 1e-3 bound). The accepted quaternion is renormalized.
QUAT_NORM_TOLERANCE = 1e-3

#: Largest accepted body-rate feed-forward per axis (rad/s): 2000 deg/s, a typical gyro range.
MAX_BODY_RATE_RAD_S = math.radians(2000.0)


class SetpointRejected(ValueError):
    """A SET_ATTITUDE_TARGET that cannot be flown; ``reason`` is the STATUSTEXT shown."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


@dataclass(frozen=True)
class AttitudeSetpoint:
    """What the simulator is given: attitude (unit quaternion FRD->NED), collective thrust
    (0..1 of max_thrust_total_n), optional body-rate feed-forward (rad/s, FRD)."""

    q_wxyz: tuple[float, float, float, float] | None
    thrust_norm: float
    body_rate_frd_rad_s: tuple[float, float, float] | None


def _finite(*vals: float) -> bool:
    return all(math.isfinite(v) for v in vals)


def parse_set_attitude_target(q: list[float] | tuple[float, ...], thrust: float, type_mask: int,
                              rates: tuple[float, float, float],
                              last: AttitudeSetpoint | None,
                              current_q_wxyz: tuple[float, float, float, float]) -> AttitudeSetpoint:
    """Validate one SET_ATTITUDE_TARGET and merge it with the last valid setpoint.

    Parameters
    ----------
    q, thrust, type_mask, rates : the message fields (rates = body roll, pitch, yaw rate).
    last : the last valid setpoint (its fields stand in for ignored ones), or None.
    current_q_wxyz : the vehicle attitude, standing in for an ignored attitude (without
        body rates) before any setpoint was received (no thrust yet stands in as 0).

    Raises
    ------
    SetpointRejected
        Non-finite fields, |q| not 1 within QUAT_NORM_TOLERANCE, thrust outside [0, 1],
        body rates beyond MAX_BODY_RATE_RAD_S.
    """
    rates_ignored = (type_mask & IGNORE_RATES) == IGNORE_RATES
    if type_mask & IGNORE_ATTITUDE:
        if not rates_ignored:
            q_new = None                      # rates-only setpoint
        elif last is not None and last.q_wxyz is not None:
            q_new = last.q_wxyz
        else:
            q_new = tuple(current_q_wxyz)
    else:
        if len(q) != 4 or not _finite(*q):
            raise SetpointRejected("setpoint rejected: attitude not finite")
        norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        if abs(norm - 1.0) > QUAT_NORM_TOLERANCE:
            raise SetpointRejected(f"setpoint rejected: |q| {norm:.4g} not 1")
        q_new = (q[0] / norm, q[1] / norm, q[2] / norm, q[3] / norm)
    if type_mask & IGNORE_THRUST:
        thrust_new = last.thrust_norm if last is not None else 0.0
    else:
        if not _finite(thrust):
            raise SetpointRejected("setpoint rejected: thrust not finite")
        if not 0.0 <= thrust <= 1.0:
            raise SetpointRejected(f"setpoint rejected: thrust {thrust:.3g} outside 0..1")
        thrust_new = float(thrust)
    if rates_ignored:
        rates_new = None
    else:
        r = [0.0 if type_mask & bit else float(v)
             for bit, v in ((IGNORE_ROLL_RATE, rates[0]), (IGNORE_PITCH_RATE, rates[1]), (IGNORE_YAW_RATE, rates[2]))]
        if not _finite(*r):
            raise SetpointRejected("setpoint rejected: body rate not finite")
        if max(abs(v) for v in r) > MAX_BODY_RATE_RAD_S:
            raise SetpointRejected("setpoint rejected: body rate beyond 2000 deg/s")
        rates_new = (r[0], r[1], r[2])
    return AttitudeSetpoint(q_new, thrust_new, rates_new)
