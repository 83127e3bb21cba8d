"""MAVLink session with one vehicle: heartbeats, the command protocol, parameters, message routing.

Sits on a ``Connection`` (``connection.py``) and is polled, never threaded: every ``poll`` reads
what has arrived, routes each message to the handlers registered for its type, sends our
HEARTBEAT once per wall-clock second and retransmits unanswered commands. A single-threaded
poll loop is deterministic, which matters in lockstep, and is fast enough for 50 Hz control.

Timeouts here are wall-clock (``clock``, monotonic seconds by default): a command is answered
by the vehicle's software, not by its simulated physics, so a paused lockstep vehicle answers
in wall time too.
"""

from __future__ import annotations

import time
from typing import Callable

from pymavlink.dialects.v20 import all as mavlink2

from groundstation.link.connection import Connection

HEARTBEAT_PERIOD_S = 1.0
"""We send our HEARTBEAT at 1 Hz (MAVLink heartbeat microservice; PX4 counts a GCS lost after 5 s)."""
COMMAND_ACK_TIMEOUT_S = 0.5
"""Wait this long (wall clock) for a COMMAND_ACK before retransmitting (MAVSDK's default)."""
COMMAND_RETRIES = 3
"""Retransmissions after the first send, each with ``confirmation`` incremented (MAVLink command protocol)."""
COMMAND_IN_PROGRESS_TIMEOUT_S = 10.0
"""After MAV_RESULT_IN_PROGRESS we stop retransmitting and wait up to this long for the final ACK."""
PARAM_TIMEOUT_S = 1.0
"""Wait this long for PARAM_VALUE after PARAM_REQUEST_READ or PARAM_SET before asking again."""
PARAM_RETRIES = 3

AUTOPILOT_COMPONENT_ID = mavlink2.MAV_COMP_ID_AUTOPILOT1  # 1

COMMANDING_TYPES = frozenset(("COMMAND_LONG", "COMMAND_INT", "SET_MODE", "SET_ATTITUDE_TARGET",
                              "SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT", "PARAM_SET"))
"""Messages by which a system commands a vehicle: seen from another system than ours, addressed to
our vehicle, they mean someone else is commanding it (``Session.other_commanders``)."""

_NOT_VEHICLE_TYPES = frozenset((mavlink2.MAV_TYPE_GCS, mavlink2.MAV_TYPE_GIMBAL, mavlink2.MAV_TYPE_ADSB,
                                mavlink2.MAV_TYPE_ONBOARD_CONTROLLER))


def command_name(command: int) -> str:
    """``MAV_CMD_...`` name of a command id, or its number."""
    entry = mavlink2.enums.get("MAV_CMD", {}).get(command)
    return entry.name if entry is not None else f"MAV_CMD {command}"


def result_name(result: int | None) -> str:
    """``MAV_RESULT_...`` name of an ACK result; None means no ACK arrived."""
    if result is None:
        return "no COMMAND_ACK"
    entry = mavlink2.enums.get("MAV_RESULT", {}).get(result)
    return entry.name if entry is not None else f"MAV_RESULT {result}"


class NoLinkError(Exception):
    """No vehicle heartbeat arrived in time (exit code 3 at the command line)."""

    def __init__(self, url: str, timeout_s: float, detail: str = ""):
        msg = f"no heartbeat from a vehicle on {url} within {timeout_s:g} s"
        super().__init__(msg + (f" ({detail})" if detail else ""))
        self.url = url
        self.timeout_s = timeout_s


class CommandError(Exception):
    """A COMMAND_LONG was refused or never acknowledged.

    ``command`` is the MAV_CMD id, ``result`` the MAV_RESULT (None: no ACK after all retries).
    """

    def __init__(self, command: int, result: int | None, detail: str = ""):
        what = "refused" if result is not None else "not acknowledged"
        msg = f"{command_name(command)} {what}: {result_name(result)}"
        super().__init__(msg + (f" ({detail})" if detail else ""))
        self.command = command
        self.result = result


class ParamError(Exception):
    """A parameter could not be read or written; the message names the parameter."""


class PendingCommand:
    """A COMMAND_LONG in flight. ``done`` once an ACK with a final result arrived or retries ran out."""

    __slots__ = ("command", "params", "target_system", "target_component", "confirmation", "deadline_s",
                 "result", "progress", "done", "in_progress", "sent_at_s")

    def __init__(self, command: int, params: tuple[float, ...], target_system: int, target_component: int):
        self.command = command
        self.params = params
        self.target_system = target_system
        self.target_component = target_component
        self.confirmation = 0
        self.deadline_s = 0.0
        self.sent_at_s = 0.0
        self.result: int | None = None
        self.progress = 0
        self.done = False
        self.in_progress = False

    @property
    def name(self) -> str:
        return command_name(self.command)

    @property
    def accepted(self) -> bool:
        return self.done and self.result == mavlink2.MAV_RESULT_ACCEPTED

    def check(self) -> None:
        """Raise CommandError unless the command finished with MAV_RESULT_ACCEPTED."""
        if not self.accepted:
            raise CommandError(self.command, self.result, "" if self.done else "still pending")


class VehicleLink:
    """What the vehicle's HEARTBEATs say (updated by the session)."""

    __slots__ = ("system_id", "component_id", "autopilot", "mav_type", "base_mode", "custom_mode",
                 "system_status", "armed", "last_heartbeat_s", "heartbeats")

    def __init__(self) -> None:
        self.system_id = 0
        self.component_id = 0
        self.autopilot = 0
        self.mav_type = 0
        self.base_mode = 0
        self.custom_mode = 0
        self.system_status = 0
        self.armed = False
        self.last_heartbeat_s: float | None = None
        self.heartbeats = 0


Handler = Callable[[object], None]


class Session:
    """One vehicle over one connection, polled from a single thread.

    Parameters
    ----------
    connection : Connection
    clock : callable returning seconds
        Wall clock for heartbeats and timeouts (monotonic); tests pass a fake.
    target_system : int or None
        The vehicle's system id; None locks onto the first vehicle HEARTBEAT.
    """

    def __init__(self, connection: Connection, *, clock: Callable[[], float] = time.monotonic,
                 target_system: int | None = None, target_component: int = AUTOPILOT_COMPONENT_ID,
                 heartbeat_period_s: float = HEARTBEAT_PERIOD_S, command_timeout_s: float = COMMAND_ACK_TIMEOUT_S,
                 command_retries: int = COMMAND_RETRIES):
        self.connection = connection
        self.mav = connection.mav
        self.clock = clock
        self.vehicle = VehicleLink()
        self.vehicle.system_id = target_system or 0
        self.vehicle.component_id = target_component
        self.heartbeat_period_s = heartbeat_period_s
        self.command_timeout_s = command_timeout_s
        self.command_retries = command_retries
        self._handlers: dict[str, list[Handler]] = {}
        self.sources: list[Connection] = []
        self._pending: list[PendingCommand] = []
        self._next_heartbeat_s = -float("inf")
        self._params: dict[str, float] = {}
        self.msg_counts: dict[str, int] = {}
        #: Systems other than ours seen commanding our vehicle: system id -> how it was seen.
        self.other_commanders: dict[int, str] = {}
        #: Called once per such system with a warning text (the flight logs and reports it).
        self.on_warning: Callable[[str], None] | None = None
        self._heartbeat_msg = self.mav.heartbeat_encode(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID,
                                                        0, 0, mavlink2.MAV_STATE_ACTIVE)

    # -- routing -------------------------------------------------------------------------------
    def on(self, msg_type: str, handler: Handler) -> None:
        """Call ``handler(msg)`` for every message of ``msg_type`` from the vehicle."""
        self._handlers.setdefault(msg_type, []).append(handler)

    def decode_only_handled(self, extra: tuple[str, ...] = ()) -> frozenset[int]:
        """Decode only the message types someone handles (plus the session's own, the commands it
        watches for from other systems, and ``extra``).

        The others are still counted and logged but cost no decoding: a PX4 API link streams
        ATTITUDE, GLOBAL_POSITION_INT, VFR_HUD, ... that the flight never reads. Returns the ids.
        """
        names = set(self._handlers) | {"HEARTBEAT", "COMMAND_ACK", "PARAM_VALUE"} | COMMANDING_TYPES | set(extra)
        ids = frozenset(getattr(mavlink2, f"MAVLINK_MSG_ID_{n}") for n in names
                        if hasattr(mavlink2, f"MAVLINK_MSG_ID_{n}"))
        self.connection.decode_ids = ids
        return ids

    def counts_by_type(self) -> dict[str, int]:
        """Messages received per type, decoded or not."""
        counts = dict(self.msg_counts)
        for msg_id, n in self.connection.skipped_by_id.items():
            cls = mavlink2.mavlink_map.get(msg_id)
            name = cls.msgname if cls is not None else f"MSG{msg_id}"
            counts[name] = counts.get(name, 0) + n
        return counts

    def poll(self, timeout_s: float = 0.0) -> int:
        """Process everything that has arrived; if nothing had, wait up to ``timeout_s`` for data.

        Also sends our HEARTBEAT when due and retransmits unanswered commands. Returns the
        number of messages processed.
        """
        self.service()
        n = self._dispatch(self.connection.receive())
        for extra in self.sources:
            self._dispatch(extra.receive())
        if n == 0 and timeout_s > 0.0:
            wait_s = min(timeout_s, max(0.0, self._next_heartbeat_s - self.clock()))
            if self.connection.wait(wait_s):
                n = self._dispatch(self.connection.receive())
            self.service()
        return n

    def add_source(self, connection: Connection) -> None:
        """A receive-only connection whose messages are handled as the vehicle's (the truth link
        of windback's physics under a firmware, which the firmware does not relay). Never
        written to; closed with the session."""
        self.sources.append(connection)

    def wait_until(self, predicate: Callable[[], bool], timeout_s: float, poll_s: float = 0.05) -> bool:
        """Poll until ``predicate()`` is true or ``timeout_s`` (wall clock) has passed."""
        deadline = self.clock() + timeout_s
        while not predicate():
            remaining = deadline - self.clock()
            if remaining <= 0.0:
                return predicate()
            self.poll(min(poll_s, remaining))
        return True

    def _dispatch(self, msgs: list) -> int:
        if not msgs:
            return 0
        handlers = self._handlers
        counts = self.msg_counts
        vehicle = self.vehicle
        for m in msgs:
            mtype = m.get_type()
            counts[mtype] = counts.get(mtype, 0) + 1
            if mtype == "HEARTBEAT":
                self._on_heartbeat(m)
            if vehicle.system_id and m._header.srcSystem != vehicle.system_id:
                if mtype in COMMANDING_TYPES:
                    self._watch_commander(m, mtype)
                continue  # another system on the same link (a second GCS, a companion)
            if mtype == "COMMAND_ACK":
                if m.target_system not in (0, self.mav.srcSystem):
                    self.note_commander(m.target_system, f"the vehicle acknowledged its {command_name(m.command)}")
                self._on_command_ack(m)
            elif mtype == "PARAM_VALUE":
                self._params[m.param_id] = m.param_value
            hs = handlers.get(mtype)
            if hs:
                for h in hs:
                    h(m)
        return len(msgs)

    # -- other systems -------------------------------------------------------------------------
    def _watch_commander(self, m, mtype: str) -> None:
        src = m._header.srcSystem
        if src == self.mav.srcSystem or getattr(m, "target_system", None) not in (0, self.vehicle.system_id):
            return
        what = command_name(m.command) if mtype in ("COMMAND_LONG", "COMMAND_INT") else mtype
        self.note_commander(src, f"it sent {what}")

    def note_commander(self, sysid: int, how: str) -> None:
        """Warn once per system that commands our vehicle besides us."""
        if sysid in self.other_commanders:
            return
        self.other_commanders[sysid] = how
        if self.on_warning is not None:
            self.on_warning(f"system {sysid} is commanding vehicle {self.vehicle.system_id} too ({how})")

    # -- heartbeat -----------------------------------------------------------------------------
    def service(self) -> None:
        """Send our HEARTBEAT if due; retransmit or expire pending commands."""
        now = self.clock()
        if now >= self._next_heartbeat_s:
            self.connection.send(self._heartbeat_msg)
            self._next_heartbeat_s = now + self.heartbeat_period_s
        if self._pending:
            self._service_commands(now)

    def _on_heartbeat(self, m) -> None:
        header = m._header
        vehicle = self.vehicle
        if not vehicle.system_id:
            if m.type in _NOT_VEHICLE_TYPES or m.autopilot == mavlink2.MAV_AUTOPILOT_INVALID:
                return
            vehicle.system_id = header.srcSystem
            vehicle.component_id = header.srcComponent
        if header.srcSystem != vehicle.system_id or header.srcComponent != vehicle.component_id:
            return
        vehicle.autopilot = m.autopilot
        vehicle.mav_type = m.type
        vehicle.base_mode = m.base_mode
        vehicle.custom_mode = m.custom_mode
        vehicle.system_status = m.system_status
        vehicle.armed = bool(m.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
        vehicle.last_heartbeat_s = self.clock()
        vehicle.heartbeats += 1

    def wait_heartbeat(self, timeout_s: float, url: str = "the link",
                       check: Callable[[], None] | None = None) -> VehicleLink:
        """Block until the vehicle's first HEARTBEAT; raise NoLinkError after ``timeout_s``.

        ``check`` is called before every poll and may raise to stop the wait (e.g. the SITL
        child process has exited)."""
        def arrived() -> bool:
            if check is not None:
                check()
            return self.vehicle.heartbeats > 0

        if not self.wait_until(arrived, timeout_s, poll_s=0.1):
            raise self.no_link_error(url, timeout_s)
        return self.vehicle

    def no_link_error(self, url: str, timeout_s: float) -> NoLinkError:
        """The NoLinkError for ``url``, with what the link did receive (helps tell a wrong port from a wrong key)."""
        stats = self.connection.stats
        detail = (f"received {stats.packets_received} other message(s)" if stats.packets_received
                  else "nothing received")
        if stats.bad_data:
            detail += f", {stats.bad_data} bad frame(s): wrong signing key?"
        return NoLinkError(url, timeout_s, detail)

    def heartbeat_age_s(self) -> float | None:
        """Wall-clock seconds since the vehicle's last HEARTBEAT (None before the first)."""
        last = self.vehicle.last_heartbeat_s
        return None if last is None else self.clock() - last

    # -- commands ------------------------------------------------------------------------------
    def start_command(self, command: int, *params: float, target_component: int | None = None) -> PendingCommand:
        """Send a COMMAND_LONG (up to seven params) and return its pending handle; ``poll`` does the rest."""
        if len(params) > 7:
            raise ValueError(f"{command_name(command)}: at most 7 params, got {len(params)}")
        p = tuple(float(x) for x in params) + (0.0,) * (7 - len(params))
        comp = self.vehicle.component_id if target_component is None else target_component
        pending = PendingCommand(command, p, self.vehicle.system_id, comp)
        self._transmit(pending, self.clock())
        self._pending.append(pending)
        return pending

    def command(self, command: int, *params: float, target_component: int | None = None,
                idle: Callable[[], None] | None = None) -> PendingCommand:
        """Send a COMMAND_LONG and block (polling) until it is acknowledged; raise CommandError if not accepted.

        ``idle`` is called between polls (e.g. to keep a setpoint stream alive).
        """
        pending = self.start_command(command, *params, target_component=target_component)
        while not pending.done:
            self.poll(0.02)
            if idle is not None:
                idle()
        pending.check()
        return pending

    def _transmit(self, pending: PendingCommand, now: float) -> None:
        p = pending.params
        self.connection.send(self.mav.command_long_encode(
            pending.target_system, pending.target_component, pending.command, pending.confirmation,
            p[0], p[1], p[2], p[3], p[4], p[5], p[6]))
        pending.sent_at_s = now
        pending.deadline_s = now + self.command_timeout_s

    def _service_commands(self, now: float) -> None:
        still = []
        for pending in self._pending:
            if pending.done:
                continue
            if now >= pending.deadline_s:
                if pending.in_progress:
                    pending.done = True  # IN_PROGRESS and then silence: give up, result stays IN_PROGRESS
                    continue
                if pending.confirmation >= self.command_retries:
                    pending.done = True
                    pending.result = None
                    continue
                pending.confirmation += 1
                self._transmit(pending, now)
            still.append(pending)
        self._pending = still

    def _on_command_ack(self, m) -> None:
        if m.target_system not in (0, self.mav.srcSystem):
            return
        for pending in self._pending:
            if pending.command == m.command and not pending.done:
                if m.result == mavlink2.MAV_RESULT_IN_PROGRESS:
                    pending.in_progress = True
                    pending.progress = m.progress
                    pending.deadline_s = self.clock() + COMMAND_IN_PROGRESS_TIMEOUT_S
                    pending.result = m.result
                else:
                    pending.result = m.result
                    pending.done = True
                return

    def set_message_interval(self, msg_id: int, rate_hz: float) -> PendingCommand:
        """Ask for ``msg_id`` at ``rate_hz`` (MAV_CMD_SET_MESSAGE_INTERVAL; interval in microseconds)."""
        interval_us = -1.0 if rate_hz <= 0 else 1e6 / rate_hz
        return self.start_command(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval_us)

    # -- parameters ----------------------------------------------------------------------------
    def read_param(self, name: str, timeout_s: float = PARAM_TIMEOUT_S, retries: int = PARAM_RETRIES) -> float:
        """Read one parameter (PARAM_REQUEST_READ -> PARAM_VALUE); raise ParamError if no answer."""
        self._params.pop(name, None)
        for _ in range(retries + 1):
            self.connection.send(self.mav.param_request_read_encode(
                self.vehicle.system_id, self.vehicle.component_id, name.encode("ascii"), -1))
            if self.wait_until(lambda: name in self._params, timeout_s):
                return float(self._params[name])
        raise ParamError(f"parameter {name}: no PARAM_VALUE after {retries + 1} request(s)")

    def read_params(self, names: tuple[str, ...] | list[str], timeout_s: float = 0.5) -> dict[str, float]:
        """Ask for several parameters at once; returns those answered within ``timeout_s`` (no error
        for the others: for optional parameters, e.g. a simulator's airframe constants)."""
        for name in names:
            self._params.pop(name, None)
            self.connection.send(self.mav.param_request_read_encode(
                self.vehicle.system_id, self.vehicle.component_id, name.encode("ascii"), -1))
        self.wait_until(lambda: all(n in self._params for n in names), timeout_s)
        return {n: float(self._params[n]) for n in names if n in self._params}

    def set_param(self, name: str, value: float, param_type: int = mavlink2.MAV_PARAM_TYPE_REAL32,
                  timeout_s: float = PARAM_TIMEOUT_S, retries: int = PARAM_RETRIES, tolerance: float = 1e-6) -> float:
        """Write one parameter (PARAM_SET, confirmed by the PARAM_VALUE echo); returns the vehicle's value.

        Values go as plain floats (the C-cast encoding ArduPilot uses; PX4 encodes integers
        bytewise, so use this for PX4 float parameters only).
        """
        for _ in range(retries + 1):
            self._params.pop(name, None)
            self.connection.send(self.mav.param_set_encode(
                self.vehicle.system_id, self.vehicle.component_id, name.encode("ascii"), float(value), param_type))
            if self.wait_until(lambda: name in self._params, timeout_s):
                got = float(self._params[name])
                if abs(got - float(value)) > tolerance * max(1.0, abs(float(value))):
                    raise ParamError(f"parameter {name}: set to {value:g}, vehicle reports {got:g} (read-only?)")
                return got
        raise ParamError(f"parameter {name}: no PARAM_VALUE echo after {retries + 1} PARAM_SET(s)")

    def send(self, msg) -> None:
        self.connection.send(msg)

    def close(self) -> None:
        self.connection.close()
