"""ArduPilot firmware on windback's physics: the physics end of ArduPilot's JSON interface.

ArduPilot SITL started with ``--model JSON`` sends its servo outputs over UDP to a physics
program listening on port 9002 and waits for one JSON state in reply to each (lockstep on the
reply's ``timestamp``) (docs/wire.md "Firmware bridges"):

- ArduPilot -> physics, little-endian: ``uint16 magic`` (18458 for 16 channels, 29569 for 32),
  ``uint16 frame_rate`` (Hz), ``uint32 frame_count``, ``uint16 pwm[16 or 32]`` (us);
- physics -> ArduPilot, one compact line of JSON between newlines: ``timestamp`` (s), ``imu.gyro`` (rad/s, body FRD),
  ``imu.accel_body`` (specific force, m/s^2, body FRD: [0, 0, -9.81] at rest), ``position``
  (m, NED from home), ``quaternion`` ([w, x, y, z], FRD->NED), ``velocity`` (m/s, NED).

ArduPilot's own SITL layer makes its GNSS, barometer and compass from that state. Each packet
advances the physics by 1/frame_rate; a repeated ``frame_count`` (ArduPilot resending after a
lost reply) is answered with the last state again without stepping. Motor i's output is
(pwm_i - PWM_MIN_US) / (PWM_MAX_US - PWM_MIN_US), clipped to 0..1; ArduPilot's motor order for
a quad X (motors 1..4: front-right, rear-left, front-left, rear-right) is PX4's. ArduPilot sends
no armed flag: a motor is driven while its output is above zero (ArduPilot holds disarmed motors
at MOT_PWM_MIN and spins armed ones at MOT_SPIN_ARM).
"""

from __future__ import annotations

import json
import select
import socket
import struct
from collections.abc import Callable
from dataclasses import dataclass

from sitl_vehicle.firmware.physics import FirmwarePhysics
from sitl_vehicle.firmware.truth import TruthLink

SERVO_MAGIC_16 = 18458
SERVO_MAGIC_32 = 29569
_HEADER = struct.Struct("<HHI")
_PWM16 = struct.Struct("<16H")
_PWM32 = struct.Struct("<32H")
PWM_MIN_US = 1000.0
PWM_MAX_US = 2000.0
"""Servo pulse of zero and of full motor output, us: ArduPilot's MOT_PWM_MIN / MOT_PWM_MAX defaults."""
MAX_FRAME_RATE_HZ = 10_000
"""A servo packet's frame rate above this (or 0) is malformed and ignored."""


@dataclass
class JsonBridgeStats:
    packets: int = 0
    steps: int = 0
    repeats: int = 0
    malformed: int = 0
    first_packet_t_s: float | None = None
    armed: bool = False

    @property
    def firmware_messages(self) -> int:
        return self.packets


def parse_servo_packet(data: bytes) -> tuple[int, int, tuple[int, ...]] | None:
    """(frame_rate Hz, frame_count, pwm us ...) of a servo packet, or None if it is not one."""
    if len(data) < _HEADER.size:
        return None
    magic, rate, count = _HEADER.unpack_from(data)
    if magic == SERVO_MAGIC_16 and len(data) >= _HEADER.size + _PWM16.size:
        pwm = _PWM16.unpack_from(data, _HEADER.size)
    elif magic == SERVO_MAGIC_32 and len(data) >= _HEADER.size + _PWM32.size:
        pwm = _PWM32.unpack_from(data, _HEADER.size)
    else:
        return None
    if not 0 < rate <= MAX_FRAME_RATE_HZ:
        return None
    return rate, count, pwm


def pack_servo_packet(frame_rate_hz: int, frame_count: int, pwm_us: tuple[int, ...]) -> bytes:
    """A 16-channel servo packet as ArduPilot sends it (for tests and tools)."""
    pwm = tuple(pwm_us) + (0,) * (16 - len(pwm_us))
    return _HEADER.pack(SERVO_MAGIC_16, frame_rate_hz, frame_count) + _PWM16.pack(*pwm[:16])


def motor_outputs(pwm_us: tuple[int, ...]) -> tuple[float, float, float, float]:
    span = PWM_MAX_US - PWM_MIN_US
    out = []
    for us in pwm_us[:4]:
        u = (float(us) - PWM_MIN_US) / span
        out.append(0.0 if u < 0.0 else (1.0 if u > 1.0 else u))
    return (out[0], out[1], out[2], out[3])


class ArduPilotBridge:
    """The JSON physics peer of ArduPilot SITL (module docstring).

    Parameters
    ----------
    physics : the vehicle to simulate.
    listen : (host, port) to receive servo packets on (ArduPilot sends to 9002 by default).
    truth : optional truth link.
    log : called with one line of text for the console.
    """

    def __init__(self, physics: FirmwarePhysics, listen: tuple[str, int] = ("127.0.0.1", 9002),
                 truth: TruthLink | None = None, log: Callable[[str], None] = print) -> None:
        self.physics = physics
        self.truth = truth
        self.log = log
        self.stats = JsonBridgeStats()
        self.t_us = 0
        self._last_count: int | None = None
        self._last_reply: bytes | None = None
        self._stop = False
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(listen)
        self.log(f"sitl firmware ardupilot: waiting for servo packets on udp {listen[0]}:{self.port}")

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    def stop(self) -> None:
        self._stop = True

    def state_json(self) -> bytes:
        p = self.physics
        d = p.dynamics
        a = p.accel_frd_m_s2
        g = p.gyro_frd_rad_s
        state = {
            "timestamp": self.t_us / 1e6,
            "imu": {"gyro": [g[0], g[1], g[2]], "accel_body": [a[0], a[1], a[2]]},
            "position": [float(v) for v in d.pos_ned_m],
            "quaternion": [float(v) for v in d.q_wxyz],
            "velocity": [float(v) for v in d.vel_ned_m_s],
        }
        # "\n{...}\n": ArduPilot parses the text between the last two newlines, and its vector
        # parser wants no spaces ("[%f,%f,%f]"): compact separators (SIM_JSON.cpp)
        return ("\n" + json.dumps(state, separators=(",", ":")) + "\n").encode("ascii")

    def handle(self, data: bytes) -> bytes | None:
        """One servo packet in, the reply out (None: malformed, no reply)."""
        parsed = parse_servo_packet(data)
        if parsed is None:
            self.stats.malformed += 1
            return None
        rate, count, pwm = parsed
        self.stats.packets += 1
        if self.stats.first_packet_t_s is None:
            self.stats.first_packet_t_s = self.t_us / 1e6
            self.log(f"sitl firmware ardupilot: first servo packet, frame rate {rate} Hz")
        if self._last_count is not None and count == self._last_count and self._last_reply is not None:
            self.stats.repeats += 1
            return self._last_reply
        self._last_count = count
        u = motor_outputs(pwm)
        armed = any(v > 0.0 for v in u)
        if armed != self.stats.armed:
            self.log(f"sitl firmware ardupilot: motors {'running' if armed else 'stopped'} at "
                     f"t = {self.t_us / 1e6:.3f} s")
        self.stats.armed = armed
        dt_us = int(round(1e6 / rate))
        self.physics.step(dt_us / 1e6, u, armed)
        self.t_us += dt_us
        self.stats.steps += 1
        if self.truth is not None:
            self.truth.maybe_send(self.t_us, self.physics)
        self._last_reply = reply = self.state_json()
        return reply

    def run(self) -> None:
        """Answer servo packets until ``stop()``."""
        sock = self.sock
        try:
            while not self._stop:
                r, _, _ = select.select([sock], [], [], 0.2)
                if not r:
                    continue
                data, addr = sock.recvfrom(65536)
                reply = self.handle(data)
                if reply is not None:
                    sock.sendto(reply, addr)
        finally:
            self.close()

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass
