"""A hostile vehicle for the ground station: the in-process lockstep fake of the ground station's
tests with seeded hostile frames slipped in between its own (tests/groundstation/fake_vehicle.py).

``fuzz_flights(seed, frames)`` flies the fake round trip again and again, each time with hostile
frames impersonating the vehicle (system 1), until ``frames`` have been sent, and returns what
happened: flights completed, aborted (with their reasons), and any exception that escaped
``flight.fly`` (there must be none).
"""

from __future__ import annotations

import collections
import random
import sys
import traceback
from dataclasses import dataclass, field
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "groundstation"))

from fake_vehicle import FakeVehicle, FakeVehicleTransport  # noqa: E402
from hostile_frames import GROUND_STATION_INPUTS, HostileFrames  # noqa: E402

from groundstation.app.flight import FlyOptions, fly  # noqa: E402
from groundstation.app.mission import mission_from_dict  # noqa: E402

MISSION = {
    "name": "hostile_vehicle",
    "vehicle": {"mass_kg": 0.154, "max_thrust_n": 4.6, "motor_time_constant_s": 0.0},
    "takeoff_altitude_m": 1.0,
    "route": {"a_ned_m": [0.0, -0.5, -1.0], "b_ned_m": [0.0, 0.5, -1.0]},
    "outbound": {"speed_m_s": 0.2},
    "hold_at_b_s": 0.5,
    "return": {"speed_m_s": 1.0, "mode": "map"},
    "map": {"lookahead_s": 0.0},
    "ready_timeout_s": 5.0,
}


class HostileVehicleTransport(FakeVehicleTransport):
    """After each datagram of the vehicle, with probability ``rate``, one to three hostile frames
    (``frames``) follow it, each in a datagram of its own."""

    def __init__(self, vehicle: FakeVehicle, frames: HostileFrames, rate: float, budget: int, seed: int):
        super().__init__(vehicle)
        self.frames = frames
        self.rate = rate
        self.budget = budget
        self.sent = 0
        self.kinds: collections.Counter = collections.Counter()
        self._rng = random.Random(seed)
        self._queued = 0

    def read(self) -> bytes:
        data = super().read()
        if not data:
            return data
        if self._queued:           # a hostile frame itself: no more after it
            self._queued -= 1
            return data
        if self.sent < self.budget and self._rng.random() < self.rate:
            for _ in range(min(self._rng.randint(1, 3), self.budget - self.sent)):
                kind, frame = self.frames.next()
                self.kinds[kind] += 1
                self.sent += 1
                self._queued += 1
                self._to_gcs.appendleft(frame)
        return data


class _Silent:
    """A display that shows nothing (the fuzzer flies hundreds of flights)."""

    def start(self) -> None: ...
    def update(self, status) -> None: ...
    def stop(self, final=None) -> None: ...


@dataclass
class FuzzOutcome:
    frames: int = 0
    flights: int = 0
    completed: int = 0
    aborted: collections.Counter = field(default_factory=collections.Counter)   # reason (first words) -> n
    escaped: list[str] = field(default_factory=list)                             # tracebacks
    kinds: collections.Counter = field(default_factory=collections.Counter)
    first_abort: str | None = None


def reason_kind(reason: str) -> str:
    """The named part of an abort reason, without its numbers (for counting)."""
    head = reason.split(":")[0]
    return "".join(c for c in head if not c.isdigit()).strip()


VEHICLE_SYSID = 1
ROGUE_SYSIDS = tuple(i for i in range(256) if i != VEHICLE_SYSID)


def fuzz_flights(seed: int, frames: int, out_dir: Path, rate: float = 0.02,
                 sysid: int | tuple[int, ...] = VEHICLE_SYSID) -> FuzzOutcome:
    mission = mission_from_dict(MISSION, "hostile_vehicle.yaml")
    source = HostileFrames(seed, targets=GROUND_STATION_INPUTS, sysid=sysid)
    out = FuzzOutcome()
    while out.frames < frames:
        vehicle = FakeVehicle(spawn_ned_m=(0.0, -0.5, 0.0), band_force_ned_n=(0.3, 0.0, 0.0))
        transport = HostileVehicleTransport(vehicle, source, rate, frames - out.frames, seed + out.flights)
        out.flights += 1
        try:
            result = fly(mission, FlyOptions(transport=transport, out_dir=out_dir / f"flight{out.flights}",
                                             dashboard=False, write_plots=False, quiet=True,
                                             display=_Silent()))
        except Exception:  # noqa: BLE001 - what the fuzzer looks for
            out.escaped.append(traceback.format_exc())
        else:
            if result.aborted:
                out.aborted[reason_kind(result.abort_reason)] += 1
                out.first_abort = out.first_abort or result.abort_reason
            else:
                out.completed += 1
        out.frames += transport.sent
        out.kinds.update(transport.kinds)
        if transport.sent == 0 and out.flights > 3:
            break   # the flights end before any frame is sent: nothing more to learn
    return out
