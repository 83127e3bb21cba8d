"""The MAVLink parameter protocol over the simulator's parameters.

PARAM_REQUEST_LIST answers every parameter as PARAM_VALUE; PARAM_REQUEST_READ answers one,
by name (param_index -1) or by index; PARAM_SET writes through ``Simulator.set_param`` and
echoes PARAM_VALUE with the value now in force (the old one when refused, e.g. read-only
vehicle constants, plus a STATUSTEXT saying why). All values are MAV_PARAM_TYPE_REAL32.
Indices follow the sorted parameter names, so they are stable for a vehicle build.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

#: MAVLink parameter ids are at most 16 characters.
PARAM_ID_LEN = 16
PARAM_TYPE = mavlink.MAV_PARAM_TYPE_REAL32


@dataclass(frozen=True)
class ParamReply:
    """One PARAM_VALUE to send."""

    name: str
    value: float
    index: int
    count: int


@dataclass(frozen=True)
class SetResult:
    """Outcome of a PARAM_SET: the echo to send (None for an unknown name) and, when the
    write was refused, the reason for a STATUSTEXT."""

    reply: ParamReply | None
    refused_reason: str | None


class ParamTable:
    """Index/name view of ``simulator.param_values`` with the protocol's three requests."""

    def __init__(self, simulator: Any) -> None:
        self.sim = simulator
        names = sorted(simulator.param_values)
        too_long = [n for n in names if len(n) > PARAM_ID_LEN]
        if too_long:
            raise ValueError(f"parameter names longer than {PARAM_ID_LEN} characters: {too_long}")
        self.names: list[str] = names
        self._index = {n: i for i, n in enumerate(names)}

    @property
    def count(self) -> int:
        return len(self.names)

    def _reply(self, name: str) -> ParamReply:
        return ParamReply(name, float(self.sim.param_values[name]), self._index[name], len(self.names))

    def all(self) -> list[ParamReply]:
        """PARAM_REQUEST_LIST: every parameter, in index order."""
        values = self.sim.param_values
        n = len(self.names)
        return [ParamReply(name, float(values[name]), i, n) for i, name in enumerate(self.names)]

    def read(self, name: str, index: int) -> ParamReply | None:
        """PARAM_REQUEST_READ: by ``index`` when it is >= 0, else by ``name``; None if unknown."""
        if index >= 0:
            if index >= len(self.names):
                return None
            return self._reply(self.names[index])
        if name in self._index:
            return self._reply(name)
        return None

    def set(self, name: str, value: float) -> SetResult:
        """PARAM_SET: write through the simulator; echo the value in force either way."""
        if name not in self._index:
            return SetResult(None, f"param {name!r} unknown")
        if not math.isfinite(value):
            return SetResult(self._reply(name), f"param {name}: value not finite")
        outcome = self.sim.set_param(name, float(value))
        if outcome.accepted:
            return SetResult(self._reply(name), None)
        return SetResult(self._reply(name), outcome.reason or f"param {name} refused")


def param_value_message(mav: mavlink.MAVLink, r: ParamReply) -> mavlink.MAVLink_param_value_message:
    """The PARAM_VALUE message object for one reply."""
    return mav.param_value_encode(r.name.encode("ascii"), r.value, PARAM_TYPE, r.count, r.index)
