"""windback's physics as the simulator of a real firmware: wind, rigid body, rotors and sensors,
with the motors driven by the firmware's actuator outputs and no onboard autopilot of our own.

Pure math: no I/O, no clock, no threads. The bridges (``px4.py``, ``ardupilot.py``) call
``step(dt_s, motor_out, armed)`` once per exchange with the firmware and read the sensors.

Actuator outputs (docs/physics.md "Firmware actuator outputs"): a firmware sends each motor a
normalized output u in [0, 1] (PX4's HIL_ACTUATOR_CONTROLS; ArduPilot's PWM mapped from
1000..2000 us). As Gazebo's motor interface does for the Iris, u sets the rotor-speed reference

    w_ref = u * motor_cmd_speed_scale_rad_s + motor_armed_idle_speed_rad_s   (armed)
    w_ref = 0                                                                 (disarmed)

clipped to [0, w_max] (w_max: the speed of the motor's maximum thrust), and the thrust command
is k_eta w_ref^2, lagged by the motor time constant in the rigid-body model. Thrust grows with
the square of the output, which is what PX4's and ArduPilot's thrust-curve parameters
(THR_MDL_FAC, MOT_THST_EXPO) exist to linearize.

Sensors other than the IMU, as a firmware's simulator must provide them:

- magnetometer: the Earth's field at home, a constant NED vector from its declination,
  inclination and total intensity (``EarthField``), rotated into body FRD, in gauss, with white
  noise of ``mag_noise_density_gauss_rthz``;
- barometer: the International Standard Atmosphere (ISO 2533) pressure and temperature at the
  vehicle's altitude above mean sea level, with white noise of ``baro_noise_pa`` on the pressure.
  Both noises are needed, not decoration: PX4 rejects a sensor whose value repeats exactly;
- GNSS: the true position projected to latitude/longitude around home (``LocalProjection``, as
  PX4's local frame), and the true NED velocity;
- motion capture: the pose with the mocap noise of the parameter file (the paper's rig localised
  its vehicle this way; a firmware takes it as external vision).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sitl_vehicle.params import VehicleParams
from sitl_vehicle.physics.dynamics import Quadrotor, StepInfo
from sitl_vehicle.physics.rotation import rotate_ned_to_frd
from sitl_vehicle.physics.sensors import Imu, MocapPose, RotorVibration
from sitl_vehicle.physics.wind import World

Vec3 = tuple[float, float, float]

#: ISA sea-level pressure, Pa, temperature, K, and temperature lapse rate, K/m (ISO 2533:1975).
ISA_P0_PA = 101325.0
ISA_T0_K = 288.15
ISA_LAPSE_K_M = 0.0065
#: g0 M / (R L) for dry air, the ISA troposphere's pressure exponent (ISO 2533): 5.25588.
ISA_EXPONENT = 9.80665 * 0.0289644 / (8.31447 * ISA_LAPSE_K_M)
KELVIN_0C = 273.15


@dataclass(frozen=True)
class EarthField:
    """The Earth's magnetic field at home: declination (east of true north) and inclination
    (down from horizontal) in degrees, total intensity in gauss. The defaults are the World
    Magnetic Model 2025 at PX4 SITL's default home (Zurich, 47.398 N 8.546 E): D +3.3 deg,
    I +63.7 deg, F 48 100 nT (NOAA WMM2025 calculator)."""

    declination_deg: float = 3.3
    inclination_deg: float = 63.7
    intensity_gauss: float = 0.481

    @property
    def ned_gauss(self) -> Vec3:
        d = math.radians(self.declination_deg)
        i = math.radians(self.inclination_deg)
        h = self.intensity_gauss * math.cos(i)
        return (h * math.cos(d), h * math.sin(d), self.intensity_gauss * math.sin(i))


def isa_pressure_pa(alt_amsl_m: float) -> float:
    """ISA static pressure at an altitude above mean sea level, Pa (troposphere, below 11 km)."""
    return ISA_P0_PA * (1.0 - ISA_LAPSE_K_M * alt_amsl_m / ISA_T0_K) ** ISA_EXPONENT


def isa_altitude_m(pressure_pa: float) -> float:
    """The ISA altitude of a static pressure, m AMSL (the inverse of isa_pressure_pa)."""
    return ISA_T0_K / ISA_LAPSE_K_M * (1.0 - (pressure_pa / ISA_P0_PA) ** (1.0 / ISA_EXPONENT))


def isa_temperature_c(alt_amsl_m: float) -> float:
    """ISA temperature at an altitude above mean sea level, deg C."""
    return ISA_T0_K - ISA_LAPSE_K_M * alt_amsl_m - KELVIN_0C


class MotorMap:
    """Normalized motor outputs (0..1, PX4 order) to thrust commands, N (module docstring)."""

    def __init__(self, params: VehicleParams) -> None:
        self.max_speed_rad_s = params.max_rotor_speed_rad_s
        scale = params.motor_cmd_speed_scale_rad_s
        self.scale_rad_s = scale if scale > 0.0 else self.max_speed_rad_s
        self.idle_rad_s = params.motor_armed_idle_speed_rad_s
        self.k_eta = params.rotor_thrust_coeff_n_s2_rad2

    def thrust_n(self, motor_out: Sequence[float], armed: bool) -> tuple[float, float, float, float]:
        """Thrust command per motor, N. A non-finite output counts as 0."""
        if not armed:
            return (0.0, 0.0, 0.0, 0.0)
        wmax = self.max_speed_rad_s
        out = []
        for u in motor_out[:4]:
            u = float(u)
            u = 0.0 if not u > 0.0 else (1.0 if u > 1.0 else u)
            w = u * self.scale_rad_s + self.idle_rad_s
            w = wmax if w > wmax else w
            out.append(self.k_eta * w * w)
        while len(out) < 4:
            out.append(0.0)
        return (out[0], out[1], out[2], out[3])


@dataclass(frozen=True)
class TruthSample:
    """What the physics knows and a firmware does not: for evaluation and the oracle only."""

    t_s: float
    pos_ned_m: Vec3
    vel_ned_m_s: Vec3
    q_wxyz: tuple[float, float, float, float]
    rate_frd_rad_s: Vec3
    force_ned_n: Vec3          # the aerodynamic disturbance force (StepInfo.true_force_ned_n)
    torque_frd_nm: Vec3        # the aerodynamic disturbance torque
    on_ground: bool


class FirmwarePhysics:
    """Wind + rigid body + IMU for a firmware to fly (module docstring).

    Parameters
    ----------
    params : VehicleParams (e.g. the packaged ``airframes/iris.yaml``).
    world : World (its turbulence seeded by load_world).
    seed : seed of the IMU and vibration noise.
    spawn_ned_m, spawn_yaw_rad : start pose, on the ground.
    earth_field : the magnetic field at home.
    """

    def __init__(self, params: VehicleParams, world: World, seed: int = 0,
                 spawn_ned_m: Sequence[float] = (0.0, 0.0, 0.0), spawn_yaw_rad: float = 0.0,
                 earth_field: EarthField = EarthField()) -> None:
        self.params = params
        self.world = world
        self.dynamics = Quadrotor(params, world, pos_ned_m=tuple(float(v) for v in spawn_ned_m),
                                  yaw_rad=float(spawn_yaw_rad))
        self.motors = MotorMap(params)
        self._imu = Imu(params, int(seed))
        self._vibration = RotorVibration(params, int(seed)) if params.imu_vibration_enabled else None
        self._mocap = MocapPose(params, int(seed))
        self.earth_field_ned_gauss = earth_field.ned_gauss
        # the firmware-only sensors draw from a stream of their own: the IMU's stays as sitl's
        self._aux_rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([int(seed), 0xBA40])))
        self.t_s = 0.0
        self.steps = 0
        self.accel_frd_m_s2: Vec3 = (0.0, 0.0, -params.gravity_m_s2)
        self.gyro_frd_rad_s: Vec3 = (0.0, 0.0, 0.0)
        self.last_info: StepInfo = self.dynamics.last_info
        self.thrust_cmd_n: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)

    def step(self, dt_s: float, motor_out: Sequence[float], armed: bool) -> StepInfo:
        """Advance dt_s with the firmware's motor outputs (0..1, PX4 order); sample the IMU."""
        if not dt_s > 0.0:
            raise ValueError(f"dt_s must be > 0, got {dt_s!r}")
        t0 = self.t_s
        d = self.dynamics
        self.world.wind.advance(t0, dt_s)
        self.thrust_cmd_n = cmd = self.motors.thrust_n(motor_out, armed)
        info = d.step(t0, dt_s, cmd)
        self.steps += 1
        self.t_s = t = t0 + dt_s
        f = info.specific_force_frd_m_s2
        if self._vibration is not None:
            v = self._vibration.sample(dt_s, info.motor_thrust_mean_n)
            f = (f[0] + v[0], f[1] + v[1], f[2] + v[2])
        self.accel_frd_m_s2, self.gyro_frd_rad_s = self._imu.sample(t, dt_s, f, d.rate_frd_rad_s)
        self.last_info = info
        return info

    # ---- sensors ------------------------------------------------------------------------------
    def mag_frd_gauss(self, period_s: float = 0.0) -> Vec3:
        """The magnetometer, gauss, body FRD: one sample averaging ``period_s`` (its noise's
        standard deviation is density / sqrt(period); 0: the noiseless field)."""
        m = rotate_ned_to_frd(self.dynamics.q_wxyz, self.earth_field_ned_gauss)
        if period_s <= 0.0:
            return m
        n = self._aux_rng.standard_normal(3) * (self.params.mag_noise_density_gauss_rthz / math.sqrt(period_s))
        return (m[0] + float(n[0]), m[1] + float(n[1]), m[2] + float(n[2]))

    def mocap_pose(self) -> tuple[Vec3, tuple[float, float, float, float]]:
        """A motion-capture pose of the vehicle now (position NED m, attitude FRD->NED), with the
        noise of ``mocap_pos_noise_m`` and ``mocap_att_noise_deg``: the paper's rig's localisation."""
        d = self.dynamics
        return self._mocap.sample(self.t_s, d.pos_ned_m, d.q_wxyz)

    def baro(self, home_alt_amsl_m: float, noisy: bool = True) -> tuple[float, float, float]:
        """(absolute pressure hPa, pressure altitude m AMSL, temperature deg C) at the vehicle.
        The pressure carries the barometer's noise; the altitude is the ISA altitude of that
        pressure, as a barometer driver reports it."""
        alt = home_alt_amsl_m - self.dynamics.pos_ned_m[2]
        p_pa = isa_pressure_pa(alt)
        if noisy:
            p_pa += float(self._aux_rng.standard_normal()) * self.params.baro_noise_pa
        return p_pa / 100.0, isa_altitude_m(p_pa), isa_temperature_c(alt)

    def truth(self) -> TruthSample:
        d = self.dynamics
        info = self.last_info
        return TruthSample(
            t_s=self.t_s,
            pos_ned_m=tuple(float(v) for v in d.pos_ned_m),
            vel_ned_m_s=tuple(float(v) for v in d.vel_ned_m_s),
            q_wxyz=tuple(float(v) for v in d.q_wxyz),
            rate_frd_rad_s=tuple(float(v) for v in d.rate_frd_rad_s),
            force_ned_n=tuple(info.true_force_ned_n),
            torque_frd_nm=tuple(info.true_torque_frd_nm),
            on_ground=bool(info.on_ground),
        )
