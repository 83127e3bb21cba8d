"""Onboard state estimate from the IMU (500 Hz) and the motion-capture pose (200 Hz).

What a PX4 EKF fed with external vision gives the controllers, in the cheapest form that has its
properties: attitude from the integrated gyro, pulled towards the mocap attitude with a gyro-bias
estimate (a Mahony complementary filter), and velocity from the integrated accelerometer pulled
towards the mocap position with an accelerometer-bias estimate (a third-order complementary
filter: position, velocity and the accelerometer bias in the body frame, as PX4's EKF2 carries
the accelerometer bias as a state). Velocity is therefore free of the differentiation noise of
mocap positions, and a constant accelerometer bias leaves no steady velocity or position error.
"""

from __future__ import annotations

import cmath
import math

from sitl_vehicle.autopilot.quat import Quat, Vec3


class OnboardEstimator:
    """Attitude, gyro bias, position, velocity and accelerometer bias estimate.

    Attitude (body rates, with the correction e held between mocap samples):
        q_dot = 1/2 q (0, omega_gyro - b_hat + k_p e),   b_hat_dot = -k_i e,
        e = rotation vector of q_hat^-1 q_mocap (body), k_p = 2 zeta w_a, k_i = w_a^2, zeta = 0.7
    Translation (per NED axis; a_ned = R(q_hat) (a_meas - b_a_hat) + g e_z, b_a_hat FRD):
        predict p += v dt + a dt^2/2, v += a dt;  at mocap, with r = p_m - p (NED):
        p += l_p r,  v += l_v r,  b_a_hat -= l_b R(q_hat)^T r
    The gains place the poles of the error over one mocap interval T, e+ = (I - L H) F e with
    F = [[1, T, -T^2/2], [0, 1, -T], [0, 0, 1]], at z_i = exp(s_i T) for the continuous poles
    s = -zeta w_v +- j w_v sqrt(1 - zeta^2) (velocity pair) and s = -w_b (bias, w_b << w_v):
        l_p = -(S1 + S2 + S3),  l_v = (S2 + 3/2 S3) / T,  l_b = -S3 / T^2,
    S1, S2, S3 the elementary symmetric functions of u_i = z_i - 1 (for w T << 1:
    l_p ~ (2 zeta w_v + w_b) T, l_v ~ (w_v^2 + 2 zeta w_v w_b) T, l_b ~ w_b w_v^2 T).
    With the bias state (integral action on r) a constant accelerometer bias is learnt and
    leaves no steady error in p or v; without it v would be off by 2 zeta b / w_v.

    Parameters
    ----------
    pos_ned_m, q_wxyz : initial pose (the first mocap sample).
    dt_s : IMU interval, s.   mocap_dt_s : mocap interval T, s.
    att_bandwidth_rad_s : w_a.   vel_bandwidth_rad_s : w_v.   gravity_m_s2 : g.
    accel_bias_bandwidth_rad_s : w_b, rad/s; default ``ACCEL_BIAS_POLE_RATIO * w_v``.
    """

    ZETA = 0.7
    ACCEL_BIAS_POLE_RATIO = 0.125
    """w_b / w_v: the bias pole three octaves below the velocity pair (docs/autopilot.md)."""

    def __init__(self, pos_ned_m: Vec3, q_wxyz: Quat, dt_s: float, mocap_dt_s: float,
                 att_bandwidth_rad_s: float, vel_bandwidth_rad_s: float, gravity_m_s2: float,
                 accel_bias_bandwidth_rad_s: float | None = None) -> None:
        self.dt_s = dt_s
        self._half_dt = 0.5 * dt_s
        self._half_dt2 = 0.5 * dt_s * dt_s
        self.gravity_m_s2 = gravity_m_s2
        self._kp_att = 2.0 * self.ZETA * att_bandwidth_rad_s
        self._ki_att_dt = att_bandwidth_rad_s ** 2 * mocap_dt_s
        if accel_bias_bandwidth_rad_s is None:
            accel_bias_bandwidth_rad_s = self.ACCEL_BIAS_POLE_RATIO * vel_bandwidth_rad_s
        self.accel_bias_bandwidth_rad_s = accel_bias_bandwidth_rad_s
        self.translation_gains = translation_gains(vel_bandwidth_rad_s, self.ZETA,
                                                   accel_bias_bandwidth_rad_s, mocap_dt_s)
        """(l_p, l_v 1/s, l_b 1/s^2) applied at each mocap sample."""
        self._l_pos, self._l_vel, self._l_bias = self.translation_gains
        self.reset(pos_ned_m, q_wxyz)

    def reset(self, pos_ned_m: Vec3, q_wxyz: Quat) -> None:
        self.q_wxyz: Quat = tuple(float(v) for v in q_wxyz)
        self.pos_ned_m: Vec3 = tuple(float(v) for v in pos_ned_m)
        self.vel_ned_m_s: Vec3 = (0.0, 0.0, 0.0)
        self.gyro_bias_frd_rad_s: Vec3 = (0.0, 0.0, 0.0)
        self.accel_bias_frd_m_s2: Vec3 = (0.0, 0.0, 0.0)
        """Accelerometer bias estimate, FRD, m/s^2 (subtracted from the specific force)."""
        self._corr = (0.0, 0.0, 0.0)
        self.rate_frd_rad_s: Vec3 = (0.0, 0.0, 0.0)
        """Bias-corrected gyro rate, FRD, rad/s (what the rate loop uses)."""

    def predict(self, gyro_frd_rad_s: Vec3, accel_frd_m_s2: Vec3) -> None:
        """Propagate one IMU interval with the gyro and the accelerometer's specific force."""
        bx, by, bz = self.gyro_bias_frd_rad_s
        gx, gy, gz = gyro_frd_rad_s
        ox, oy, oz = gx - bx, gy - by, gz - bz
        self.rate_frd_rad_s = (ox, oy, oz)
        cx, cy, cz = self._corr
        h = self._half_dt
        ox, oy, oz = (ox + cx) * h, (oy + cy) * h, (oz + cz) * h
        w, x, y, z = self.q_wxyz
        w, x, y, z = (w - x * ox - y * oy - z * oz, x + w * ox + y * oz - z * oy,
                      y + w * oy - x * oz + z * ox, z + w * oz + x * oy - y * ox)
        n = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
        w, x, y, z = w * n, x * n, y * n, z * n
        self.q_wxyz = (w, x, y, z)
        # bias-corrected specific force to NED acceleration
        bx, by, bz = self.accel_bias_frd_m_s2
        fx, fy, fz = accel_frd_m_s2
        ax, ay, az = fx - bx, fy - by, fz - bz
        tx = 2.0 * (y * az - z * ay)
        ty = 2.0 * (z * ax - x * az)
        tz = 2.0 * (x * ay - y * ax)
        an = ax + w * tx + y * tz - z * ty
        ae = ay + w * ty + z * tx - x * tz
        ad = az + w * tz + x * ty - y * tx + self.gravity_m_s2
        dt = self.dt_s
        vn, ve, vd = self.vel_ned_m_s
        pn, pe, pd = self.pos_ned_m
        hdt2 = self._half_dt2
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
        # accelerometer bias, body frame: residual rotated NED -> FRD by q_hat^-1
        tx = 2.0 * (z1 * ee - y1 * ed)
        ty = 2.0 * (x1 * ed - z1 * en)
        tz = 2.0 * (y1 * en - x1 * ee)
        rx = en + w1 * tx - y1 * tz + z1 * ty
        ry = ee + w1 * ty - z1 * tx + x1 * tz
        rz = ed + w1 * tz - x1 * ty + y1 * tx
        k = self._l_bias
        bx, by, bz = self.accel_bias_frd_m_s2
        self.accel_bias_frd_m_s2 = (bx - k * rx, by - k * ry, bz - k * rz)


def translation_gains(vel_bandwidth_rad_s: float, zeta: float, accel_bias_bandwidth_rad_s: float,
                      mocap_dt_s: float) -> tuple[float, float, float]:
    """Mocap-sample gains (l_p, l_v 1/s, l_b 1/s^2) of the position/velocity/bias filter.

    Places the poles of the error over one mocap interval T (prediction with the accelerometer,
    then correction with the mocap position) at exp(s T) for s = -zeta w_v +- j w_v sqrt(1 - zeta^2)
    and s = -w_b. The characteristic polynomial of (I - L H) F in u = z - 1 is
    u^3 + (l_p + l_v T + l_b T^2/2) u^2 + (l_v T + 3/2 l_b T^2) u + l_b T^2; matching it to
    prod(u - u_i) = u^3 - S1 u^2 + S2 u - S3 gives the gains below.
    """
    t = mocap_dt_s
    if not (vel_bandwidth_rad_s > 0.0 and accel_bias_bandwidth_rad_s > 0.0 and 0.0 < zeta < 1.0
            and t > 0.0):
        raise ValueError(f"estimator.translation_gains: need w_v > 0, w_b > 0, 0 < zeta < 1, "
                         f"T > 0, got w_v={vel_bandwidth_rad_s}, w_b={accel_bias_bandwidth_rad_s}, "
                         f"zeta={zeta}, T={mocap_dt_s}")
    pair = cmath.exp(complex(-zeta, math.sqrt(1.0 - zeta * zeta)) * vel_bandwidth_rad_s * t) - 1.0
    u_b = math.exp(-accel_bias_bandwidth_rad_s * t) - 1.0
    pair_sum = 2.0 * pair.real
    pair_prod = pair.real * pair.real + pair.imag * pair.imag
    s1 = pair_sum + u_b
    s2 = pair_prod + u_b * pair_sum
    s3 = pair_prod * u_b
    return -(s1 + s2 + s3), (s2 + 1.5 * s3) / t, -s3 / (t * t)
