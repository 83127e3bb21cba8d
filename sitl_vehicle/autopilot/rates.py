"""Body-rate loop: rate setpoint -> torque setpoint, with the disturbance-torque estimate in feedback."""

from __future__ import annotations

from sitl_vehicle.autopilot.quat import Vec3


class RateController:
    """First-order rate loop with model inversion (no state).

        alpha_des = (omega_des - omega) / tau_rate          (per axis; tau_rate_z for yaw)
        tau       = J alpha_des + omega x (J omega) - tau_d_hat

    The gyroscopic term and the estimated disturbance torque tau_d_hat (paper section 3.A) are
    cancelled, so the closed rate loop is the first-order alpha = (omega_des - omega) / tau_rate
    up to the motor lag.

    Parameters
    ----------
    inertia_kg_m2 : principal (Jxx, Jyy, Jzz), FRD, kg m^2 (the vehicle's own parameter file).
    rate_xy_time_constant_s, rate_z_time_constant_s : tau_rate, s.
    """

    def __init__(self, inertia_kg_m2: Vec3, rate_xy_time_constant_s: float,
                 rate_z_time_constant_s: float) -> None:
        if not (rate_xy_time_constant_s > 0.0 and rate_z_time_constant_s > 0.0):
            raise ValueError("autopilot/rates.py: rate time constants must be positive, got "
                             f"{rate_xy_time_constant_s!r}, {rate_z_time_constant_s!r}")
        self._jx, self._jy, self._jz = (float(j) for j in inertia_kg_m2)
        self._kx = self._jx / rate_xy_time_constant_s
        self._ky = self._jy / rate_xy_time_constant_s
        self._kz = self._jz / rate_z_time_constant_s
        self._jzy, self._jxz, self._jyx = self._jz - self._jy, self._jx - self._jz, self._jy - self._jx

    def torque_setpoint(self, rate_frd_rad_s: Vec3, rate_des_frd_rad_s: Vec3,
                        tau_d_hat_frd_nm: Vec3 = (0.0, 0.0, 0.0)) -> Vec3:
        """Torque setpoint, FRD, N m (rates in rad/s from the gyro, estimate in N m)."""
        wx, wy, wz = rate_frd_rad_s
        dx, dy, dz = rate_des_frd_rad_s
        ex, ey, ez = tau_d_hat_frd_nm
        return (self._kx * (dx - wx) + self._jzy * wy * wz - ex,
                self._ky * (dy - wy) + self._jxz * wz * wx - ey,
                self._kz * (dz - wz) + self._jyx * wx * wy - ez)
