"""The simulated vehicle as one object: physics + wind + sensors + onboard autopilot, 500 Hz steps.

Used by the wire (sitl_vehicle/wire/) and by tests; no I/O, no clock, no threads. Simulated time
advances only in ``step()``. Deterministic for a given world seed and ``seed``.

One step (DT_S = 2 ms):
    wind advance -> rigid-body dynamics (with the motor commands of the previous step)
    -> rotor vibration (if the parameters switch it on) -> IMU sample (500 Hz) -> mocap sample (200 Hz, every 2.5 steps)
    -> onboard estimate -> land detector -> commander (failsafe)
    -> attitude loop -> rate loop (with the disturbance-torque estimate) -> mixer
    -> motor commands for the next step.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from sitl_vehicle.autopilot.attitude import AttitudeController
from sitl_vehicle.autopilot.commander import (
    COM_OF_LOSS_T_MAX_S,
    MAIN_AUTO,
    MAIN_OFFBOARD,
    SUB_AUTO_LAND,
    Commander,
    CommandOutcome,
)
from sitl_vehicle.autopilot.estimator import OnboardEstimator
from sitl_vehicle.autopilot.gains import OnboardGains
from sitl_vehicle.autopilot.land_detector import LandDetector
from sitl_vehicle.autopilot.mixer import Mixer, MotorModel
from sitl_vehicle.autopilot.position_hold import PositionHold
from sitl_vehicle.autopilot.quat import quat_normalize, yaw_from_quat
from sitl_vehicle.autopilot.rates import RateController
from sitl_vehicle.autopilot.torque_observer import TorqueObserver
from sitl_vehicle.params import VehicleParams
from sitl_vehicle.physics.dynamics import Quadrotor
from sitl_vehicle.physics.sensors import Imu, MocapPose, RotorVibration
from sitl_vehicle.physics.wind import World

__all__ = ["Simulator", "VehicleSnapshot", "CommandOutcome", "PARAM_DESCRIPTIONS", "BATTERY_VOLTAGE_V",
           "rotor_drag_at_hover_1_s"]

Vec3 = tuple[float, float, float]
_ZERO3 = (0.0, 0.0, 0.0)
_ZERO4 = (0.0, 0.0, 0.0, 0.0)

BATTERY_VOLTAGE_V = 7.9
"""Reported battery voltage, V: a 2S LiPo at rest near full (3.95 V/cell). There is no battery
model; thrust limits do not depend on it."""
QUAT_NORM_TOLERANCE = 0.1
"""A setpoint quaternion whose norm is further than this from 1 is rejected (else normalized)."""
MAX_FEEDFORWARD_RATE_RAD_S = 20.0
"""Body-rate feed-forward beyond this magnitude, rad/s, is rejected as out of range."""

# Parameter names (PX4 style, <= 16 characters), unit and meaning; COM_OF_LOSS_T is writable,
# the others are read-only (EKF2_MCOEF is PX4's name; the vehicle serves its own true value).
PARAM_DESCRIPTIONS: dict[str, str] = {
    "COM_OF_LOSS_T": "s, offboard loss timeout (writable, 0 < value <= 60)",
    "MPC_THR_HOVER": "0..1, hover thrust normalized of the maximum total thrust (m g / T_max)",
    "MPC_LAND_SPEED": "m/s, descent speed in AUTO.LAND and the failsafe",
    "VEH_MASS_KG": "kg, vehicle mass",
    "VEH_ARM_M": "m, arm length, centre to rotor axis",
    "VEH_PROP_D_M": "m, propeller diameter",
    "VEH_THR_MAX_N": "N, maximum total thrust (sum of the four motors)",
    "VEH_IXX_KGM2": "kg m^2, principal inertia about body x (FRD)",
    "VEH_IYY_KGM2": "kg m^2, principal inertia about body y (FRD)",
    "VEH_IZZ_KGM2": "kg m^2, principal inertia about body z (FRD)",
    "VEH_MOT_TAU_S": "s, first-order motor time constant",
    "VEH_KM_M": "N m/N, rotor reaction (yaw) torque per newton of thrust",
    "VEH_GRAVITY": "m/s^2, gravity the vehicle assumes",
    "EKF2_MCOEF": "1/s, rotor (propeller momentum) drag per unit mass and in-plane air speed, "
                  "the physics' rotor drag linearised at hover (docs/physics.md)",
}


@dataclass(frozen=True)
class VehicleSnapshot:
    """Everything the wire streams, at one instant. NED/FRD, SI units.

    Estimated (what PX4 would report): pos_ned_m and vel_ned_m_s (the onboard mocap+IMU filter,
    as PX4's vehicle_local_position is the EKF2 output and never the raw vision sample), q_wxyz
    (onboard attitude estimate), rate_frd_rad_s (bias-corrected gyro).
    Raw IMU: accel_frd_m_s2, gyro_frd_rad_s at imu_t_s. Targets being tracked (OFFBOARD: the
    last valid setpoint; AUTO: the position hold's): att_target_*; att_target_rate_frd_rad_s is
    the body-rate setpoint of the attitude loop (as PX4's ATTITUDE_TARGET). motor_thrust_norm:
    the commanded motor thrusts / per-motor max. Truth (evaluation only): true_* fields.
    """

    t_s: float
    pos_ned_m: Vec3
    vel_ned_m_s: Vec3
    q_wxyz: tuple[float, float, float, float]
    rate_frd_rad_s: Vec3
    accel_frd_m_s2: Vec3
    gyro_frd_rad_s: Vec3
    imu_t_s: float
    att_target_q_wxyz: tuple[float, float, float, float]
    att_target_thrust_norm: float
    att_target_rate_frd_rad_s: Vec3
    motor_thrust_norm: tuple[float, float, float, float]
    tau_d_est_frd_nm: Vec3
    true_fd_ned_n: Vec3
    armed: bool
    main_mode: int
    sub_mode: int
    custom_mode: int
    landed: bool
    in_air: bool
    failsafe: bool
    battery_voltage_v: float
    # extensions
    landed_state: int                 # MAV_LANDED_STATE: 1 on ground, 2 in air, 4 landing
    setpoint_age_s: float             # time since the last valid offboard setpoint (inf if none)
    true_pos_ned_m: Vec3
    true_vel_ned_m_s: Vec3
    true_q_wxyz: tuple[float, float, float, float]
    true_rate_frd_rad_s: Vec3
    true_torque_frd_nm: Vec3
    on_ground: bool                   # physics ground contact


def rotor_drag_at_hover_1_s(params: VehicleParams) -> float:
    """The vehicle's rotor drag linearised at hover, 1/s (what PX4 calls EKF2_MCOEF).

    In-plane drag of rotor i is -k_d * omega_i * v_inplane (docs/physics.md "Rotor drag"); at
    hover every rotor turns at omega_h = sqrt(T_h / k_eta), T_h = m g / 4, so the four rotors
    decelerate the vehicle by mu * v_inplane with mu = 4 k_d omega_h / m.
    """
    omega_hover_rad_s = math.sqrt(params.hover_thrust_per_motor_n / params.rotor_thrust_coeff_n_s2_rad2)
    return 4.0 * params.rotor_drag_coeff_kg_rad * omega_hover_rad_s / params.mass_kg


MAV_LANDED_STATE_ON_GROUND = 1
MAV_LANDED_STATE_IN_AIR = 2
MAV_LANDED_STATE_LANDING = 4


class Simulator:
    """The simulated PX4-like quadrotor (see module docstring for one step).

    Parameters
    ----------
    params : VehicleParams (physics and the autopilot's own model of the vehicle).
    world : World (air density and wind; its turbulence is seeded by load_world).
    seed : seed of the IMU, vibration and mocap noise.
    spawn_ned_m, spawn_yaw_rad : start pose, on the ground.
    wrap_dynamics : test hook; called with the Quadrotor, returns the object stepped instead
        (same attributes and ``step``), e.g. one that adds a known torque.
    """

    DT_S = 0.002

    def __init__(self, params: VehicleParams, world: World, seed: int = 0,
                 spawn_ned_m: Sequence[float] = (0.0, 0.0, 0.0), spawn_yaw_rad: float = 0.0, *,
                 wrap_dynamics: Callable[[Quadrotor], Quadrotor] | None = None) -> None:
        self.params = params
        self.world = world
        self.seed = int(seed)
        dt = self.DT_S
        quad = Quadrotor(params, world, pos_ned_m=tuple(float(v) for v in spawn_ned_m),
                         yaw_rad=float(spawn_yaw_rad))
        self.dynamics = wrap_dynamics(quad) if wrap_dynamics is not None else quad
        self._imu = Imu(params, self.seed)
        self._vibration = RotorVibration(params, self.seed) if params.imu_vibration_enabled else None
        self._mocap = MocapPose(params, self.seed)
        self.gains = OnboardGains.from_motor_time_constant(params.motor_time_constant_s)
        g = self.gains
        self._max_thrust_total_n = params.max_thrust_total_n
        self._max_thrust_motor_n = params.max_thrust_per_motor_n
        self._att = AttitudeController(g.tilt_time_constant_s, g.yaw_time_constant_s,
                                       g.max_rate_xy_rad_s, g.max_rate_z_rad_s)
        self._rates = RateController(params.inertia_kg_m2, g.rate_xy_time_constant_s, g.rate_z_time_constant_s)
        self._mixer = Mixer.from_params(params)
        self._motor_model = MotorModel(params.motor_time_constant_s, dt)
        self._observer = TorqueObserver(params.inertia_kg_m2, dt, g.torque_obs_cutoff_hz)
        self._pos_hold = PositionHold(g, params.mass_kg, params.gravity_m_s2, params.max_thrust_total_n)
        self._land = LandDetector(params.weight_n)
        self._commander = Commander()
        self._mocap_dt_s = 1.0 / params.mocap_rate_hz
        self._mocap_phase = 0.0
        self._mocap_per_step = dt / self._mocap_dt_s

        self._step_index = 0
        self.t_s = 0.0
        # first mocap sample at boot initializes the onboard estimate
        d = self.dynamics
        pos_m, q_m = self._mocap.sample(0.0, tuple(d.pos_ned_m), tuple(d.q_wxyz))
        self._est = OnboardEstimator(pos_m, q_m, dt, self._mocap_dt_s,
                                     g.att_est_bandwidth_rad_s, g.vel_est_bandwidth_rad_s, params.gravity_m_s2)
        self._accel = (0.0, 0.0, -params.gravity_m_s2)
        self._gyro = (0.0, 0.0, 0.0)
        self._imu_t_s = 0.0
        self._on_ground = True
        self._true_fd = (0.0, 0.0, 0.0)
        self._true_torque = (0.0, 0.0, 0.0)
        self._motor_cmd = (0.0, 0.0, 0.0, 0.0)
        self._thrust_model_prev = (0.0, 0.0, 0.0, 0.0)
        # setpoint (OFFBOARD) and the target actually tracked
        self._sp_q = (1.0, 0.0, 0.0, 0.0)
        self._sp_thrust_norm = 0.0
        self._sp_rate: Vec3 | None = None
        self._target_q = (1.0, 0.0, 0.0, 0.0)
        self._target_thrust_norm = 0.0
        self._rate_sp: Vec3 = (0.0, 0.0, 0.0)
        self._collective_n = 0.0
        self._hold_epoch = -1
        self._dt = self.DT_S     # an instance attribute: a class attribute read through self is slower
        self._wind = world.wind

    # ---- inputs -----------------------------------------------------------------------------
    def set_attitude_target(self, q_wxyz: Sequence[float] | None, thrust_norm: float,
                            body_rate_frd_rad_s: Sequence[float] | None = None) -> None:
        """Offboard setpoint (SET_ATTITUDE_TARGET): attitude FRD->NED, collective thrust 0..1 of
        max_thrust_total_n, optional body-rate feed-forward (rad/s, FRD). ``q_wxyz=None`` means
        rates only (type_mask attitude-ignore): the rates are then the rate setpoint.

        Raises ValueError (and keeps the previous setpoint) on non-finite or out-of-range input.
        """
        if q_wxyz is None:
            if body_rate_frd_rad_s is None:
                raise ValueError("set_attitude_target: attitude ignored needs body rates")
            q = None
        else:
            if len(q_wxyz) != 4 or not all(math.isfinite(float(v)) for v in q_wxyz):
                raise ValueError(f"set_attitude_target: quaternion must be 4 finite numbers, got {q_wxyz!r}")
            n = math.sqrt(sum(float(v) * float(v) for v in q_wxyz))
            if abs(n - 1.0) > QUAT_NORM_TOLERANCE:
                raise ValueError(f"set_attitude_target: quaternion norm {n:.3f} is not within "
                                 f"{QUAT_NORM_TOLERANCE} of 1")
            q = quat_normalize(tuple(float(v) for v in q_wxyz))
        thrust = float(thrust_norm)
        if not (0.0 <= thrust <= 1.0):
            raise ValueError(f"set_attitude_target: thrust_norm must be in [0, 1], got {thrust_norm!r}")
        rate = None
        if body_rate_frd_rad_s is not None:
            if len(body_rate_frd_rad_s) != 3 or not all(math.isfinite(float(v)) for v in body_rate_frd_rad_s):
                raise ValueError(f"set_attitude_target: body rates must be 3 finite numbers, got "
                                 f"{body_rate_frd_rad_s!r}")
            rate = tuple(float(v) for v in body_rate_frd_rad_s)
            if math.sqrt(sum(v * v for v in rate)) > MAX_FEEDFORWARD_RATE_RAD_S:
                raise ValueError(f"set_attitude_target: body rate {rate!r} exceeds "
                                 f"{MAX_FEEDFORWARD_RATE_RAD_S} rad/s")
        self._sp_q = q
        self._sp_thrust_norm = thrust
        self._sp_rate = rate
        self._commander.on_setpoint(self.t_s)

    def arm(self, arm: bool, force: bool = False) -> CommandOutcome:
        """MAV_CMD_COMPONENT_ARM_DISARM (rules in autopilot/commander.py)."""
        return self._commander.arm(self.t_s, bool(arm), self._land.landed, force=bool(force))

    def set_mode(self, main_mode: int, sub_mode: int = 0) -> CommandOutcome:
        """PX4 custom mode request (OFFBOARD 6; AUTO 4 with LOITER 3 or LAND 6)."""
        return self._commander.set_mode(self.t_s, int(main_mode), int(sub_mode))

    def land(self) -> CommandOutcome:
        """MAV_CMD_NAV_LAND: AUTO.LAND (hold horizontal position, descend, disarm on touchdown)."""
        return self._commander.land(self.t_s)

    @property
    def param_values(self) -> dict[str, float]:
        """Parameter name -> value (a copy, in a fixed order; see PARAM_DESCRIPTIONS)."""
        p = self.params
        jx, jy, jz = p.inertia_kg_m2
        return {
            "COM_OF_LOSS_T": self._commander.com_of_loss_t_s,
            "MPC_THR_HOVER": p.weight_n / p.max_thrust_total_n,
            "MPC_LAND_SPEED": self.gains.land_speed_m_s,
            "VEH_MASS_KG": p.mass_kg,
            "VEH_ARM_M": p.arm_length_m,
            "VEH_PROP_D_M": p.prop_diameter_m,
            "VEH_THR_MAX_N": p.max_thrust_total_n,
            "VEH_IXX_KGM2": jx,
            "VEH_IYY_KGM2": jy,
            "VEH_IZZ_KGM2": jz,
            "VEH_MOT_TAU_S": p.motor_time_constant_s,
            "VEH_KM_M": p.yaw_moment_coeff_m,
            "VEH_GRAVITY": p.gravity_m_s2,
            "EKF2_MCOEF": rotor_drag_at_hover_1_s(p),
        }

    def set_param(self, name: str, value: float) -> CommandOutcome:
        """Set a writable parameter (only COM_OF_LOSS_T); others are refused as read-only."""
        if name not in PARAM_DESCRIPTIONS:
            return CommandOutcome(False, f"unknown parameter {name!r}")
        if name != "COM_OF_LOSS_T":
            return CommandOutcome(False, f"parameter {name} is read-only")
        v = float(value)
        if not (math.isfinite(v) and 0.0 < v <= COM_OF_LOSS_T_MAX_S):
            return CommandOutcome(False, f"COM_OF_LOSS_T must be in (0, {COM_OF_LOSS_T_MAX_S:g}] s, got {value!r}")
        self._commander.com_of_loss_t_s = v
        return CommandOutcome(True, f"COM_OF_LOSS_T = {v:g} s")

    def pop_status_texts(self) -> list[tuple[int, str]]:
        """(MAV_SEVERITY, text) announcements since the last call (failsafe, landing, arming)."""
        return self._commander.pop_status_texts()

    # ---- state ------------------------------------------------------------------------------
    @property
    def armed(self) -> bool:
        return self._commander.armed

    @property
    def landed(self) -> bool:
        return self._land.landed

    @property
    def custom_mode(self) -> int:
        return self._commander.custom_mode

    def snapshot(self) -> VehicleSnapshot:
        """Frozen copy of everything the wire streams (see VehicleSnapshot)."""
        c = self._commander
        d = self.dynamics
        est = self._est
        top = self._max_thrust_motor_n
        landed = self._land.landed
        if landed:
            landed_state = MAV_LANDED_STATE_ON_GROUND
        elif c.is_land and c.armed:
            landed_state = MAV_LANDED_STATE_LANDING
        else:
            landed_state = MAV_LANDED_STATE_IN_AIR
        return VehicleSnapshot(
            t_s=self.t_s,
            pos_ned_m=tuple(est.pos_ned_m),
            vel_ned_m_s=tuple(est.vel_ned_m_s),
            q_wxyz=tuple(est.q_wxyz),
            rate_frd_rad_s=tuple(est.rate_frd_rad_s),
            accel_frd_m_s2=tuple(self._accel),
            gyro_frd_rad_s=tuple(self._gyro),
            imu_t_s=self._imu_t_s,
            att_target_q_wxyz=tuple(self._target_q),
            att_target_thrust_norm=self._target_thrust_norm,
            att_target_rate_frd_rad_s=tuple(self._rate_sp),
            motor_thrust_norm=tuple(t / top for t in self._motor_cmd),
            tau_d_est_frd_nm=tuple(self._observer.tau_d_hat_frd_nm),
            true_fd_ned_n=tuple(self._true_fd),
            armed=c.armed,
            main_mode=c.main_mode,
            sub_mode=c.sub_mode,
            custom_mode=c.custom_mode,
            landed=landed,
            in_air=not landed,
            failsafe=c.failsafe,
            battery_voltage_v=BATTERY_VOLTAGE_V,
            landed_state=landed_state,
            setpoint_age_s=c.setpoint_age_s(self.t_s),
            true_pos_ned_m=tuple(float(v) for v in d.pos_ned_m),
            true_vel_ned_m_s=tuple(float(v) for v in d.vel_ned_m_s),
            true_q_wxyz=tuple(float(v) for v in d.q_wxyz),
            true_rate_frd_rad_s=tuple(float(v) for v in d.rate_frd_rad_s),
            true_torque_frd_nm=tuple(self._true_torque),
            on_ground=self._on_ground,
        )

    # ---- the 500 Hz step --------------------------------------------------------------------
    def step(self) -> None:
        """Advance one 2 ms step (see the module docstring for the order)."""
        dt = self._dt
        k = self._step_index
        t0 = k * dt
        self._wind.advance(t0, dt)
        d = self.dynamics
        cmd = self._motor_cmd
        info = d.step(t0, dt, cmd)
        k += 1
        self._step_index = k
        self.t_s = t = k * dt
        f = info.specific_force_frd_m_s2
        vib = self._vibration
        if vib is not None:
            vx, vy, vz = vib.sample(dt, info.motor_thrust_mean_n)
            fx, fy, fz = f
            f = (fx + vx, fy + vy, fz + vz)
        self._accel, self._gyro = accel, gyro = self._imu.sample(t, dt, f, d.rate_frd_rad_s)
        self._imu_t_s = t
        self._on_ground = on_ground = info.on_ground
        self._true_fd = info.true_force_ned_n
        self._true_torque = info.true_torque_frd_nm
        est = self._est
        est.predict(gyro, accel)
        phase = self._mocap_phase + self._mocap_per_step
        if phase >= 1.0 - 1e-9:
            phase -= 1.0
            pose_pos, pose_q = self._mocap.sample(t, d.pos_ned_m, d.q_wxyz)
            est.correct(pose_pos, pose_q)
        self._mocap_phase = phase

        # torque observer: mean propeller torque over the step that just ended (motor model)
        p0, p1, p2, p3 = self._thrust_model_prev
        self._thrust_model_prev = n0, n1, n2, n3 = self._motor_model.update(cmd)
        rate = est.rate_frd_rad_s
        tau_hat = self._observer.update(rate, self._mixer.torque(0.5 * (p0 + n0), 0.5 * (p1 + n1),
                                                                 0.5 * (p2 + n2), 0.5 * (p3 + n3)))

        # land detector and commander
        was_landed = self._land.landed
        landed = self._land.update(t, on_ground, self._collective_n, est.vel_ned_m_s)
        if was_landed and not landed:
            self._observer.reset()       # forget the ground-contact torque at lift-off
        c = self._commander
        c.update(t, landed)

        if not c.armed:
            self._idle()
            return
        q_est = est.q_wxyz
        if c.main_mode == MAIN_OFFBOARD:
            q_sp = self._sp_q
            thrust_norm = self._sp_thrust_norm
            rate_ff = self._sp_rate
        else:
            if self._hold_epoch != c.mode_epoch:
                self._hold_epoch = c.mode_epoch
                self._pos_hold.start(est.pos_ned_m, yaw_from_quat(q_est),
                                     descend=(c.main_mode == MAIN_AUTO and c.sub_mode == SUB_AUTO_LAND))
            if landed and not self._pos_hold.descend:
                self._idle()             # AUTO.LOITER on the ground: armed, zero thrust, no takeoff
                return
            q_sp, thrust_norm = self._pos_hold.update(dt, est.pos_ned_m, est.vel_ned_m_s, on_ground)
            rate_ff = None
        if q_sp is None:                 # rates-only setpoint
            rate_sp = rate_ff
            q_sp = q_est
        else:
            rate_sp = self._att.rate_setpoint(q_est, q_sp, rate_ff)
        self._target_q = q_sp
        self._target_thrust_norm = thrust_norm
        self._rate_sp = rate_sp
        torque = self._rates.torque_setpoint(rate, rate_sp, _ZERO3 if landed else tau_hat)
        self._collective_n = collective = thrust_norm * self._max_thrust_total_n
        self._motor_cmd = self._mixer.mix(collective, torque)

    def _idle(self) -> None:
        """Motors off (disarmed, or armed on the ground in AUTO.LOITER)."""
        self._motor_cmd = _ZERO4
        self._collective_n = 0.0
        self._target_thrust_norm = 0.0
        self._rate_sp = _ZERO3
