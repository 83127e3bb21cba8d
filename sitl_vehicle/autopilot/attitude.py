"""Tilt-prioritized attitude control (Mueller 2018): attitude target -> body-rate setpoint, 500 Hz.

Mueller, "Multicopter attitude control for recovery from large disturbances", arXiv:1802.09143.
The attitude error is split into the error of the thrust direction (the reduced attitude: where
body z points) and what remains once that is corrected, a rotation about body z (the yaw error).
The thrust direction is driven back with the short time constant tau_xy by a rotation about a
body axis normal to z, the yaw with the longer tau_z >= tau_xy by a rotation about body z, which
leaves the thrust direction untouched: a yaw error never slows the recovery of the thrust
direction, and the tilt angle decays as exp(-t/tau_xy) whatever the yaw error.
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

        E = q_target^-1 q is the body error rotation (R = R_target E) and z_t = E^T e3 the
        target's body z axis seen from the current body. Thrust direction: alpha = angle(e3, z_t),
        k = e3 x z_t / |e3 x z_t| (normal to body z); rotating the body by alpha about k aligns
        the thrust directions. Yaw: psi, the angle about body z of the rotation that remains,
        q_yaw = q(k, alpha)^-1 E^-1 = (cos psi/2, 0, 0, sin psi/2). Then

            omega_des = (alpha / tau_xy) k + (psi / tau_z) e3 + omega_ff

        with the x/y part and the z part clipped separately to their rate limits (the x/y
        direction kept). Upside down (alpha = pi) the tilt axis is taken as body x.
        """
        w1, x1, y1, z1 = q_target_wxyz
        w2, x2, y2, z2 = q_wxyz
        # E = conj(q_target) * q
        ew = w1 * w2 + x1 * x2 + y1 * y2 + z1 * z2
        ex = w1 * x2 - x1 * w2 - y1 * z2 + z1 * y2
        ey = w1 * y2 + x1 * z2 - y1 * w2 - z1 * x2
        ez = w1 * z2 - x1 * y2 + y1 * x2 - z1 * w2
        # target body z seen from the current body: third row of R(E)
        zx = 2.0 * (ex * ez - ew * ey)
        zy = 2.0 * (ey * ez + ew * ex)
        zz = ew * ew - ex * ex - ey * ey + ez * ez
        sin_a = math.sqrt(zx * zx + zy * zy)
        if sin_a > 1e-9:
            kx, ky = -zy / sin_a, zx / sin_a
        else:
            kx, ky = 1.0, 0.0
        if zz > 1.0:
            zz = 1.0
        elif zz < -1.0:
            zz = -1.0
        alpha = math.atan2(sin_a, zz)
        # q(k, alpha)^-1 * conj(E): only its w and z are needed (the result is a pure z rotation)
        c = math.sqrt(0.5 * (1.0 + zz))
        s = math.sqrt(0.5 * (1.0 - zz))
        sx, sy = s * kx, s * ky
        yw = c * ew - sx * ex - sy * ey
        yz = -c * ez + sx * ey - sy * ex
        if yw < 0.0:
            yw, yz = -yw, -yz
        psi = 2.0 * math.atan2(yz, yw)
        g = self._k_xy * alpha
        rx, ry, rz = g * kx, g * ky, self._k_z * psi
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
