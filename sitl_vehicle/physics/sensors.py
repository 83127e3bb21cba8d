"""Simulated sensors: a 500 Hz IMU (accelerometer + gyro, FRD), the rotors' vibration at the IMU,
and a 200 Hz motion-capture pose.

Noise is seeded and drawn from pre-generated numpy blocks (refilled every NOISE_BLOCK_ROWS
samples), so a sample costs a few float operations. Models (docs/physics.md "Sensors"):

    accel = f + b_a + n_a,   gyro = omega + b_g + n_g
    n ~ N(0, N^2 / dt)                       white noise, N = noise density (per sqrt(Hz))
    b_{k+1} = phi b_k + sqrt(K^2 tau / 2 (1 - phi^2)) xi,  phi = exp(-dt/tau)
                                             first-order Gauss-Markov bias: a random walk of
                                             density K that stays bounded over the correlation time tau

Rotor vibration (``RotorVibration``, docs/physics.md "Vibration"), added to the specific force
before the IMU when the parameter file switches it on: per rotor i with speed w_i = sqrt(T_i / k_eta)
and phase phi_i (d phi_i/dt = -s_i w_i), a once-per-revolution in-plane acceleration
A1 (T_i / T_h) (cos phi_i, sin phi_i, 0) and a blade-pass axial one A2 (T_i / T_h) (0, 0, cos(n phi_i)),
both averaged exactly over the sample's integration period (the step), plus broadband white noise of
density Nb (sum T_i / 4 T_h) per axis.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from sitl_vehicle.params import VehicleParams
from sitl_vehicle.physics.noise import NormalRows

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


class Imu:
    """Accelerometer (specific force, FRD, m/s^2) and rate gyro (FRD, rad/s) with white noise
    and slowly wandering biases. Biases start at zero. Called once per 500 Hz step."""

    def __init__(self, params: VehicleParams, seed: int = 0) -> None:
        self.params = params
        self._noise = NormalRows([int(seed), 0x1A0], 12)
        self._rows = self._noise.rows     # next(self._rows): a draw without a Python frame
        self.accel_bias_frd_m_s2 = [0.0, 0.0, 0.0]
        self.gyro_bias_frd_rad_s = [0.0, 0.0, 0.0]
        self._dt = -1.0
        self._c = (0.0,) * 6

    def _coeffs(self, dt_s: float) -> tuple:
        p = self.params
        phi_a = math.exp(-dt_s / p.imu_accel_bias_correlation_time_s)
        phi_g = math.exp(-dt_s / p.imu_gyro_bias_correlation_time_s)
        k_a = p.imu_accel_bias_random_walk_m_s3_rthz
        k_g = p.imu_gyro_bias_random_walk_rad_s2_rthz
        return (
            p.imu_accel_noise_density_m_s2_rthz / math.sqrt(dt_s),
            p.imu_gyro_noise_density_rad_s_rthz / math.sqrt(dt_s),
            phi_a, math.sqrt(k_a * k_a * 0.5 * p.imu_accel_bias_correlation_time_s * (1.0 - phi_a * phi_a)),
            phi_g, math.sqrt(k_g * k_g * 0.5 * p.imu_gyro_bias_correlation_time_s * (1.0 - phi_g * phi_g)),
        )

    def sample(self, t_s: float, dt_s: float, specific_force_frd_m_s2: Sequence[float],
               rate_frd_rad_s: Sequence[float]) -> tuple[Vec3, Vec3]:
        """One IMU sample at t_s covering the last dt_s: (accel_frd_m_s2, gyro_frd_rad_s)."""
        if dt_s != self._dt:
            self._c = self._coeffs(dt_s)
            self._dt = dt_s
        sa, sg, pa, qa, pg, qg = self._c
        n0, n1, n2, n3, n4, n5, n6, n7, n8, n9, n10, n11 = next(self._rows)
        ba = self.accel_bias_frd_m_s2
        bg = self.gyro_bias_frd_rad_s
        ba[0] = a0 = pa * ba[0] + qa * n6
        ba[1] = a1 = pa * ba[1] + qa * n7
        ba[2] = a2 = pa * ba[2] + qa * n8
        bg[0] = g0 = pg * bg[0] + qg * n9
        bg[1] = g1 = pg * bg[1] + qg * n10
        bg[2] = g2 = pg * bg[2] + qg * n11
        f0, f1, f2 = specific_force_frd_m_s2
        w0, w1, w2 = rate_frd_rad_s
        return (
            (f0 + a0 + sa * n0, f1 + a1 + sa * n1, f2 + a2 + sa * n2),
            (w0 + g0 + sg * n3, w1 + g1 + sg * n4, w2 + g2 + sg * n5),
        )


TWO_PI = 2.0 * math.pi
PHASE_WRAP_RAD = 1000.0 * TWO_PI
"""Rotor phases are wrapped back into one turn past this many radians (cos and sin stay exact to ~1e-13)."""


class RotorVibration:
    """Rotor vibration at the IMU (body FRD, m/s^2) as the autopilot's accelerometer reports it:
    the mean over each sample's integration period, as PX4 publishes the delta velocity of its IMU
    integrator divided by the integration time (docs/physics.md "Vibration").

    Per rotor i (PX4 order), rotor speed w_i = sqrt(T_i / k_eta) from the step's mean thrust T_i,
    phase phi_i advancing at -s_i w_i (s_i = +1 counter-clockwise seen from above; angles in the body
    x-y plane from x towards y):

    - imbalance, once per revolution, in the rotor plane: a1_i (cos phi_i, sin phi_i, 0),
      a1_i = A1 T_i / T_h (amplitude grows with w^2, i.e. with thrust);
    - blade pass, ``prop_blade_count`` n times per revolution, axial: a2_i (0, 0, cos(n phi_i)),
      a2_i = A2 T_i / T_h;
    - broadband: white, Nb (sum T_i / (4 T_h)) per axis, discrete standard deviation density / sqrt(dt)
      (the IMU noise's convention).

    The harmonics are averaged exactly over the step (phase linear in time):
    mean cos(n phi) = (sin(n phi_1) - sin(n phi_0)) / (n dphi), mean sin(phi) = (cos phi_0 - cos phi_1) / dphi,
    so a harmonic of frequency f reaches the samples scaled by |sinc(f dt)| and aliased to
    |f - k / dt|. Initial phases are uniform, seeded; the broadband draws come from their own stream,
    so switching vibration on does not change the IMU's own noise.
    """

    def __init__(self, params: VehicleParams, seed: int = 0) -> None:
        t_h = params.hover_thrust_per_motor_n
        self._inv_k_eta = 1.0 / params.rotor_thrust_coeff_n_s2_rad2
        self._a1_per_n = params.imu_vib_imbalance_at_hover_m_s2 / t_h
        self._a2_per_n = params.imu_vib_blade_pass_at_hover_m_s2 / t_h
        self._nb_per_n = params.imu_vib_broadband_density_m_s2_rthz / (4.0 * t_h)
        self._blades = int(params.prop_blade_count)
        self._rate_sign = tuple(-float(s) for s in params.rotor_spin_dirs)
        rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([int(seed), 0x71B0])))
        self.phase_rad = [float(v) for v in rng.uniform(0.0, TWO_PI, 4)]
        self._cos = [math.cos(v) for v in self.phase_rad]
        self._sin = [math.sin(v) for v in self.phase_rad]
        self._sin_n = [math.sin(self._blades * v) for v in self.phase_rad]
        self._noise = NormalRows([int(seed), 0x71B1], 3)
        self._rows = self._noise.rows     # next(self._rows): a draw without a Python frame
        self._dt = -1.0

    def _coeffs(self, dt_s: float) -> None:
        """Per-rotor constants for steps of dt_s: phase step per sqrt(N) of thrust, and the two
        harmonics' mean-over-the-step gains per sqrt(N) (amplitude ~ T, divided by the phase step ~ sqrt(T))."""
        self._dt = dt_s
        self._inv_sqrt_dt = 1.0 / math.sqrt(dt_s)
        n = self._blades
        self._dphi_per_rt = tuple(s * math.sqrt(self._inv_k_eta) * dt_s for s in self._rate_sign)
        self._k1 = tuple(self._a1_per_n / c for c in self._dphi_per_rt)
        self._k2 = tuple(self._a2_per_n / (n * c) for c in self._dphi_per_rt)

    def sample(self, dt_s: float, motor_thrust_n: Sequence[float]) -> Vec3:
        """The vibration's mean over the step of length dt_s, given each motor's mean thrust (N)."""
        if dt_s != self._dt:
            self._coeffs(dt_s)
        ax = ay = az = 0.0
        total_n = 0.0
        n = self._blades
        two_blades = n == 2
        ph, cs, sn, snn = self.phase_rad, self._cos, self._sin, self._sin_n
        cdp, k1, k2 = self._dphi_per_rt, self._k1, self._k2
        cos, sin = math.cos, math.sin
        wrap, neg_wrap = PHASE_WRAP_RAD, -PHASE_WRAP_RAD
        for i in (0, 1, 2, 3):
            t = motor_thrust_n[i]
            if t <= 0.0:
                continue          # rotor stopped: no vibration, phase frozen
            total_n += t
            rt = t ** 0.5
            phi = ph[i] + cdp[i] * rt
            if phi > wrap or phi < neg_wrap:
                phi = math.fmod(phi, TWO_PI)
            c1 = cos(phi)
            s1 = sin(phi)
            sn1 = 2.0 * s1 * c1 if two_blades else sin(n * phi)
            a1 = k1[i] * rt
            ax += a1 * (s1 - sn[i])
            ay += a1 * (cs[i] - c1)
            az += k2[i] * rt * (sn1 - snn[i])
            ph[i] = phi
            cs[i] = c1
            sn[i] = s1
            snn[i] = sn1
        if total_n > 0.0:
            sb = self._nb_per_n * total_n * self._inv_sqrt_dt
            r0, r1, r2 = next(self._rows)
            ax += sb * r0
            ay += sb * r1
            az += sb * r2
        return (ax, ay, az)


class MocapPose:
    """Motion-capture pose: position NED with white noise (mocap_pos_noise_m per axis) and
    attitude perturbed by a small body-frame rotation (mocap_att_noise_deg per axis).
    Meant to be sampled at ``rate_hz`` (200 Hz, the paper's position rate); ``due(t_s)`` tells
    when the next sample is due."""

    def __init__(self, params: VehicleParams, seed: int = 0) -> None:
        self.params = params
        self.rate_hz = params.mocap_rate_hz
        self.period_s = 1.0 / params.mocap_rate_hz
        self._noise = NormalRows([int(seed), 0x30CA], 6)
        self._rows = self._noise.rows     # next(self._rows): a draw without a Python frame
        self._sp = params.mocap_pos_noise_m
        self._sa = math.radians(params.mocap_att_noise_deg)
        self._next_t_s = 0.0

    def due(self, t_s: float) -> bool:
        """True once per period: the caller samples when this returns True (1e-9 s tolerance)."""
        if t_s + 1e-9 >= self._next_t_s:
            self._next_t_s = max(self._next_t_s + self.period_s, t_s + 0.5 * self.period_s)
            return True
        return False

    def sample(self, t_s: float, pos_ned_m: Sequence[float], q_wxyz: Sequence[float]) -> tuple[Vec3, Quat]:
        """A noisy pose (pos_ned_m, q_wxyz) of the true pose at t_s."""
        n0, n1, n2, n3, n4, n5 = next(self._rows)
        sp, sa = self._sp, self._sa
        px, py, pz = pos_ned_m
        pos = (px + sp * n0, py + sp * n1, pz + sp * n2)
        ex, ey, ez = sa * n3, sa * n4, sa * n5
        ang = math.sqrt(ex * ex + ey * ey + ez * ez)
        if ang > 1e-12:
            half = 0.5 * ang
            s = math.sin(half) / ang
            dw, dx, dy, dz = math.cos(half), s * ex, s * ey, s * ez
        else:
            dw, dx, dy, dz = 1.0, 0.5 * ex, 0.5 * ey, 0.5 * ez
        qw, qx, qy, qz = q_wxyz
        w = qw * dw - qx * dx - qy * dy - qz * dz
        x = qw * dx + qx * dw + qy * dz - qz * dy
        y = qw * dy - qx * dz + qy * dw + qz * dx
        z = qw * dz + qx * dy - qy * dx + qz * dw
        inv = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
        return pos, (w * inv, x * inv, y * inv, z * inv)
