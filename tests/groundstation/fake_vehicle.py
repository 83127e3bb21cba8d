"""An in-process lockstep vehicle for ground-station tests: MAVLink in, MAVLink out, no sockets.

Not the SITL (the ground station's tests never import sitl_vehicle): a point mass whose attitude
follows the setpoint at once, in an optional force band that stands in for a jet, with just
enough PX4 behaviour (custom modes, OFFBOARD only after setpoints, ARM, NAV_LAND, disarm,
message intervals) for the flight state machine. ``FakeVehicleTransport`` is the ground
station's transport: when the ground station reads and nothing is waiting, the vehicle handles
what it was sent (lockstep: each SET_ATTITUDE_TARGET advances 20 ms and sends a bundle ending
with LOCAL_POSITION_NED), so a whole flight runs deterministically in one thread.
"""

from __future__ import annotations

import collections

from pymavlink.dialects.v20 import all as mavlink2

from groundstation.method.control import DEFAULT_MASS_KG, DEFAULT_MAX_THRUST_TOTAL_N as DEFAULT_MAX_THRUST_N, GRAVITY_M_S2 as G
from groundstation.link.connection import Connection

PX4_OFFBOARD = 6 << 16
PX4_AUTO_LOITER = (4 << 16) | (3 << 24)
PX4_AUTO_LAND = (4 << 16) | (6 << 24)
ARDU_STABILIZE, ARDU_LAND, ARDU_GUIDED_NOGPS = 0, 9, 20


def _rot(q):
    w, x, y, z = q
    return ((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
            (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
            (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))


class FakeVehicle:
    """Point-mass vehicle. ``band_force_ned_n`` acts where |east - band_center_e_m| < band_half_width_m."""

    def __init__(self, mass_kg=DEFAULT_MASS_KG, max_thrust_n=DEFAULT_MAX_THRUST_N, spawn_ned_m=(0.0, 0.0, 0.0),
                 band_force_ned_n=(0.0, 0.0, 0.0), band_center_e_m=0.0, band_half_width_m=0.1, send_true_fd=True,
                 refuse_offboard=False, autopilot: str = "px4", position_after_setpoints: int = 0,
                 report_prearm: bool = False, signing_key: bytes | None = None, velocity_error=None,
                 height_error=None, land_detect_s: float = 0.0, land_detector: bool = True,
                 refuse_arm_until_ms: int = 0, arm_refusal: int = mavlink2.MAV_RESULT_TEMPORARILY_REJECTED,
                 local_frame_offset_ned_m=None):
        self.mass_kg = mass_kg
        # not None: also send the simulator's TRUE_POS, which is the local position minus this
        # (an autopilot whose local frame is not the world's)
        self.local_frame_offset_ned_m = local_frame_offset_ned_m
        # velocity_error(t_s) -> NED m/s added to the reported velocity (an estimator's wander)
        self.velocity_error = velocity_error
        # height_error(t_s) -> m added to the reported down position (an estimate that drifts)
        self.height_error = height_error
        # a land detector like PX4's: on the floor at low thrust (< 30 % of hover) for land_detect_s;
        # land_detector False: never reports ON_GROUND (and refuses a disarm without force)
        self.land_detect_s = land_detect_s
        self.land_detector = land_detector
        self._low_on_floor_ms = 0
        self.max_thrust_n = max_thrust_n
        self.pos = list(spawn_ned_m)
        self.vel = [0.0, 0.0, 0.0]
        self.q = (1.0, 0.0, 0.0, 0.0)
        self.thrust_norm = 0.0
        self.t_ms = 0
        self.armed = False
        self.autopilot = autopilot
        self.offboard_mode = PX4_OFFBOARD if autopilot == "px4" else ARDU_GUIDED_NOGPS
        self.land_mode = PX4_AUTO_LAND if autopilot == "px4" else ARDU_LAND
        self.custom_mode = PX4_AUTO_LOITER if autopilot == "px4" else ARDU_STABILIZE
        # a point mass has no rotor drag: its momentum-drag coefficient is 0
        self.params = {"VEH_MASS_KG": mass_kg, "VEH_THR_MAX_N": max_thrust_n, "VEH_MOT_TAU_S": 0.0,
                       "EKF2_MCOEF": 0.0}
        if autopilot == "ardupilot":  # ArduPilot has no VEH_* but GUID_OPTIONS and a learned hover throttle
            self.params = {"GUID_OPTIONS": 0.0, "MOT_THST_HOVER": mass_kg * G / max_thrust_n,
                           "EK3_DRAG_MCOEF": 0.0}
        self.setpoints = 0
        self.band_force = band_force_ned_n
        self.band_center_e_m = band_center_e_m
        self.band_half_width_m = band_half_width_m
        self.send_true_fd = send_true_fd
        self.refuse_offboard = refuse_offboard
        self.silent_after_ms: int | None = None  # stop answering (link loss) after this vehicle time
        # like ArduPilot after boot: no LOCAL_POSITION_NED (no EKF origin) and failing pre-arm
        # checks until this many setpoints have arrived
        self.position_after_setpoints = position_after_setpoints
        self.report_prearm = report_prearm
        self.lose_disarm_acks = False
        # with a key, like PX4 with signing set up: everything sent is signed, and unsigned
        # commands, setpoints and parameter requests are ignored (counted here)
        self.signing_key = signing_key
        self.unsigned_ignored = 0
        # like PX4 in its first seconds with a position: arming refused (``arm_refusal``, with a
        # STATUSTEXT) until this vehicle time
        self.refuse_arm_until_ms = refuse_arm_until_ms
        self.arm_refusal = arm_refusal
        self.arm_attempts = 0
        self.commands: list[tuple[int, tuple]] = []
        self.conn: Connection | None = None
        self._heartbeat_due = True

    @property
    def on_floor(self) -> bool:
        return self.pos[2] >= -1e-6 and abs(self.vel[2]) < 1e-3

    @property
    def landed(self) -> bool:
        """What the land detector reports."""
        return self.land_detector and self.on_floor and self._low_on_floor_ms >= 1000.0 * self.land_detect_s

    def disturbance(self):
        if abs(self.pos[1] - self.band_center_e_m) < self.band_half_width_m and self.pos[2] < -0.2:
            return self.band_force
        return (0.0, 0.0, 0.0)

    # -- MAVLink in ----------------------------------------------------------------------------
    def handle(self, m) -> None:
        t = m.get_type()
        if self.signing_key is not None and not m.get_signed() and t != "HEARTBEAT":
            self.unsigned_ignored += 1
            return
        if t == "SET_ATTITUDE_TARGET":
            self.setpoints += 1
            if self.custom_mode == self.offboard_mode and self.armed:
                self.q = tuple(m.q)
                self.thrust_norm = m.thrust
            self.step()
        elif t == "COMMAND_LONG":
            self.commands.append((m.command, (m.param1, m.param2, m.param3)))
            self.on_command(m)
        elif t in ("PARAM_REQUEST_READ", "PARAM_SET"):
            if t == "PARAM_SET" and m.param_id in self.params:
                self.params[m.param_id] = m.param_value
            if m.param_id in self.params:
                self.conn.send(self.conn.mav.param_value_encode(m.param_id.encode(), self.params[m.param_id],
                                                                mavlink2.MAV_PARAM_TYPE_REAL32, len(self.params), 0))

    def ack(self, command, result) -> None:
        self.conn.send(self.conn.mav.command_ack_encode(command, result, 0, 0, 255, 190))

    def on_command(self, m) -> None:
        c = m.command
        if c == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL:
            self.ack(c, mavlink2.MAV_RESULT_ACCEPTED)
        elif c == mavlink2.MAV_CMD_DO_SET_MODE:
            wanted = int(m.param2) << 16 if self.autopilot == "px4" else int(m.param2)
            if wanted == self.offboard_mode:
                ok = self.setpoints >= 5 and not self.refuse_offboard
                if self.autopilot == "ardupilot":
                    ok = ok and int(self.params["GUID_OPTIONS"]) & 8  # attitude thrust as collective thrust
                if ok:
                    self.custom_mode = self.offboard_mode
                self.ack(c, mavlink2.MAV_RESULT_ACCEPTED if ok else mavlink2.MAV_RESULT_DENIED)
            elif self.autopilot == "ardupilot" and wanted == ARDU_LAND:
                self.custom_mode = ARDU_LAND
                self.ack(c, mavlink2.MAV_RESULT_ACCEPTED)
            else:
                self.ack(c, mavlink2.MAV_RESULT_UNSUPPORTED)
            self._heartbeat_due = True
        elif c == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
            if m.param1 == 1.0 and self.t_ms < self.refuse_arm_until_ms:
                self.arm_attempts += 1
                self.conn.send(self.conn.mav.statustext_encode(
                    mavlink2.MAV_SEVERITY_CRITICAL, b"Arming denied: Resolve system health failures first"))
                self.ack(c, self.arm_refusal)
            elif m.param1 == 1.0:
                self.arm_attempts += 1
                self.armed = True
                self.ack(c, mavlink2.MAV_RESULT_ACCEPTED)
            elif self.landed or m.param2 == 21196.0:
                self.armed = False
                if not self.lose_disarm_acks:  # a radio that loses them: disarmed, but nobody hears the ACK
                    self.ack(c, mavlink2.MAV_RESULT_ACCEPTED)
            else:
                self.ack(c, mavlink2.MAV_RESULT_DENIED)
            self._heartbeat_due = True
        elif c == mavlink2.MAV_CMD_NAV_LAND and self.autopilot == "px4":
            self.custom_mode = PX4_AUTO_LAND
            self.ack(c, mavlink2.MAV_RESULT_ACCEPTED)
            self._heartbeat_due = True
        else:
            self.ack(c, mavlink2.MAV_RESULT_UNSUPPORTED)

    # -- physics -------------------------------------------------------------------------------
    def step(self) -> None:
        dt = 0.002
        fd = self.disturbance()
        for _ in range(10):
            if self.custom_mode == self.land_mode and self.armed:
                # level, descend at 0.5 m/s, disarm on touchdown
                self.q = (1.0, 0.0, 0.0, 0.0)
                self.vel = [0.0, 0.0, 0.5]
                acc = (0.0, 0.0, 0.0)
                thrust = self.mass_kg * G
            else:
                thrust = self.thrust_norm * self.max_thrust_n if self.armed else 0.0
                R = _rot(self.q)
                acc = tuple(G * (i == 2) - thrust * R[i][2] / self.mass_kg + fd[i] / self.mass_kg for i in range(3))
            self.vel = [self.vel[i] + acc[i] * dt for i in range(3)]
            self.pos = [self.pos[i] + self.vel[i] * dt for i in range(3)]
            if self.pos[2] > 0.0:  # the floor
                self.pos[2] = 0.0
                self.vel = [0.0, 0.0, 0.0]
                if self.custom_mode == self.land_mode and self.armed:
                    self.armed = False
                    self._heartbeat_due = True
        self.t_ms += 20
        low = thrust < 0.3 * self.mass_kg * G
        self._low_on_floor_ms = self._low_on_floor_ms + 20 if (self.on_floor and low) else 0
        self._last_thrust = thrust
        self._last_fd = fd
        self.send_bundle()

    def specific_force_frd(self):
        R = _rot(self.q)
        thrust = self._last_thrust
        if self.pos[2] >= 0.0 and self.vel[2] == 0.0:
            a_ned = (0.0, 0.0, 0.0)  # resting: the floor carries the rest
        else:
            a_ned = tuple(G * (i == 2) - thrust * R[i][2] / self.mass_kg + self._last_fd[i] / self.mass_kg
                          for i in range(3))
        s = (a_ned[0], a_ned[1], a_ned[2] - G)
        return tuple(sum(R[j][i] * s[j] for j in range(3)) for i in range(3))

    # -- MAVLink out ---------------------------------------------------------------------------
    def heartbeat(self) -> None:
        base = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink2.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        autopilot = mavlink2.MAV_AUTOPILOT_PX4 if self.autopilot == "px4" else mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA
        self.conn.send(self.conn.mav.heartbeat_encode(mavlink2.MAV_TYPE_QUADROTOR, autopilot, base,
                                                      self.custom_mode, mavlink2.MAV_STATE_STANDBY))
        self._heartbeat_due = False

    def send_bundle(self) -> None:
        mav = self.conn.mav
        c = self.conn
        if self._heartbeat_due or self.t_ms % 1000 == 0:
            self.heartbeat()
        w, x, y, z = self.q
        c.send(mav.attitude_quaternion_encode(self.t_ms, w, x, y, z, 0.0, 0.0, 0.0))
        sf = self.specific_force_frd()
        for k in (10, 0):
            c.send(mav.highres_imu_encode((self.t_ms - k) * 1000, sf[0], sf[1], sf[2], 0, 0, 0, 0, 0, 0, 0, 0, 0, 0,
                                          0x3F))
        c.send(mav.debug_vect_encode(b"TAU_D", self.t_ms * 1000, 0.0, 0.0, 0.0))
        if self.send_true_fd:
            fd = self._last_fd
            c.send(mav.debug_vect_encode(b"TRUE_FD", self.t_ms * 1000, fd[0], fd[1], fd[2]))
        if self.local_frame_offset_ned_m is not None:
            tp = [p - o for p, o in zip(self.pos, self.local_frame_offset_ned_m)]
            c.send(mav.debug_vect_encode(b"TRUE_POS", self.t_ms * 1000, tp[0], tp[1], tp[2]))
        landed = mavlink2.MAV_LANDED_STATE_ON_GROUND if self.landed else mavlink2.MAV_LANDED_STATE_IN_AIR
        c.send(mav.extended_sys_state_encode(0, landed))
        ready = self.setpoints >= self.position_after_setpoints
        if self.report_prearm:
            prearm = mavlink2.MAV_SYS_STATUS_PREARM_CHECK
            c.send(mav.sys_status_encode(prearm, prearm, prearm if ready else 0, 0, 12000, -1, -1, 0, 0, 0, 0, 0, 0))
        if not ready:
            if self.setpoints == 1:
                c.send(mav.statustext_encode(mavlink2.MAV_SEVERITY_CRITICAL, b"PreArm: EKF3 waiting for GPS"))
            return
        dv = self.velocity_error(self.t_ms / 1000.0) if self.velocity_error is not None else (0.0, 0.0, 0.0)
        dz = self.height_error(self.t_ms / 1000.0) if self.height_error is not None else 0.0
        c.send(mav.local_position_ned_encode(self.t_ms, self.pos[0], self.pos[1], self.pos[2] + dz,
                                             self.vel[0] + dv[0], self.vel[1] + dv[1], self.vel[2] + dv[2]))


class FakeVehicleTransport:
    """The ground station's end of a pipe to a FakeVehicle; reading pumps the vehicle. Each read
    is one message, as a UDP datagram."""

    datagrams = True

    def __init__(self, vehicle: FakeVehicle):
        self.vehicle = vehicle
        self._to_gcs: collections.deque[bytes] = collections.deque()
        self._to_vehicle: collections.deque[bytes] = collections.deque()
        vehicle_side = _VehicleSide(self)
        vehicle.conn = Connection(vehicle_side, source_system=1, source_component=1, signing_key=vehicle.signing_key)
        self.closed = False
        self._started = False

    def _pump(self) -> None:
        v = self.vehicle
        if not self._started:
            self._started = True
            v.heartbeat()
        if v.silent_after_ms is not None and v.t_ms >= v.silent_after_ms:
            self._to_vehicle.clear()
            return
        while self._to_vehicle and not self._to_gcs:
            data = self._to_vehicle.popleft()
            for m in v.conn.mav.parse_buffer(data) or []:
                v.handle(m)

    def read(self) -> bytes:
        if not self._to_gcs:
            self._pump()
        return self._to_gcs.popleft() if self._to_gcs else b""

    def write(self, data: bytes) -> None:
        self._to_vehicle.append(bytes(data))

    def wait_readable(self, timeout_s: float) -> bool:
        if not self._to_gcs:
            self._pump()
        return bool(self._to_gcs)

    def close(self) -> None:
        self.closed = True


class _VehicleSide:
    def __init__(self, t: FakeVehicleTransport):
        self.t = t

    def read(self) -> bytes:
        return b""

    def write(self, data: bytes) -> None:
        self.t._to_gcs.append(bytes(data))

    def wait_readable(self, timeout_s: float) -> bool:
        return False

    def close(self) -> None:
        pass
