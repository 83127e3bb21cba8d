"""Seeded hostile MAVLink input: the frames a broken or malicious peer could send.

``HostileFrames(seed).frames(n)`` yields ``(kind, frame)`` pairs, the same for the same seed.
The kinds (``KINDS``) cover what issue 13 names:

- ``random_bytes``: 1..300 random bytes, often starting with a MAVLink start byte;
- ``truncated``: a valid MAVLink 2 frame cut short;
- ``bad_crc``: a valid frame with one bit flipped anywhere after the start byte;
- ``unknown_id``: a well-formed frame (valid CRC over a made-up CRC_EXTRA) of a message id
  the common dialect does not define;
- ``hostile_payload``: a frame with a valid CRC of a message the dialect defines (biased to
  the messages the receiver handles), fields drawn from NaN, +-inf, the largest and smallest
  values of their type, wrong target ids, out-of-range enum values, a zero-length quaternion.

Frames are framed here, not with pymavlink's packers, which refuse out-of-range values.
Pure: no sockets, no clock.
"""

from __future__ import annotations

import hashlib
import math
import random
import struct
from typing import Iterator, Sequence

from pymavlink.dialects.v20 import common as mavlink

KINDS = ("random_bytes", "truncated", "bad_crc", "unknown_id", "hostile_payload")

#: Float field values that break arithmetic or ranges (float32-representable).
HOSTILE_FLOATS = (math.nan, math.inf, -math.inf, 3.4e38, -3.4e38, 0.0, -0.0, 1e-45, 1e6, -1e6)

_INT_RANGES = {
    "int8_t": (-(1 << 7), (1 << 7) - 1), "uint8_t": (0, (1 << 8) - 1),
    "int16_t": (-(1 << 15), (1 << 15) - 1), "uint16_t": (0, (1 << 16) - 1),
    "int32_t": (-(1 << 31), (1 << 31) - 1), "uint32_t": (0, (1 << 32) - 1),
    "int64_t": (-(1 << 63), (1 << 63) - 1), "uint64_t": (0, (1 << 64) - 1),
    "uint8_t_mavlink_version": (0, 255),
}

#: Messages a vehicle handles (the SITL's handlers) and messages a ground station reads.
VEHICLE_INPUTS = (
    "SET_ATTITUDE_TARGET", "COMMAND_LONG", "COMMAND_INT", "PARAM_REQUEST_LIST", "PARAM_REQUEST_READ",
    "PARAM_SET", "FILE_TRANSFER_PROTOCOL", "MISSION_REQUEST_LIST", "MISSION_COUNT", "MISSION_CLEAR_ALL",
    "MISSION_REQUEST_INT", "MISSION_REQUEST", "TIMESYNC", "PING", "REQUEST_DATA_STREAM", "SET_MODE", "HEARTBEAT",
)
GROUND_STATION_INPUTS = (
    "HEARTBEAT", "ATTITUDE_QUATERNION", "ATTITUDE", "LOCAL_POSITION_NED", "HIGHRES_IMU", "ATTITUDE_TARGET",
    "ACTUATOR_OUTPUT_STATUS", "SYS_STATUS", "EXTENDED_SYS_STATE", "DEBUG_VECT", "COMMAND_ACK", "STATUSTEXT",
    "PARAM_VALUE", "TIMESYNC", "AUTOPILOT_VERSION", "MESSAGE_INTERVAL", "HOME_POSITION", "RADIO_STATUS",
    "SET_ATTITUDE_TARGET", "COMMAND_LONG",
)

#: Commands the SITL implements (a hostile COMMAND_* names one of these half of the time).
VEHICLE_COMMANDS = (400, 176, 21, 511, 510, 512, 520, 519, 410)

_MESSAGES = {cls.msgname: cls for cls in mavlink.mavlink_map.values()}
_UNKNOWN_IDS = [i for i in range(0, 1 << 12) if i not in mavlink.mavlink_map] + [(1 << 24) - 1, 70_000]


def crc_x25(data: bytes) -> int:
    """CRC-16/MCRF4XX as MAVLink uses it."""
    return mavlink.x25crc(data).crc


def frame_v2(msg_id: int, crc_extra: int, payload: bytes, seq: int = 0, sysid: int = 1, compid: int = 1,
             key: bytes | None = None, link_id: int = 0, timestamp: int = 0) -> bytes:
    """A MAVLink 2 frame of ``payload`` (trailing zeros trimmed as the protocol does), signed
    with ``key`` at ``timestamp`` (10 us units since 2015) when a key is given."""
    payload = payload.rstrip(b"\0") or payload[:1]
    flags = 1 if key is not None else 0
    head = struct.pack("<BBBBBBBHB", 0xFD, len(payload), flags, 0, seq & 0xFF, sysid & 0xFF, compid & 0xFF,
                       msg_id & 0xFFFF, (msg_id >> 16) & 0xFF)
    body = head + payload
    frame = body + struct.pack("<H", crc_x25(body[1:] + bytes((crc_extra,))))
    if key is not None:
        frame += struct.pack("<BQ", link_id, timestamp)[:7]
        frame += hashlib.sha256(key + frame).digest()[:6]
    return frame


class HostileFrames:
    """A seeded source of hostile frames.

    Parameters
    ----------
    seed : int
        Same seed, same frames.
    targets : sequence of message names
        The messages ``hostile_payload`` picks three times in four (the rest: any message).
    target_system : int
        The system id the receiver answers to; hostile frames aim at it, at 0 (broadcast) or at
        a wrong id.
    sysid : int | sequence of int | None
        Source system id of the frames: one id (impersonating that system), ids to draw from per
        frame, or None (any id, as several rogue senders).
    kinds : sequence of str
        Which of ``KINDS`` to produce (equally often).
    """

    def __init__(self, seed: int, targets: Sequence[str] = VEHICLE_INPUTS, target_system: int = 1,
                 sysid: int | Sequence[int] | None = None, kinds: Sequence[str] = KINDS) -> None:
        unknown = set(kinds) - set(KINDS)
        if unknown:
            raise ValueError(f"HostileFrames: unknown kinds {sorted(unknown)}")
        self.rng = random.Random(seed)
        self.targets = [_MESSAGES[name] for name in targets]
        self.target_system = target_system
        self.sysids = list(range(256)) if sysid is None else [sysid] if isinstance(sysid, int) else list(sysid)
        self.kinds = tuple(kinds)
        self.seq = 0
        self._all = list(mavlink.mavlink_map.values())

    def frames(self, n: int) -> Iterator[tuple[str, bytes]]:
        for _ in range(n):
            yield self.next()

    def next(self) -> tuple[str, bytes]:
        kind = self.rng.choice(self.kinds)
        return kind, getattr(self, "_" + kind)()

    # -- kinds ---------------------------------------------------------------------------------
    def _random_bytes(self) -> bytes:
        r = self.rng
        data = bytes(r.getrandbits(8) for _ in range(r.randint(1, 300)))
        if r.random() < 0.5:
            data = bytes((r.choice((0xFD, 0xFE)),)) + data
        return data

    def _truncated(self) -> bytes:
        frame = self._hostile_payload()
        return frame[:self.rng.randint(1, len(frame) - 1)]

    def _bad_crc(self) -> bytes:
        frame = bytearray(self._hostile_payload())
        bit = self.rng.randrange(8, len(frame) * 8)
        frame[bit // 8] ^= 1 << (bit % 8)
        return bytes(frame)

    def _unknown_id(self) -> bytes:
        r = self.rng
        payload = bytes(r.getrandbits(8) for _ in range(r.randint(1, 255)))
        return self._frame(r.choice(_UNKNOWN_IDS), r.getrandbits(8), payload)

    def _hostile_payload(self) -> bytes:
        r = self.rng
        cls = r.choice(self.targets) if r.random() < 0.75 else r.choice(self._all)
        return self._frame(cls.id, cls.crc_extra, self.payload(cls))

    # -- building ------------------------------------------------------------------------------
    def payload(self, cls: type) -> bytes:
        """A packed payload of message class ``cls`` with hostile field values."""
        values = []
        for k, name in enumerate(cls.ordered_fieldnames):   # array_lengths is in wire order
            ftype, length = cls.fieldtypes[cls.fieldnames.index(name)], cls.array_lengths[k]
            if ftype == "char":
                values.append(bytes(self.rng.getrandbits(8) for _ in range(max(length, 1))))
            elif length:
                values.extend(self._value(name, ftype, cls) for _ in range(length))
            else:
                values.append(self._value(name, ftype, cls))
        if cls.msgname in ("SET_ATTITUDE_TARGET", "ATTITUDE_QUATERNION", "ATTITUDE_TARGET") and self.rng.random() < 0.2:
            values = self._zero_quaternion(cls, values)
        return struct.pack(cls.unpacker.format, *values)

    def _zero_quaternion(self, cls: type, values: list) -> list:
        """Zero every quaternion component (``q`` array, or ``q1..q4``) in the packed order."""
        out, k = [], 0
        for j, name in enumerate(cls.ordered_fieldnames):
            length = cls.array_lengths[j]
            n = length if cls.fieldtypes[cls.fieldnames.index(name)] != "char" and length else 1
            chunk = values[k:k + n]
            if name in ("q", "q1", "q2", "q3", "q4"):
                chunk = [0.0] * n
            out.extend(chunk)
            k += n
        return out

    def _value(self, name: str, ftype: str, cls: type) -> float | int:
        r = self.rng
        if ftype in ("float", "double"):
            if r.random() < 0.6:
                return r.choice(HOSTILE_FLOATS)
            return r.uniform(-2.0, 2.0)
        lo, hi = _INT_RANGES[ftype]
        if name == "target_system":
            return r.choice((0, self.target_system, self.target_system, r.randint(lo, hi)))
        if name == "target_component":
            return r.choice((0, 1, r.randint(lo, hi)))
        if name == "command" and cls.msgname in ("COMMAND_LONG", "COMMAND_INT") and r.random() < 0.5:
            return r.choice(VEHICLE_COMMANDS)
        if name in cls.fieldenums_by_name and r.random() < 0.5:
            return r.choice((lo, hi, r.randint(lo, hi)))        # mostly out of the enum's range
        return r.choice((lo, hi, 0, 1, r.randint(lo, hi)))

    def _frame(self, msg_id: int, crc_extra: int, payload: bytes) -> bytes:
        r = self.rng
        self.seq = (self.seq + 1) & 0xFF
        sysid = self.sysids[0] if len(self.sysids) == 1 else r.choice(self.sysids)
        return frame_v2(msg_id, crc_extra, payload, seq=self.seq, sysid=sysid, compid=r.randint(0, 255))
