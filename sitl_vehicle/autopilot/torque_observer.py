"""Onboard disturbance-torque estimate from the gyro (paper section 3.A, eq. 9), 500 Hz.

    tau_d_hat = F( J d(omega)/dt + omega x (J omega) - tau_p )

omega is the measured (noisy, biased) gyro rate, d(omega)/dt its difference quotient over one
step, tau_p the propeller torque from the onboard motor model (autopilot/mixer.py MotorModel)
and F a low-pass filter. The paper low-passes the gyro before differentiating and then low-passes
the residual; both are linear, so here the same two first-order stages are applied to the whole
residual, which also passes tau_p through the gyro filter: a manoeuvre changes J omega_dot and
tau_p together and, filtered alike, they cancel instead of showing up as a false disturbance.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from sitl_vehicle.autopilot.quat import Vec3


class TorqueObserver:
    """Disturbance torque, FRD, N m, from gyro samples and the modelled propeller torque.

    Parameters
    ----------
    inertia_kg_m2 : principal (Jxx, Jyy, Jzz), kg m^2.
    dt_s : gyro sample interval, s (0.002 at 500 Hz).
    cutoff_hz : corner of each of the two first-order stages, Hz. Discretised as
        y += a (x - y), a = 1 - exp(-2 pi f_c dt) (exact for a step-held input).
    """

    def __init__(self, inertia_kg_m2: Sequence[float], dt_s: float, cutoff_hz: float) -> None:
        if not (dt_s > 0.0 and cutoff_hz > 0.0):
            raise ValueError(f"autopilot/torque_observer.py: need dt_s > 0 and cutoff_hz > 0, got {dt_s!r}, "
                             f"{cutoff_hz!r}")
        self._jx, self._jy, self._jz = (float(j) for j in inertia_kg_m2)
        self._jzy, self._jxz, self._jyx = self._jz - self._jy, self._jx - self._jz, self._jy - self._jx
        self._inv_dt = 1.0 / dt_s
        self._a = 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * dt_s)
        self._prev: Vec3 | None = None
        self._s1: Vec3 = (0.0, 0.0, 0.0)
        self.tau_d_hat_frd_nm: Vec3 = (0.0, 0.0, 0.0)
        """Latest estimate, FRD, N m."""

    def reset(self) -> None:
        """Forget the filter state (the next sample only primes the difference quotient)."""
        self._prev = None
        self._s1 = (0.0, 0.0, 0.0)
        self.tau_d_hat_frd_nm = (0.0, 0.0, 0.0)

    def update(self, gyro_frd_rad_s: Vec3, tau_p_frd_nm: Vec3) -> Vec3:
        """Add one gyro sample and the propeller torque acting over the step that ended with it.

        tau_p should be the mean propeller torque over that step (the difference quotient is the
        mean angular acceleration over the step); the gyroscopic term uses the mean rate.
        """
        wx, wy, wz = gyro_frd_rad_s
        prev = self._prev
        self._prev = gyro_frd_rad_s
        if prev is None:
            return self.tau_d_hat_frd_nm
        px, py, pz = prev
        jx, jy, jz = self._jx, self._jy, self._jz
        k = self._inv_dt
        tx, ty, tz = tau_p_frd_nm
        mx, my, mz = 0.5 * (wx + px), 0.5 * (wy + py), 0.5 * (wz + pz)
        rx = jx * (wx - px) * k + self._jzy * my * mz - tx
        ry = jy * (wy - py) * k + self._jxz * mz * mx - ty
        rz = jz * (wz - pz) * k + self._jyx * mx * my - tz
        a = self._a
        sx, sy, sz = self._s1
        sx += a * (rx - sx)
        sy += a * (ry - sy)
        sz += a * (rz - sz)
        self._s1 = (sx, sy, sz)
        ox, oy, oz = self.tau_d_hat_frd_nm
        self.tau_d_hat_frd_nm = tau = (ox + a * (sx - ox), oy + a * (sy - oy), oz + a * (sz - oz))
        return tau
