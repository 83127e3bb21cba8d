"""Tilt-prioritized attitude control (Mueller 2018): attitude target -> body-rate setpoint, 500 Hz.

Mueller, "Multicopter attitude control for recovery from large disturbances", arXiv:1802.09143.
The attitude error is split into the error of the thrust direction (the reduced attitude: where
body z points) and the rest (yaw). The thrust direction is driven back with the short time
constant tau_xy; the full error, which contains the yaw, with the longer tau_z >= tau_xy, so a
large yaw error never delays the recovery of the thrust direction.
"""

from __future__ import annotations

import math

from sitl_vehicle.autopilot.quat import Quat, Vec3


class AttitudeController:
    """Body-rate setpoint from the attitude error (no state: pure function of its inputs).

    Parameters
    ----------
    tilt_time_constant_s : tau_xy, s: first-order time constant of the thrust-direction error.
    yaw_time_constant_s : tau_z, s, >= tau_xy: time constant of the remaining (yaw) error.
    max_rate_xy_rad_s, max_rate_z_rad_s : limits of the rate setpoint (feed-forward included).
    """

    def __init__(self, tilt_time_constant_s: float, yaw_time_constant_s: float,
                 max_rate_xy_rad_s: float, max_rate_z_rad_s: float) -> None:
        if not 0.0 < tilt_time_constant_s <= yaw_time_constant_s:
            raise ValueError(
                "autopilot/attitude.py: need 0 < tilt_time_constant_s <= yaw_time_constant_s "
                f"(Mueller 2018: yaw never faster than tilt), got {tilt_time_constant_s!r}, "
                f"{yaw_time_constant_s!r}")
        self.tilt_time_constant_s = tilt_time_constant_s
        self.yaw_time_constant_s = yaw_time_constant_s
        self._k_xy = 1.0 / tilt_time_constant_s
        self._k_z = 1.0 / yaw_time_constant_s
        self._max_xy = max_rate_xy_rad_s
        self._max_z = max_rate_z_rad_s

    def rate_setpoint(self, q_wxyz: Quat, q_target_wxyz: Quat,
                      rate_ff_frd_rad_s: Vec3 | None = None) -> Vec3:
        """Body-rate setpoint omega_des, FRD, rad/s.

        With E = q_target^-1 q (body error rotation, R = R_target E), theta n its rotation vector
        (body coordinates), z_t = E^T e3 the target's body z axis seen from the current body,
        alpha = angle(e3, z_t) and k = e3 x z_t / |e3 x z_t| the reduced-attitude error:

            omega_des = -(1/tau_z) theta n + (1/tau_xy - 1/tau_z) alpha k + omega_ff

        For a pure tilt error this is -(1/tau_xy) theta n, for a pure yaw error -(1/tau_z) theta n.
        The x/y and z components are then clipped to the rate limits.
        """
        w1, x1, y1, z1 = q_target_wxyz
        w2, x2, y2, z2 = q_wxyz
        # E = conj(q_target) * q
        ew = w1 * w2 + x1 * x2 + y1 * y2 + z1 * z2
        ex = w1 * x2 - x1 * w2 - y1 * z2 + z1 * y2
        ey = w1 * y2 + x1 * z2 - y1 * w2 - z1 * x2
        ez = w1 * z2 - x1 * y2 + y1 * x2 - z1 * w2
        if ew < 0.0:                       # shortest rotation
            ew, ex, ey, ez = -ew, -ex, -ey, -ez
        s = math.sqrt(ex * ex + ey * ey + ez * ez)
        if s > 1e-9:
            g = -self._k_z * 2.0 * math.atan2(s, ew) / s
        else:
            g = -self._k_z * 2.0           # small-angle limit of the rotation vector, 2 q_vec
        rx, ry, rz = g * ex, g * ey, g * ez
        # target body z seen from the current body: third row of E
        zx = 2.0 * (ex * ez - ew * ey)
        zy = 2.0 * (ey * ez + ew * ex)
        zz = ew * ew - ex * ex - ey * ey + ez * ez
        # k alpha with k = e3 x z_t / |.| = (-zy, zx, 0) / sin(alpha)
        sin_a = math.sqrt(zx * zx + zy * zy)
        if sin_a > 1e-9:
            h = (self._k_xy - self._k_z) * math.atan2(sin_a, zz) / sin_a
            rx -= h * zy
            ry += h * zx
        elif zz < 0.0:
            # upside down, axis undefined: tilt about body x (any horizontal axis is optimal)
            rx += (self._k_xy - self._k_z) * math.pi
        if rate_ff_frd_rad_s is not None:
            rx += rate_ff_frd_rad_s[0]
            ry += rate_ff_frd_rad_s[1]
            rz += rate_ff_frd_rad_s[2]
        m = self._max_xy
        n = math.sqrt(rx * rx + ry * ry)
        if n > m:
            rx, ry = rx * m / n, ry * m / n
        m = self._max_z
        if rz > m:
            rz = m
        elif rz < -m:
            rz = -m
        return (rx, ry, rz)
