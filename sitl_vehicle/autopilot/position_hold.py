"""Onboard position/velocity control for AUTO.LOITER and AUTO.LAND: state estimate -> attitude target.

Cascade (like PX4's mc_pos_control):
    v_sp   = clip(K_p (p_sp - p))                       (position P; in LAND: v_sp,d = land speed)
    a_sp   = K_v (v_sp - v) + K_i integral(v_sp - v)    (velocity PI, integral clamped, frozen on ground)
    T_ned  = m (a_sp - g e_z)                           (thrust vector; tilt and magnitude limited)
    q_sp   = attitude with body -z along T_ned and the held yaw;  thrust_norm = |T| / T_max
Gains in autopilot/gains.py, derivation in docs/autopilot.md "Position hold".
"""

from __future__ import annotations

import math

from sitl_vehicle.autopilot.gains import OnboardGains
from sitl_vehicle.autopilot.quat import Quat, Vec3, quat_from_thrust_dir_yaw

INTEGRAL_LIMIT_M_S2 = 3.0
"""Clamp of each integral term, m/s^2 (about 0.3 g: a wind force the integrator may absorb)."""


class PositionHold:
    """Hold a position (LOITER) or descend at the land speed over a held horizontal position (LAND).

    Parameters
    ----------
    gains : OnboardGains (position P, velocity PI, limits).
    mass_kg, gravity_m_s2, max_thrust_total_n : vehicle constants.
    """

    def __init__(self, gains: OnboardGains, mass_kg: float, gravity_m_s2: float,
                 max_thrust_total_n: float) -> None:
        self.gains = gains
        self.mass_kg = mass_kg
        self.gravity_m_s2 = gravity_m_s2
        self.max_thrust_total_n = max_thrust_total_n
        self._tan_tilt = math.tan(gains.max_tilt_rad)
        self.target_ned_m: Vec3 = (0.0, 0.0, 0.0)
        self.yaw_rad = 0.0
        self.descend = False
        self._integral = [0.0, 0.0, 0.0]
        self._spool = 1.0

    def start(self, pos_ned_m: Vec3, yaw_rad: float, descend: bool) -> None:
        """Capture the hold position and heading (mode entry); descend=True for AUTO.LAND."""
        self.target_ned_m = tuple(float(v) for v in pos_ned_m)
        self.yaw_rad = float(yaw_rad)
        self.descend = descend
        self._integral = [0.0, 0.0, 0.0]
        self._spool = 1.0

    def update(self, dt_s: float, pos_ned_m: Vec3, vel_ned_m_s: Vec3, on_ground: bool) -> tuple[Quat, float]:
        """One control step; returns (attitude target q_wxyz, collective thrust normalized 0..1).

        ``on_ground`` (ground contact) freezes the integrators; in LAND it also ramps the thrust
        to zero over land_spooldown_s, so the land detector sees low thrust and disarms.
        """
        g = self.gains
        tn, te, td = self.target_ned_m
        pn, pe, pd = pos_ned_m
        vn, ve, vd = vel_ned_m_s
        # position P -> velocity setpoint
        sn, se = g.pos_p_xy_1_s * (tn - pn), g.pos_p_xy_1_s * (te - pe)
        h = math.hypot(sn, se)
        if h > g.max_speed_xy_m_s:
            sn, se = sn * g.max_speed_xy_m_s / h, se * g.max_speed_xy_m_s / h
        if self.descend:
            sd = g.land_speed_m_s
        else:
            sd = min(max(g.pos_p_z_1_s * (td - pd), -g.max_speed_z_m_s), g.max_speed_z_m_s)
        # velocity PI -> acceleration setpoint
        en, ee, ed = sn - vn, se - ve, sd - vd
        it = self._integral
        if not on_ground:
            lim = INTEGRAL_LIMIT_M_S2
            it[0] = min(max(it[0] + g.vel_i_xy_1_s2 * en * dt_s, -lim), lim)
            it[1] = min(max(it[1] + g.vel_i_xy_1_s2 * ee * dt_s, -lim), lim)
            it[2] = min(max(it[2] + g.vel_i_z_1_s2 * ed * dt_s, -lim), lim)
        an = g.vel_p_xy_1_s * en + it[0]
        ae = g.vel_p_xy_1_s * ee + it[1]
        ad = g.vel_p_z_1_s * ed + it[2]
        # thrust vector (NED): T = m (a - g e_z); keep the vertical part upward and the tilt limited
        m = self.mass_kg
        fz = m * (ad - self.gravity_m_s2)
        fz_max = -g.min_thrust_norm * self.max_thrust_total_n
        if fz > fz_max:
            fz = fz_max
        fn, fe = m * an, m * ae
        fh = math.hypot(fn, fe)
        fh_max = -fz * self._tan_tilt
        if fh > fh_max:
            fn, fe = fn * fh_max / fh, fe * fh_max / fh
            fh = fh_max
        thrust = math.sqrt(fh * fh + fz * fz)
        direction = (fn / thrust, fe / thrust, fz / thrust)
        thrust_norm = min(thrust / self.max_thrust_total_n, 1.0)
        if self.descend and on_ground:
            self._spool = max(self._spool - dt_s / g.land_spooldown_s, 0.0)
            thrust_norm *= self._spool
        return quat_from_thrust_dir_yaw(direction, self.yaw_rad), thrust_norm
