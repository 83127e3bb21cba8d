"""Quad-X mixer (PX4 motor order) with thrust-direction-first desaturation, and the onboard motor model.

Priority when the demand does not fit the motors' range [0, max_thrust_per_motor_n]:
roll/pitch torque first, collective thrust second, yaw torque last (PX4's multirotor mixer with
air mode off desaturates in the same order: yaw is reduced before anything else, then thrust
moves to keep roll and pitch). Roll and pitch are never scaled independently, so the direction
of the roll/pitch torque, and with it the direction the thrust vector is tilted towards, is kept.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from sitl_vehicle.autopilot.quat import Vec3

Thrusts4 = tuple[float, float, float, float]


class MixerError(ValueError):
    """The rotor geometry cannot be mixed by this mixer (names the file and the problem)."""


class Mixer:
    """Collective thrust and body torque -> four motor thrusts (N), PX4 quad-X order.

    Motor i at r_i = (x_i, y_i, z_i) (FRD, m), thrust T_i along body -z, spin s_i (+1 CCW seen
    from above) gives the torque r_i x (0, 0, -T_i) = (-y_i T_i, x_i T_i, 0) plus the reaction
    torque (0, 0, s_i k_m T_i) (a CCW rotor pushes the body clockwise seen from above, which is
    +yaw in FRD). So [T, tau_x, tau_y, tau_z] = B t with the 4x4 effectiveness matrix

        B = [[1, 1, 1, 1], [-y_i], [x_i], [s_i k_m]]

    and the mixer applies B^-1, column by column, with the desaturation above.

    Parameters
    ----------
    rotor_positions_frd_m : four (x, y, z), PX4 order (1 FR, 2 RL, 3 FL, 4 RR).
    rotor_spin_dirs : four of +1 (CCW seen from above) / -1 (CW).
    yaw_moment_coeff_m : k_m, reaction torque per newton of thrust, N m / N.
    max_thrust_per_motor_n : upper limit of each motor, N (lower limit 0).
    """

    def __init__(self, rotor_positions_frd_m: Sequence[Sequence[float]], rotor_spin_dirs: Sequence[float],
                 yaw_moment_coeff_m: float, max_thrust_per_motor_n: float) -> None:
        if len(rotor_positions_frd_m) != 4 or len(rotor_spin_dirs) != 4:
            raise MixerError("autopilot/mixer.py: a quadrotor mixer needs exactly 4 rotors")
        if not (yaw_moment_coeff_m > 0.0 and max_thrust_per_motor_n > 0.0):
            raise MixerError("autopilot/mixer.py: yaw_moment_coeff_m and max_thrust_per_motor_n must be "
                             f"positive, got {yaw_moment_coeff_m!r}, {max_thrust_per_motor_n!r}")
        b = np.array([[1.0] * 4,
                      [-float(r[1]) for r in rotor_positions_frd_m],
                      [float(r[0]) for r in rotor_positions_frd_m],
                      [float(s) * yaw_moment_coeff_m for s in rotor_spin_dirs]])
        if abs(np.linalg.det(b)) < 1e-12:
            raise MixerError("autopilot/mixer.py: rotor geometry gives a singular effectiveness matrix")
        m = np.linalg.inv(b)
        # Collective must spread equally and a uniform shift must produce no torque: that is what
        # lets the desaturation move the collective without disturbing the torques.
        if not np.allclose(m[:, 0], 0.25, atol=1e-9) or not np.allclose(b[1:] @ np.ones(4), 0.0, atol=1e-9):
            raise MixerError("autopilot/mixer.py: rotor geometry is not a symmetric quad X "
                             "(collective does not split equally)")
        self.max_thrust_per_motor_n = float(max_thrust_per_motor_n)
        self._b = tuple(tuple(float(v) for v in row) for row in b)
        self._b_torque = self._b[1] + self._b[2] + self._b[3]   # the torque rows, flat (hot path)
        # per-motor coefficients of tau_x, tau_y (roll/pitch) and tau_z (yaw)
        self._rp = tuple((float(m[i, 1]), float(m[i, 2])) for i in range(4))
        self._yaw = tuple(float(m[i, 3]) for i in range(4))
        self.last_rp_scale = 1.0
        """Fraction of the roll/pitch torque delivered by the last mix (1 = unsaturated)."""
        self.last_yaw_scale = 1.0
        """Fraction of the yaw torque delivered by the last mix (1 = unsaturated)."""

    @classmethod
    def from_params(cls, params) -> "Mixer":
        """Mixer for a VehicleParams (rotor geometry, k_m, per-motor limit max_thrust_per_motor_n)."""
        return cls(params.rotor_positions_frd_m, params.rotor_spin_dirs, params.yaw_moment_coeff_m,
                   params.max_thrust_per_motor_n)

    def mix(self, collective_n: float, torque_frd_nm: Vec3) -> Thrusts4:
        """Four motor thrusts, N, each in [0, max_thrust_per_motor_n], PX4 order.

        1. roll/pitch: u_i = T/4 + rp_i. If max(rp) - min(rp) exceeds the motor range, rp is
           scaled by range/spread (direction kept) and the collective moved so the motors span
           [0, max]; otherwise the collective alone is moved, the least needed, to fit.
        2. yaw: the largest s in [0, 1] with u_i + s y_i in range for every motor is applied.
        """
        tx, ty, tz = torque_frd_nm
        top = self.max_thrust_per_motor_n
        (a0, b0), (a1, b1), (a2, b2), (a3, b3) = self._rp
        r0 = a0 * tx + b0 * ty
        r1 = a1 * tx + b1 * ty
        r2 = a2 * tx + b2 * ty
        r3 = a3 * tx + b3 * ty
        # min() and max() of the four, as comparisons (the same element: the first of ties)
        lo = hi = r0
        if r1 < lo:
            lo = r1
        if r1 > hi:
            hi = r1
        if r2 < lo:
            lo = r2
        if r2 > hi:
            hi = r2
        if r3 < lo:
            lo = r3
        if r3 > hi:
            hi = r3
        c = 0.25 * collective_n
        if hi - lo > top:
            g = top / (hi - lo)
            self.last_rp_scale = g
            c = -lo * g
            r0, r1, r2, r3 = r0 * g, r1 * g, r2 * g, r3 * g
        else:
            self.last_rp_scale = 1.0
            if c + hi > top:
                c = top - hi
            elif c + lo < 0.0:
                c = -lo
        u0, u1, u2, u3 = c + r0, c + r1, c + r2, c + r3
        k0, k1, k2, k3 = self._yaw
        y0, y1, y2, y3 = k0 * tz, k1 * tz, k2 * tz, k3 * tz
        # largest s <= 1 with 0 <= u_i + s y_i <= top for every motor (u_i already in range)
        s = 1.0
        v = u0 + y0
        if v > top and y0 > 0.0:
            s = (top - u0) / y0
        elif v < 0.0 and y0 < 0.0:
            s = -u0 / y0
        v = u1 + s * y1
        if v > top and y1 > 0.0:
            s = (top - u1) / y1
        elif v < 0.0 and y1 < 0.0:
            s = -u1 / y1
        v = u2 + s * y2
        if v > top and y2 > 0.0:
            s = (top - u2) / y2
        elif v < 0.0 and y2 < 0.0:
            s = -u2 / y2
        v = u3 + s * y3
        if v > top and y3 > 0.0:
            s = (top - u3) / y3
        elif v < 0.0 and y3 < 0.0:
            s = -u3 / y3
        if s < 1.0:
            if s < 0.0:   # rounding at the limits
                s = 0.0
            self.last_yaw_scale = s
            return (min(max(u0 + s * y0, 0.0), top), min(max(u1 + s * y1, 0.0), top),
                    min(max(u2 + s * y2, 0.0), top), min(max(u3 + s * y3, 0.0), top))
        self.last_yaw_scale = 1.0
        return (u0 + y0, u1 + y1, u2 + y2, u3 + y3)

    def wrench(self, thrusts_n: Sequence[float]) -> tuple[float, float, float, float]:
        """(total thrust N, tau_x, tau_y, tau_z N m, FRD) produced by four motor thrusts: B t."""
        t0, t1, t2, t3 = thrusts_n
        return (t0 + t1 + t2 + t3,) + self.torque(t0, t1, t2, t3)

    def torque(self, t0: float, t1: float, t2: float, t3: float) -> Vec3:
        """(tau_x, tau_y, tau_z) N m, FRD, of four motor thrusts (N): the torque rows of ``wrench``."""
        x0, x1, x2, x3, y0, y1, y2, y3, z0, z1, z2, z3 = self._b_torque
        return (x0 * t0 + x1 * t1 + x2 * t2 + x3 * t3,
                y0 * t0 + y1 * t1 + y2 * t2 + y3 * t3,
                z0 * t0 + z1 * t1 + z2 * t2 + z3 * t3)


class MotorModel:
    """Onboard first-order model of the motors: what thrust they deliver, from what was commanded.

        T[k+1] = T_cmd + (T[k] - T_cmd) exp(-dt / tau_m)

    (the exact discretisation for a command held over the step). The torque observer uses the
    modelled thrusts, not the commands, so that the motor lag does not appear as a disturbance.
    """

    def __init__(self, motor_time_constant_s: float, dt_s: float) -> None:
        if not (motor_time_constant_s > 0.0 and dt_s > 0.0):
            raise ValueError("autopilot/mixer.py: MotorModel needs positive time constant and step, got "
                             f"{motor_time_constant_s!r}, {dt_s!r}")
        self._a = math.exp(-dt_s / motor_time_constant_s)
        self.thrust_n: Thrusts4 = (0.0, 0.0, 0.0, 0.0)

    def update(self, cmd_n: Sequence[float]) -> Thrusts4:
        """Advance one step with the command held over it; returns the modelled thrusts, N."""
        a = self._a
        c0, c1, c2, c3 = cmd_n
        t0, t1, t2, t3 = self.thrust_n
        self.thrust_n = (c0 + (t0 - c0) * a, c1 + (t1 - c1) * a, c2 + (t2 - c2) * a, c3 + (t3 - c3) * a)
        return self.thrust_n

    def reset(self, thrust_n: Sequence[float] = (0.0, 0.0, 0.0, 0.0)) -> None:
        self.thrust_n = tuple(float(t) for t in thrust_n)
