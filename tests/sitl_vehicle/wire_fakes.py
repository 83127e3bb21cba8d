"""A scripted stand-in for the Simulator facade, and a UDP client socket, for the wire's unit tests.

The fake has the facade's interface (DT_S, t_s, step, set_attitude_target, arm, set_mode,
land, param_values, set_param, snapshot, pop_status_texts) and state the tests set by hand,
so that every field a message carries is known exactly.
"""

from __future__ import annotations

import math
import socket
import time
from dataclasses import dataclass, replace

from pymavlink.dialects.v20 import common as mavlink


@dataclass(frozen=True)
class Outcome:
    accepted: bool
    reason: str


@dataclass(frozen=True)
class FakeSnapshot:
    t_s: float = 0.0
    pos_ned_m: tuple = (0.0, 0.0, 0.0)
    vel_ned_m_s: tuple = (0.0, 0.0, 0.0)
    q_wxyz: tuple = (1.0, 0.0, 0.0, 0.0)
    rate_frd_rad_s: tuple = (0.0, 0.0, 0.0)
    accel_frd_m_s2: tuple = (0.0, 0.0, -9.81)
    gyro_frd_rad_s: tuple = (0.0, 0.0, 0.0)
    imu_t_s: float = 0.0
    att_target_q_wxyz: tuple = (1.0, 0.0, 0.0, 0.0)
    att_target_thrust_norm: float = 0.0
    att_target_rate_frd_rad_s: tuple = (0.0, 0.0, 0.0)
    motor_thrust_norm: tuple = (0.0, 0.0, 0.0, 0.0)
    tau_d_est_frd_nm: tuple = (0.0, 0.0, 0.0)
    true_fd_ned_n: tuple = (0.0, 0.0, 0.0)
    armed: bool = False
    main_mode: int = 4
    sub_mode: int = 3
    custom_mode: int = (4 << 16) | (3 << 24)
    landed: bool = True
    in_air: bool = False
    failsafe: bool = False
    battery_voltage_v: float = 7.9
    landed_state: int = 1


class FakeSimulator:
    DT_S = 0.002

    def __init__(self) -> None:
        self.t_s = 0.0
        self.steps = 0
        self.state = FakeSnapshot()
        self.setpoints: list[tuple] = []
        self.texts: list[tuple[int, str]] = []
        self.params = {"COM_OF_LOSS_T": 0.5, "VEH_MASS_KG": 0.154, "VEH_THR_MAX_N": 4.6}
        self.offboard_ok = False
        self.arm_ok = True

    # the facade --------------------------------------------------------------------------
    def step(self) -> None:
        self.steps += 1
        self.t_s = self.steps * self.DT_S
        self.state = replace(self.state, t_s=self.t_s, imu_t_s=self.t_s)

    def set_attitude_target(self, q_wxyz, thrust_norm, body_rate_frd_rad_s=None) -> None:
        if not 0.0 <= thrust_norm <= 1.0:
            raise ValueError("thrust out of range")
        self.setpoints.append((q_wxyz, thrust_norm, body_rate_frd_rad_s, self.t_s))

    def arm(self, arm: bool, force: bool = False) -> Outcome:
        if arm and not (self.arm_ok or force):
            self.texts.append((4, "Arming denied: test"))
            return Outcome(False, "Arming denied: test")
        self.state = replace(self.state, armed=arm)
        return Outcome(True, "ok")

    def set_mode(self, main_mode: int, sub_mode: int = 0) -> Outcome:
        if main_mode == 6 and not self.offboard_ok:
            return Outcome(False, "OFFBOARD refused: no offboard signal")
        if main_mode not in (4, 6):
            return Outcome(False, f"mode {main_mode} not supported")
        self.state = replace(self.state, main_mode=main_mode, sub_mode=sub_mode,
                             custom_mode=(main_mode << 16) | (sub_mode << 24))
        return Outcome(True, "ok")

    def land(self) -> Outcome:
        return self.set_mode(4, 6)

    @property
    def param_values(self) -> dict:
        return dict(self.params)

    def set_param(self, name: str, value: float) -> Outcome:
        if name != "COM_OF_LOSS_T":
            return Outcome(False, f"parameter {name} is read-only")
        self.params[name] = value
        return Outcome(True, "ok")

    def snapshot(self) -> FakeSnapshot:
        return self.state

    def pop_status_texts(self) -> list:
        t, self.texts = self.texts, []
        return t


class Client:
    """A ground-station socket on 127.0.0.1 speaking MAVLink 2 as system 255, component 190."""

    def __init__(self, signing_key: bytes | None = None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.0)
        self.port = self.sock.getsockname()[1]
        self.mav = mavlink.MAVLink(None, 255, 190)
        self.rx = mavlink.MAVLink(None)
        self.rx.robust_parsing = True
        if signing_key is not None:
            for m in (self.mav, self.rx):
                m.signing.secret_key = signing_key
                m.signing.sign_outgoing = True
                m.signing.timestamp = int((time.time() - 1420070400) * 100_000)
        self.datagrams: list[bytes] = []

    def send(self, msg, addr, force_mavlink1: bool = False) -> None:
        self.sock.sendto(msg.pack(self.mav, force_mavlink1=force_mavlink1), addr)
        self.mav.seq = (self.mav.seq + 1) % 256

    def send_raw(self, data: bytes, addr) -> None:
        self.sock.sendto(data, addr)

    def read(self) -> list:
        """Every message received so far (datagrams kept in self.datagrams)."""
        out = []
        while True:
            try:
                data = self.sock.recv(65535)
            except BlockingIOError:
                return out
            self.datagrams.append(data)
            for m in self.rx.parse_buffer(data) or []:
                if m.get_type() != "BAD_DATA":
                    out.append(m)

    def close(self) -> None:
        self.sock.close()


def q_from_euler(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """ZYX Euler angles (rad) -> quaternion [w, x, y, z] (closed form)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)
