"""Onboard state estimate from the IMU (500 Hz) and the motion-capture pose (200 Hz).

What a PX4 EKF fed with external vision gives the controllers, in the cheapest form that has its
properties: attitude from the integrated gyro, pulled towards the mocap attitude with a gyro-bias
estimate (a Mahony complementary filter), and velocity from the integrated accelerometer pulled
towards the mocap position (a second-order complementary filter). Velocity is therefore free of
the differentiation noise of mocap positions and unbiased by a constant accelerometer bias.
"""

from __future__ import annotations

import math

from sitl_vehicle.autopilot.quat import Quat, Vec3


class OnboardEstimator:
    """Attitude, gyro bias, position and velocity estimate.

    Attitude (body rates, with the correction e held between mocap samples):
        q_dot = 1/2 q (0, omega_gyro - b_hat + k_p e),   b_hat_dot = -k_i e,
        e = rotation vector of q_hat^-1 q_mocap (body), k_p = 2 zeta w_a, k_i = w_a^2, zeta = 0.7
    Translation (per NED axis; a_ned = R(q_hat) a_meas + g e_z):
        predict p += v dt + a dt^2/2, v += a dt;  at mocap: p += k_p' dt_m (p_m - p),
        v += k_v' dt_m (p_m - p),  k_p' = 2 zeta w_v, k_v' = w_v^2
    A constant accelerometer bias b shifts p by b / w_v^2 and leaves v unbiased.

    Parameters
    ----------
    pos_ned_m, q_wxyz : initial pose (the first mocap sample).
    dt_s : IMU interval, s.   mocap_dt_s : mocap interval, s.
    att_bandwidth_rad_s : w_a.   vel_bandwidth_rad_s : w_v.   gravity_m_s2 : g.
    """

    ZETA = 0.7

    def __init__(self, pos_ned_m: Vec3, q_wxyz: Quat, dt_s: float, mocap_dt_s: float,
                 att_bandwidth_rad_s: float, vel_bandwidth_rad_s: float, gravity_m_s2: float) -> None:
        self.dt_s = dt_s
        self.gravity_m_s2 = gravity_m_s2
        self._kp_att = 2.0 * self.ZETA * att_bandwidth_rad_s
        self._ki_att_dt = att_bandwidth_rad_s ** 2 * mocap_dt_s
        self._l_pos = 2.0 * self.ZETA * vel_bandwidth_rad_s * mocap_dt_s
        self._l_vel = vel_bandwidth_rad_s ** 2 * mocap_dt_s
        self.reset(pos_ned_m, q_wxyz)

    def reset(self, pos_ned_m: Vec3, q_wxyz: Quat) -> None:
        self.q_wxyz: Quat = tuple(float(v) for v in q_wxyz)
        self.pos_ned_m: Vec3 = tuple(float(v) for v in pos_ned_m)
        self.vel_ned_m_s: Vec3 = (0.0, 0.0, 0.0)
        self.gyro_bias_frd_rad_s: Vec3 = (0.0, 0.0, 0.0)
        self._corr = (0.0, 0.0, 0.0)
        self.rate_frd_rad_s: Vec3 = (0.0, 0.0, 0.0)
        """Bias-corrected gyro rate, FRD, rad/s (what the rate loop uses)."""

    def predict(self, gyro_frd_rad_s: Vec3, accel_frd_m_s2: Vec3) -> None:
        """Propagate one IMU interval with the gyro and the accelerometer's specific force."""
        bx, by, bz = self.gyro_bias_frd_rad_s
        ox, oy, oz = gyro_frd_rad_s[0] - bx, gyro_frd_rad_s[1] - by, gyro_frd_rad_s[2] - bz
        self.rate_frd_rad_s = (ox, oy, oz)
        cx, cy, cz = self._corr
        h = 0.5 * self.dt_s
        ox, oy, oz = (ox + cx) * h, (oy + cy) * h, (oz + cz) * h
        w, x, y, z = self.q_wxyz
        w, x, y, z = (w - x * ox - y * oy - z * oz, x + w * ox + y * oz - z * oy,
                      y + w * oy - x * oz + z * ox, z + w * oz + x * oy - y * ox)
        n = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
        w, x, y, z = w * n, x * n, y * n, z * n
        self.q_wxyz = (w, x, y, z)
        # specific force to NED acceleration
        ax, ay, az = accel_frd_m_s2
        tx = 2.0 * (y * az - z * ay)
        ty = 2.0 * (z * ax - x * az)
        tz = 2.0 * (x * ay - y * ax)
        an = ax + w * tx + y * tz - z * ty
        ae = ay + w * ty + z * tx - x * tz
        ad = az + w * tz + x * ty - y * tx + self.gravity_m_s2
        dt = self.dt_s
        vn, ve, vd = self.vel_ned_m_s
        pn, pe, pd = self.pos_ned_m
        hdt2 = 0.5 * dt * dt
        self.pos_ned_m = (pn + vn * dt + an * hdt2, pe + ve * dt + ae * hdt2, pd + vd * dt + ad * hdt2)
        self.vel_ned_m_s = (vn + an * dt, ve + ae * dt, vd + ad * dt)

    def correct(self, mocap_pos_ned_m: Vec3, mocap_q_wxyz: Quat) -> None:
        """Fuse one mocap pose (position NED m, attitude FRD->NED)."""
        w1, x1, y1, z1 = self.q_wxyz
        w2, x2, y2, z2 = mocap_q_wxyz
        # E = q_hat^-1 q_mocap, small: rotation vector ~ 2 E_vec (sign chosen so that E_w >= 0)
        ew = w1 * w2 + x1 * x2 + y1 * y2 + z1 * z2
        g = 2.0 if ew >= 0.0 else -2.0
        ex = g * (w1 * x2 - x1 * w2 - y1 * z2 + z1 * y2)
        ey = g * (w1 * y2 + x1 * z2 - y1 * w2 - z1 * x2)
        ez = g * (w1 * z2 - x1 * y2 + y1 * x2 - z1 * w2)
        k = self._kp_att
        self._corr = (k * ex, k * ey, k * ez)
        k = self._ki_att_dt
        bx, by, bz = self.gyro_bias_frd_rad_s
        self.gyro_bias_frd_rad_s = (bx - k * ex, by - k * ey, bz - k * ez)
        pn, pe, pd = self.pos_ned_m
        en, ee, ed = mocap_pos_ned_m[0] - pn, mocap_pos_ned_m[1] - pe, mocap_pos_ned_m[2] - pd
        lp, lv = self._l_pos, self._l_vel
        self.pos_ned_m = (pn + lp * en, pe + lp * ee, pd + lp * ed)
        vn, ve, vd = self.vel_ned_m_s
        self.vel_ned_m_s = (vn + lv * en, ve + lv * ee, vd + lv * ed)
