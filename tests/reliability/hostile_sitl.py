"""A fuzzed hover: the SITL's server in this process, in lockstep, held in a hover by a small
offboard position controller over real UDP sockets, while seeded hostile frames arrive on its API
and GCS links between the controller's setpoints.

The hostile frames come from every system id but the controller's (255): a rogue on the network.
Frames that claim the controller's own id cannot be told from it without signing (docs/wire.md
"A second sender"); ``fuzz_sitl_process`` in bench/fuzz.py sends those at a real-time vehicle.
"""

from __future__ import annotations

import math
import socket
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

from hostile_frames import VEHICLE_INPUTS, HostileFrames
from sitl_vehicle.autopilot.quat import quat_from_thrust_dir_yaw
from sitl_vehicle.params import load_params
from sitl_vehicle.physics.wind import load_world
from sitl_vehicle.simulator import Simulator
from sitl_vehicle.wire.geo import GeoPoint, LocalProjection
from sitl_vehicle.wire.link import Link, LinkUrl
from sitl_vehicle.wire.server import VehicleServer

CONTROLLER_SYSID = 255
ROGUE_SYSIDS = tuple(i for i in range(256) if i != CONTROLLER_SYSID)
HOVER_NED_M = (0.0, 0.0, -1.0)
SETTLE_TICKS = 400
"""50 Hz ticks from arming to the start of the fuzz: the climb to 1 m and its settling (8 s)."""
POLL_ROUNDS = 200
"""Bounded polling of the in-process server: loopback delivery is immediate, so a tick that needs
more rounds than this has hung."""


class HungError(AssertionError):
    """The vehicle did not answer a setpoint within POLL_ROUNDS polls."""


class _Socket:
    def __init__(self, sysid: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.port = self.sock.getsockname()[1]
        self.mav = mavlink.MAVLink(None, sysid, 190)
        self.rx = mavlink.MAVLink(None)
        self.rx.robust_parsing = True

    def send(self, msg, addr) -> None:
        self.sock.sendto(msg.pack(self.mav), addr)

    def read(self) -> list:
        out = []
        while True:
            try:
                data = self.sock.recv(65535)
            except BlockingIOError:
                return out
            out.extend(m for m in self.rx.parse_buffer(data) or [] if m.get_type() != "BAD_DATA")

    def close(self) -> None:
        self.sock.close()


@dataclass
class HoverOutcome:
    frames: int = 0
    ticks: int = 0
    max_error_m: float = 0.0
    handler_errors: int = 0
    errors_logged: list[str] = field(default_factory=list)
    rejected: dict = field(default_factory=dict)


class FuzzedHover:
    """The vehicle armed in OFFBOARD, hovering at HOVER_NED_M (still air, seeded)."""

    def __init__(self, seed: int) -> None:
        self.params = load_params()
        self.sim = Simulator(self.params, load_world("still", seed=seed), seed=seed, spawn_ned_m=(0.0, 0.0, 0.0))
        self.client = _Socket(CONTROLLER_SYSID)
        self.watcher = _Socket(CONTROLLER_SYSID)           # listens on the GCS link
        self.fuzzer = _Socket(0)
        self.logged: list[str] = []
        api = Link("api", LinkUrl("udpout", "127.0.0.1", self.client.port))
        gcs = Link("gcs", LinkUrl("udpout", "127.0.0.1", self.watcher.port), link_id=1)
        self.server = VehicleServer(self.sim, api, gcs, LocalProjection(GeoPoint(47.0, 8.0, 400.0)), lockstep=True,
                                    log=self.logged.append)
        self.api_addr, self.gcs_addr = api.local_address, gcs.local_address
        self.hover_norm = self.params.weight_n / self.params.max_thrust_total_n

    def close(self) -> None:
        for s in (self.client, self.watcher, self.fuzzer):
            s.close()
        for ep in self.server.endpoints:
            ep.link.close()

    # -- the controller ------------------------------------------------------------------------
    def _pump(self, until) -> list:
        got: list = []
        for _ in range(POLL_ROUNDS):
            self.server.poll(0.0)
            got += self.client.read()
            self.watcher.read()
            if until(got):
                return got
        raise HungError(f"no answer after {POLL_ROUNDS} polls (got {[m.get_type() for m in got]})")

    def command(self, command: int, *params: float) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        self.client.send(self.client.mav.command_long_encode(1, 1, command, 0, *p), self.api_addr)
        got = self._pump(lambda ms: any(m.get_type() == "COMMAND_ACK" and m.command == command for m in ms))
        return [m for m in got if m.get_type() == "COMMAND_ACK" and m.command == command][0].result

    def tick(self, q, thrust: float) -> None:
        self.client.send(self.client.mav.set_attitude_target_encode(0, 1, 1, 7, list(q), 0.0, 0.0, 0.0, thrust),
                         self.api_addr)
        self._pump(lambda ms: any(m.get_type() == "LOCAL_POSITION_NED" for m in ms))

    def hover_setpoint(self):
        """PD on position (4 1/s^2, 3 1/s: omega_n 2 rad/s, zeta 0.75) to a thrust vector; level yaw."""
        s = self.sim.snapshot()
        g = self.params.gravity_m_s2
        acc = [4.0 * (h - p) - 3.0 * v for h, p, v in zip(HOVER_NED_M, s.pos_ned_m, s.vel_ned_m_s)]
        f = (acc[0], acc[1], acc[2] - g)                  # thrust per mass, NED (up is -z)
        norm = math.sqrt(sum(c * c for c in f))
        q = quat_from_thrust_dir_yaw(tuple(c / norm for c in f), 0.0)
        return q, min(max(self.hover_norm * norm / g, 0.0), 1.0)

    def take_off(self) -> None:
        for _ in range(10):
            self.tick((1.0, 0.0, 0.0, 0.0), 0.0)
        assert self.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6) == mavlink.MAV_RESULT_ACCEPTED
        assert self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
        for _ in range(SETTLE_TICKS):
            self.tick(*self.hover_setpoint())

    def error_m(self) -> float:
        return math.dist(self.sim.snapshot().pos_ned_m, HOVER_NED_M)

    # -- the fuzz ------------------------------------------------------------------------------
    def fuzz(self, seed: int, frames: int, per_tick: int = 8) -> HoverOutcome:
        """Hover while ``frames`` hostile frames arrive, ``per_tick`` a tick, alternately on the
        API and the GCS link; returns the largest distance from the hover point on the way."""
        source = HostileFrames(seed, targets=VEHICLE_INPUTS, sysid=ROGUE_SYSIDS)
        out = HoverOutcome()
        sent = 0
        while sent < frames:
            for i in range(min(per_tick, frames - sent)):
                _, frame = source.next()
                self.fuzzer.sock.sendto(frame, self.api_addr if (sent + i) % 2 == 0 else self.gcs_addr)
            sent += min(per_tick, frames - sent)
            self.fuzzer.read()
            self.tick(*self.hover_setpoint())
            out.ticks += 1
            out.max_error_m = max(out.max_error_m, self.error_m())
        out.frames = sent
        out.handler_errors = self.server.tally.handler_errors
        out.errors_logged = list(self.logged)
        out.rejected = dict(self.server.summary()["rejected"])
        return out
