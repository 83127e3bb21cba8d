"""Quadrotor rigid-body dynamics in wind: four first-order motors, rotor aerodynamics per rotor,
parasitic body drag and a ground plane. Pure math: state in, state out, no I/O, no clock.

Frames: world NED (z down, gravity +g along z), body FRD, q = [w, x, y, z] rotating FRD->NED.
The equations and every constant's source are in docs/physics.md. Summary, per rotor i at
r_i (FRD) with thrust T_i along -z body and rotor speed W_i = sqrt(T_i / k_eta):

    v_i   = R^T (v - w(p + R r_i)) + omega x r_i          air velocity relative to rotor i, FRD
    F_i   = -W_i (k_d v_ix, k_d v_iy, k_z v_iz)            rotor drag (in plane) + axial inflow
    F_b   = -1/2 rho Cd |v_c| (A_x v_cx, A_y v_cy, A_z v_cz),  v_c = R^T (v - w(p))
    m a   = m g e_z + R (sum F_i + F_b - sum T_i e_z)
    J dw  = sum r_i x (F_i - T_i e_z) + e_z k_m sum s_i T_i - omega x J omega
    T_i'  = (T_cmd,i - T_i) / tau_m,   0 <= T_cmd,i <= max_thrust_total_n / 4

Integration per step of dt (2 ms at 500 Hz): forces from the state at the start of the step
(zero-order hold); position and velocity exact for that constant acceleration; body rate
explicit Euler; attitude by the exact exponential map of the mean body rate over the step,
then renormalized; motors by the exact solution of the first-order lag. Steps longer than
MAX_SUBSTEP_S are split into equal substeps, and the step reports their means.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

from sitl_vehicle.params import VehicleParams
from sitl_vehicle.physics.wind import World

MAX_SUBSTEP_S = 0.0025   # the 2 ms vehicle step is integrated in one piece (docs/physics.md "Integration")


@dataclass(slots=True)
class StepInfo:
    """What happened during one step (evaluated on the state at the start of the step).

    specific_force_frd_m_s2: what an ideal accelerometer reads, R^T (a - g), body FRD, m/s^2
        (on the ground at rest: -g along body z, [0, 0, -9.81] when level).
    true_force_ned_n: total force minus gravity minus the motors' nominal thrust
        (sum of motor_thrust_mean_n along -z body), world NED, N: the aerodynamic force, exactly
        what the paper's eq. (7) estimates with perfect thrust knowledge. Excludes the ground
        reaction.
    true_torque_frd_nm: all non-motor torques on the body (aerodynamic), body FRD, N m.
    on_ground: the vehicle touches the ground plane (NED z = 0) at the end of the step.
    motor_thrust_mean_n: each motor's thrust averaged over the step (exact for the first-order
        lag), N, PX4 order: the thrust the forces and torques of this step used.
    """

    specific_force_frd_m_s2: tuple[float, float, float]
    true_force_ned_n: tuple[float, float, float]
    true_torque_frd_nm: tuple[float, float, float]
    on_ground: bool
    motor_thrust_mean_n: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)


class _PointWind:
    """``velocities_flat`` for a wind field without it: its batch call ``velocities_ned_m_s``,
    else one ``velocity_ned_m_s`` per point."""

    def __init__(self, field) -> None:
        self._batch = getattr(field, "velocities_ned_m_s", None)
        self._one = field.velocity_ned_m_s

    def velocities_flat(self, t_s: float, flat: Sequence[float]) -> list[float]:
        pts = [tuple(flat[i:i + 3]) for i in range(0, len(flat), 3)]
        batch = self._batch
        vs = batch(t_s, pts) if batch is not None else [self._one(t_s, p_) for p_ in pts]
        return [c for v in vs for c in (v[0], v[1], v[2])]


class Quadrotor:
    """The simulated vehicle's rigid body. Mutable state, advanced by ``step``.

    State attributes (lists of float, SI): pos_ned_m (3), vel_ned_m_s (3), q_wxyz (4, FRD->NED),
    rate_frd_rad_s (3), motor_thrust_n (4, PX4 order). ``on_ground`` tells whether the vehicle
    rests on the ground plane NED z = 0 (which it never passes).

    ``step`` samples the world's wind at the four rotor hubs and the centre; it does not advance
    the wind's turbulence state: that is the caller's ``world.wind.advance(t_s, dt_s)``, once
    per step (the Simulator does it before the dynamics).
    """

    def __init__(self, params: VehicleParams, world: World,
                 pos_ned_m: Sequence[float] = (0.0, 0.0, 0.0), yaw_rad: float = 0.0) -> None:
        self.params = params
        self.world = world
        self.pos_ned_m = [float(pos_ned_m[0]), float(pos_ned_m[1]), min(float(pos_ned_m[2]), 0.0)]
        self.vel_ned_m_s = [0.0, 0.0, 0.0]
        self.q_wxyz = [math.cos(0.5 * yaw_rad), 0.0, 0.0, math.sin(0.5 * yaw_rad)]
        self.rate_frd_rad_s = [0.0, 0.0, 0.0]
        self.motor_thrust_n = [0.0, 0.0, 0.0, 0.0]
        self.on_ground = self.pos_ned_m[2] >= 0.0
        self.last_info = StepInfo((0.0, 0.0, -params.gravity_m_s2), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), self.on_ground)

        # Constants for the hot path (plain floats).
        p = params
        self._m = p.mass_kg
        self._g = p.gravity_m_s2
        self._jx, self._jy, self._jz = p.inertia_kg_m2
        self._tmax = p.max_thrust_per_motor_n
        self._km = p.yaw_moment_coeff_m
        self._spin = tuple(float(s) for s in p.rotor_spin_dirs)
        self._rotors = tuple(tuple(r) for r in p.rotor_positions_frd_m)
        self._inv_k_eta = 1.0 / p.rotor_thrust_coeff_n_s2_rad2
        # -k_d and -k_z, as the force expressions negate them. (Fewer than 30 instance attributes
        # keep CPython 3.11's fast attribute access: the hot path reads about 20 of them.)
        self._neg_kd = -p.rotor_drag_coeff_kg_rad
        self._neg_kz = -p.rotor_inflow_coeff_kg_rad
        half_rho_cd = 0.5 * world.air_density_kg_m3 * p.body_drag_coeff
        self._cda = tuple(half_rho_cd * a for a in p.body_area_frd_m2)
        self._tau_m = p.motor_time_constant_s
        self._alpha_dt = -1.0
        self._alpha = 0.0
        self._beta = 1.0
        self._hdt2 = 0.0
        wind = world.wind
        # The wind at the five points as one flat list (WindSum.velocities_flat), or through
        # _PointWind for a field that has only velocities_ned_m_s / velocity_ned_m_s.
        self._wind = wind if hasattr(wind, "velocities_flat") else _PointWind(wind)

    # ------------------------------------------------------------------------------------------
    def step(self, t_s: float, dt_s: float, motor_cmd_n: Sequence[float]) -> StepInfo:
        """Advance the state from t_s by dt_s (s) with the motor thrust commands (N, PX4 order 1..4).

        Commands are clipped to [0, max_thrust_total_n / 4]; a non-finite command counts as 0.
        Returns the StepInfo of the step.
        """
        if not dt_s > 0.0:
            raise ValueError(f"dt_s must be > 0, got {dt_s!r}")
        tmax = self._tmax
        try:
            c1, c2, c3, c4 = motor_cmd_n
        except (TypeError, ValueError):
            raise ValueError(f"motor_cmd_n must be 4 thrusts in N, got {motor_cmd_n!r}") from None
        # Clip to [0, tmax]; "not c > 0" also maps NaN to 0.
        c1 = 0.0 if not c1 > 0.0 else (tmax if c1 > tmax else c1)
        c2 = 0.0 if not c2 > 0.0 else (tmax if c2 > tmax else c2)
        c3 = 0.0 if not c3 > 0.0 else (tmax if c3 > tmax else c3)
        c4 = 0.0 if not c4 > 0.0 else (tmax if c4 > tmax else c4)
        if dt_s <= MAX_SUBSTEP_S:
            info = self._substep(t_s, dt_s, c1, c2, c3, c4)
        else:
            info = self._substeps(t_s, dt_s, c1, c2, c3, c4)
        self.last_info = info
        return info

    def _substeps(self, t_s: float, dt_s: float, c1: float, c2: float, c3: float, c4: float) -> StepInfo:
        """Several substeps: the step's figures are their means (an IMU integrates over its
        whole sample period, so a touchdown in the first substep stays in the sample)."""
        n = int(math.ceil(dt_s / MAX_SUBSTEP_S - 1e-9))
        h = dt_s / n
        infos = [self._substep(t_s + k * h, h, c1, c2, c3, c4) for k in range(n)]
        return infos[-1] if n == 1 else StepInfo(
            tuple(sum(i.specific_force_frd_m_s2[j] for i in infos) / n for j in range(3)),
            tuple(sum(i.true_force_ned_n[j] for i in infos) / n for j in range(3)),
            tuple(sum(i.true_torque_frd_nm[j] for i in infos) / n for j in range(3)),
            infos[-1].on_ground,
            tuple(sum(i.motor_thrust_mean_n[j] for i in infos) / n for j in range(4)))

    def _substep(self, t_s: float, dt: float, c1: float, c2: float, c3: float, c4: float) -> StepInfo:
        pos = self.pos_ned_m
        vel = self.vel_ned_m_s
        q = self.q_wxyz
        om = self.rate_frd_rad_s
        thr = self.motor_thrust_n
        px, py, pz = pos
        vx, vy, vz = vel
        qw, qx, qy, qz = q
        wx, wy, wz = om

        # R_ned_frd from q.
        xx, yy, zz = qx * qx, qy * qy, qz * qz
        xy, xz, yz = qx * qy, qx * qz, qy * qz
        sx, sy, sz = qw * qx, qw * qy, qw * qz
        r00 = 1.0 - 2.0 * (yy + zz); r01 = 2.0 * (xy - sz); r02 = 2.0 * (xz + sy)
        r10 = 2.0 * (xy + sz); r11 = 1.0 - 2.0 * (xx + zz); r12 = 2.0 * (yz - sx)
        r20 = 2.0 * (xz - sy); r21 = 2.0 * (yz + sx); r22 = 1.0 - 2.0 * (xx + yy)

        (ax1, ay1, az1), (ax2, ay2, az2), (ax3, ay3, az3), (ax4, ay4, az4) = self._rotors
        # Wind at the four rotor hubs and the centre (flat: x, y, z of each point in turn).
        pts = (
            px + r00 * ax1 + r01 * ay1 + r02 * az1, py + r10 * ax1 + r11 * ay1 + r12 * az1, pz + r20 * ax1 + r21 * ay1 + r22 * az1,
            px + r00 * ax2 + r01 * ay2 + r02 * az2, py + r10 * ax2 + r11 * ay2 + r12 * az2, pz + r20 * ax2 + r21 * ay2 + r22 * az2,
            px + r00 * ax3 + r01 * ay3 + r02 * az3, py + r10 * ax3 + r11 * ay3 + r12 * az3, pz + r20 * ax3 + r21 * ay3 + r22 * az3,
            px + r00 * ax4 + r01 * ay4 + r02 * az4, py + r10 * ax4 + r11 * ay4 + r12 * az4, pz + r20 * ax4 + r21 * ay4 + r22 * az4,
            px, py, pz,
        )
        (w1x, w1y, w1z, w2x, w2y, w2z, w3x, w3y, w3z, w4x, w4y, w4z,
         w5x, w5y, w5z) = self._wind.velocities_flat(t_s, pts)

        neg_kd, neg_kz, inv_k_eta = self._neg_kd, self._neg_kz, self._inv_k_eta
        # Motors: exact first-order lag; forces use the exact mean thrust over the step.
        if dt != self._alpha_dt:
            self._alpha = 1.0 - math.exp(-dt / self._tau_m)
            self._beta = self._alpha * self._tau_m / dt
            self._hdt2 = 0.5 * dt * dt
            self._alpha_dt = dt
        a = self._alpha
        b = self._beta
        e1, e2, e3, e4 = thr
        # T_end = T + a (C - T) and the mean C + b (T - C), with T - C = -(C - T) exactly (the
        # rounding is symmetric; at C = T the zero's sign is lost in C +- b * 0 as C >= 0):
        # one difference per motor, C + b (T - C) = C - b (C - T).
        d1, d2, d3, d4 = c1 - e1, c2 - e2, c3 - e3, c4 - e4
        thr[0] = e1 + a * d1
        thr[1] = e2 + a * d2
        thr[2] = e3 + a * d3
        thr[3] = e4 + a * d4
        t1 = c1 - b * d1
        t2 = c2 - b * d2
        t3 = c3 - b * d3
        t4 = c4 - b * d4
        sqrt = math.sqrt
        # Rotor speeds from thrust, W = sqrt(T / k_eta).
        o1 = sqrt(t1 * inv_k_eta) if t1 > 0.0 else 0.0
        o2 = sqrt(t2 * inv_k_eta) if t2 > 0.0 else 0.0
        o3 = sqrt(t3 * inv_k_eta) if t3 > 0.0 else 0.0
        o4 = sqrt(t4 * inv_k_eta) if t4 > 0.0 else 0.0
        # Air velocity relative to each rotor in FRD: R^T (v - w_i) + omega x r_i; then
        # F_i = -W_i (k_d b_x, k_d b_y, k_z b_z).
        dx_, dy_, dz_ = vx - w1x, vy - w1y, vz - w1z
        k = neg_kd * o1
        f1x = k * (r00 * dx_ + r10 * dy_ + r20 * dz_ + wy * az1 - wz * ay1)
        f1y = k * (r01 * dx_ + r11 * dy_ + r21 * dz_ + wz * ax1 - wx * az1)
        f1z = neg_kz * o1 * (r02 * dx_ + r12 * dy_ + r22 * dz_ + wx * ay1 - wy * ax1)
        dx_, dy_, dz_ = vx - w2x, vy - w2y, vz - w2z
        k = neg_kd * o2
        f2x = k * (r00 * dx_ + r10 * dy_ + r20 * dz_ + wy * az2 - wz * ay2)
        f2y = k * (r01 * dx_ + r11 * dy_ + r21 * dz_ + wz * ax2 - wx * az2)
        f2z = neg_kz * o2 * (r02 * dx_ + r12 * dy_ + r22 * dz_ + wx * ay2 - wy * ax2)
        dx_, dy_, dz_ = vx - w3x, vy - w3y, vz - w3z
        k = neg_kd * o3
        f3x = k * (r00 * dx_ + r10 * dy_ + r20 * dz_ + wy * az3 - wz * ay3)
        f3y = k * (r01 * dx_ + r11 * dy_ + r21 * dz_ + wz * ax3 - wx * az3)
        f3z = neg_kz * o3 * (r02 * dx_ + r12 * dy_ + r22 * dz_ + wx * ay3 - wy * ax3)
        dx_, dy_, dz_ = vx - w4x, vy - w4y, vz - w4z
        k = neg_kd * o4
        f4x = k * (r00 * dx_ + r10 * dy_ + r20 * dz_ + wy * az4 - wz * ay4)
        f4y = k * (r01 * dx_ + r11 * dy_ + r21 * dz_ + wz * ax4 - wx * az4)
        f4z = neg_kz * o4 * (r02 * dx_ + r12 * dy_ + r22 * dz_ + wx * ay4 - wy * ax4)
        fx = f1x + f2x + f3x + f4x
        fy = f1y + f2y + f3y + f4y
        fz = f1z + f2z + f3z + f4z
        # Aerodynamic torque sum r_i x F_i.
        tx = (ay1 * f1z - az1 * f1y) + (ay2 * f2z - az2 * f2y) + (ay3 * f3z - az3 * f3y) + (ay4 * f4z - az4 * f4y)
        ty = (az1 * f1x - ax1 * f1z) + (az2 * f2x - ax2 * f2z) + (az3 * f3x - ax3 * f3z) + (az4 * f4x - ax4 * f4z)
        tz = (ax1 * f1y - ay1 * f1x) + (ax2 * f2y - ay2 * f2x) + (ax3 * f3y - ay3 * f3x) + (ax4 * f4y - ay4 * f4x)
        # Motor thrust torques r_i x (-T_i e_z) = (-y_i T_i, x_i T_i, 0) and reaction k_m s_i T_i.
        t_sum = t1 + t2 + t3 + t4
        mx = -(ay1 * t1 + ay2 * t2 + ay3 * t3 + ay4 * t4)
        my = ax1 * t1 + ax2 * t2 + ax3 * t3 + ax4 * t4
        s1, s2, s3, s4 = self._spin
        mz = s1 * t1 + s2 * t2 + s3 * t3 + s4 * t4
        # Parasitic body drag with the wind at the centre.
        ax, ay, az = vx - w5x, vy - w5y, vz - w5z
        bx = r00 * ax + r10 * ay + r20 * az
        by = r01 * ax + r11 * ay + r21 * az
        bz = r02 * ax + r12 * ay + r22 * az
        vmag = sqrt(bx * bx + by * by + bz * bz)
        cx, cy, cz = self._cda
        fx -= cx * vmag * bx
        fy -= cy * vmag * by
        fz -= cz * vmag * bz

        # Translational: m a = m g e_z + R (F_aero - T e_z).
        m = self._m
        g = self._g
        fzt = fz - t_sum
        # R (fx, fy, .) shares its first two terms with the aerodynamic force below: the same
        # partial sums (evaluated left to right), computed once.
        hx = r00 * fx + r01 * fy
        hy = r10 * fx + r11 * fy
        hz = r20 * fx + r21 * fy
        fnx = hx + r02 * fzt
        fny = hy + r12 * fzt
        fnz = hz + r22 * fzt
        acx, acy, acz = fnx / m, fny / m, fnz / m + g
        # Aerodynamic force in NED (what eq. 7 estimates).
        dnx = hx + r02 * fz
        dny = hy + r12 * fz
        dnz = hz + r22 * fz

        # Rotational: J dw = tau - omega x J omega.
        jx, jy, jz = self._jx, self._jy, self._jz
        ux = mx + tx - (wy * jz * wz - wz * jy * wy)
        uy = my + ty - (wz * jx * wx - wx * jz * wz)
        uz = self._km * mz + tz - (wx * jy * wy - wy * jx * wx)
        nwx = wx + dt * ux / jx
        nwy = wy + dt * uy / jy
        nwz = wz + dt * uz / jz

        # Attitude: q (x) exp(mean rate * dt / 2 ...), exact for the mean rate.
        ex, ey, ez = 0.5 * (wx + nwx) * dt, 0.5 * (wy + nwy) * dt, 0.5 * (wz + nwz) * dt
        ang2 = ex * ex + ey * ey + ez * ez
        if ang2 > 1e-18:
            ang = math.sqrt(ang2)
            half = 0.5 * ang
            c = math.cos(half)
            s = math.sin(half) / ang
        else:
            c = 1.0 - ang2 / 8.0
            s = 0.5 - ang2 / 48.0
        dw, dx, dy, dz = c, s * ex, s * ey, s * ez
        nqw = qw * dw - qx * dx - qy * dy - qz * dz
        nqx = qw * dx + qx * dw + qy * dz - qz * dy
        nqy = qw * dy - qx * dz + qy * dw + qz * dx
        nqz = qw * dz + qx * dy - qy * dx + qz * dw
        inv = 1.0 / math.sqrt(nqw * nqw + nqx * nqx + nqy * nqy + nqz * nqz)

        # Position/velocity: exact for the constant acceleration over the step.
        hdt2 = self._hdt2
        npz = pz + vz * dt + acz * hdt2

        if npz >= 0.0:
            # Ground contact: the legs stop all motion; the vehicle settles level, keeping its yaw.
            on_ground = True
            yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
            pos[2] = 0.0
            vel[0] = vel[1] = vel[2] = 0.0
            om[0] = om[1] = om[2] = 0.0
            q[0] = math.cos(0.5 * yaw); q[1] = 0.0; q[2] = 0.0; q[3] = math.sin(0.5 * yaw)
            # The contact stops the vehicle within the step: the mean acceleration is -v / dt (0 at
            # rest), and the accelerometer reads R^T (a - g e_z) (attitude at the step start), the
            # touchdown's deceleration included: an IMU's delta velocity carries the impact, and an
            # estimator that integrates it ends the step at rest as the vehicle does.
            if vx != 0.0 or vy != 0.0 or vz != 0.0:
                bx, by, bz = -vx / dt, -vy / dt, -vz / dt - g
                sf = (r00 * bx + r10 * by + r20 * bz, r01 * bx + r11 * by + r21 * bz,
                      r02 * bx + r12 * by + r22 * bz)
            else:
                sf = (-g * r20, -g * r21, -g * r22)
        else:
            on_ground = False
            pos[0] = px + vx * dt + acx * hdt2
            pos[1] = py + vy * dt + acy * hdt2
            pos[2] = npz
            vel[0] = vx + acx * dt
            vel[1] = vy + acy * dt
            vel[2] = vz + acz * dt
            om[0], om[1], om[2] = nwx, nwy, nwz
            q[0], q[1], q[2], q[3] = nqw * inv, nqx * inv, nqy * inv, nqz * inv
            # Specific force R^T (a - g e_z) = (F_aero - T e_z) / m in FRD.
            sf = (fx / m, fy / m, fzt / m)
        self.on_ground = on_ground
        return StepInfo(sf, (dnx, dny, dnz), (tx, ty, tz), on_ground, (t1, t2, t3, t4))
