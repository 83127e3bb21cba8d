"""Every onboard-control constant in one frozen dataclass, derived from the vehicle parameters.

docs/autopilot.md gives the derivation of each field; the docstring of each field says its unit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

# Ratios that place the loops relative to the motor lag (docs/autopilot.md "Time constants").
RATE_TC_PER_MOTOR_TC = 2.0
"""Rate-loop time constant / motor time constant. The rate loop closed around a first-order
motor is J*omega_dot = tau/(tau_m s + 1), tau = J (omega_des - omega)/tau_r, i.e.
tau_r tau_m s^2 + tau_r s + 1 = 0, damping zeta = 0.5 sqrt(tau_r / tau_m): 2.0 gives 0.71."""
TILT_TC_PER_RATE_TC = 2.5
"""Thrust-direction time constant / rate-loop time constant: the outer loop is 2.5 times slower
than the inner one, so the cascade stays well damped (linear model: 20 deg step overshoot < 1 %)."""
YAW_TC_PER_TILT_TC = 4.0
"""Yaw time constant / thrust-direction time constant (>= 1 is required by Mueller 2018: yaw is
never controlled more aggressively than the thrust direction)."""
YAW_RATE_TC_PER_RATE_TC = 1.5
"""Yaw rate-loop time constant / roll-pitch rate-loop time constant: yaw torque comes from the
small rotor reaction torque, so the yaw rate loop is kept softer to leave the mixer headroom."""


@dataclass(frozen=True)
class OnboardGains:
    """Onboard-control constants (units in the names; derivations in docs/autopilot.md)."""

    # attitude (Mueller 2018 tilt-prioritized) and rate loop
    tilt_time_constant_s: float
    yaw_time_constant_s: float
    rate_xy_time_constant_s: float
    rate_z_time_constant_s: float
    max_rate_xy_rad_s: float = math.radians(220.0)   # PX4 MC_ROLLRATE_MAX / MC_PITCHRATE_MAX
    max_rate_z_rad_s: float = math.radians(200.0)    # PX4 MC_YAWRATE_MAX
    # onboard disturbance-torque observer (paper section 3.A): two first-order stages
    torque_obs_cutoff_hz: float = 10.0
    # onboard state estimate (attitude complementary filter, mocap/IMU velocity filter)
    att_est_bandwidth_rad_s: float = 2.0 * math.pi * 0.5
    vel_est_bandwidth_rad_s: float = 2.0 * math.pi * 2.0
    # position hold (AUTO.LOITER, AUTO.LAND): cascaded P position -> PI velocity
    pos_p_xy_1_s: float = 1.0
    pos_p_z_1_s: float = 1.5
    vel_p_xy_1_s: float = 4.0
    vel_p_z_1_s: float = 6.0
    vel_i_xy_1_s2: float = 0.4
    vel_i_z_1_s2: float = 2.0
    max_speed_xy_m_s: float = 1.0
    max_speed_z_m_s: float = 1.0
    land_speed_m_s: float = 0.5                      # PX4 MPC_LAND_SPEED (default 0.7; DESIGN: 0.5)
    max_tilt_rad: float = math.radians(25.0)
    min_thrust_norm: float = 0.08                    # PX4 MPC_THR_MIN is 0.12 of a heavier airframe
    land_spooldown_s: float = 0.5                    # thrust ramp to zero after ground contact in LAND

    @classmethod
    def from_motor_time_constant(cls, motor_time_constant_s: float) -> "OnboardGains":
        """Derive the attitude and rate time constants from the motor lag.

        Parameters
        ----------
        motor_time_constant_s : float
            First-order motor time constant tau_m, s.

        Returns
        -------
        OnboardGains
            tau_rate_xy = 2 tau_m, tau_tilt = 2.5 tau_rate_xy, tau_yaw = 4 tau_tilt,
            tau_rate_z = 1.5 tau_rate_xy; the remaining fields keep their documented defaults.
        """
        if not (motor_time_constant_s > 0.0 and math.isfinite(motor_time_constant_s)):
            raise ValueError(
                f"autopilot/gains.py: motor_time_constant_s must be positive, got {motor_time_constant_s!r}")
        rate_xy = RATE_TC_PER_MOTOR_TC * motor_time_constant_s
        tilt = TILT_TC_PER_RATE_TC * rate_xy
        return cls(
            tilt_time_constant_s=tilt,
            yaw_time_constant_s=YAW_TC_PER_TILT_TC * tilt,
            rate_xy_time_constant_s=rate_xy,
            rate_z_time_constant_s=YAW_RATE_TC_PER_RATE_TC * rate_xy,
        )
