"""The vehicle's MAVLink side: runs the simulator's 500 Hz steps, streams telemetry on each
link, and answers commands, setpoints, parameters and the small services clients probe.

One process, one thread. Between steps the server receives from both links and handles
each message in arrival order; no handler exception ever leaves the loop (it is counted).
In real time the steps are paced by ``clock.RealTimePacer``; in lockstep each
SET_ATTITUDE_TARGET on the API link advances the simulation LOCKSTEP_STEPS_PER_SETPOINT
steps and the streams that fell due are then sent as one bundle, LOCAL_POSITION_NED last.

With a radio link (``radio.RadioConfig``, ``sitl --link-*``) every datagram each way is lost or
held for its delay: on the wall clock in real time; in lockstep on the vehicle's clock, where a
setpoint's arrival lets the vehicle run until the next LOCAL_POSITION_NED reaches the ground
station (docs/wire.md "Radio link").
"""

from __future__ import annotations

import math
import select
import socket
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Callable

from pymavlink.dialects.v20 import common as mavlink

from sitl_vehicle.wire.clock import LOCKSTEP_STEPS_PER_SETPOINT, RealTimePacer, WallTimer
from sitl_vehicle.wire.geo import LocalProjection
from sitl_vehicle.wire.link import Link
from sitl_vehicle.wire.params_protocol import ParamTable, param_value_message
from sitl_vehicle.wire.radio import (DOWNLINK, UPLINK, VEHICLE_CLOCK, WALL_CLOCK, DelayQueue, RadioChannel,
                                     RadioConfig, frame_msg_ids)
from sitl_vehicle.wire.setpoint import (IGNORE_ATTITUDE, AttitudeSetpoint, SetpointRejected,
                                        parse_set_attitude_target)
from sitl_vehicle.wire import streams as st

M = mavlink

#: Shortest simulated time between two STATUSTEXTs about the same kind of rejected input (s).
REJECT_TEXT_INTERVAL_S = 1.0

#: MAV_CMD_COMPONENT_ARM_DISARM param2 magic number that forces arming/disarming (PX4, ArduPilot).
FORCE_ARM_MAGIC = 21196

#: AUTOPILOT_VERSION.capabilities (MAV_PROTOCOL_CAPABILITY_*).
CAPABILITIES = (M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2)

#: AUTOPILOT_VERSION.flight_sw_version, PX4 encoding (major << 24 | minor << 16 | patch << 8 | 0xFF release).
FLIGHT_SW_VERSION = (0 << 24) | (1 << 16) | (0 << 8) | 0xFF

#: AUTOPILOT_VERSION.uid: "windback" in ASCII, fixed so that runs are reproducible.
VEHICLE_UID = int.from_bytes(b"windback", "big")

# MAVLink FTP opcodes and NAK error codes (mavlink.io/en/services/ftp.html).
FTP_OP_TERMINATE_SESSION = 1
FTP_OP_RESET_SESSIONS = 2
FTP_OP_OPEN_FILE_RO = 4
FTP_OP_ACK = 128
FTP_OP_NAK = 129
FTP_ERR_UNKNOWN_COMMAND = 7
FTP_ERR_FILE_NOT_FOUND = 10

# PX4 main modes (custom_mode main) the server needs to name.
PX4_MAIN_OFFBOARD = 6

#: What another system may still do while one flies the vehicle in OFFBOARD (``VehicleServer``'s
#: ``allow_other_senders`` off): read. Setpoints, mode, arming, landing, parameter writes and stream
#: rates (SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM: the flying ground station's telemetry) are refused.
READ_ONLY_COMMANDS = frozenset((M.MAV_CMD_REQUEST_MESSAGE, M.MAV_CMD_GET_MESSAGE_INTERVAL,
                                M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, M.MAV_CMD_REQUEST_PROTOCOL_VERSION,
                                M.MAV_CMD_GET_HOME_POSITION))
CONTROL_MSG_IDS = frozenset((M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET, M.MAVLINK_MSG_ID_COMMAND_LONG,
                             M.MAVLINK_MSG_ID_COMMAND_INT, M.MAVLINK_MSG_ID_SET_MODE, M.MAVLINK_MSG_ID_PARAM_SET,
                             M.MAVLINK_MSG_ID_REQUEST_DATA_STREAM))

#: HEARTBEAT intervals SET_MESSAGE_INTERVAL may set (us): 50 Hz at most, 1 Hz at least. Every client
#: on a link depends on it (MAVLink's heartbeat microservice: 1 Hz; a ground station counts a
#: vehicle lost after a few missed ones): the fuzzer turned it off (-1) and up to a flood of 8 kHz.
HEARTBEAT_INTERVAL_US = (20_000, 1_000_000)

#: Lockstep with a radio link: the longest a setpoint lets the vehicle run while no new
#: LOCAL_POSITION_NED gets through (s of vehicle time). Twice the default COM_OF_LOSS_T: a link
#: that loses that much has long since tripped the offboard-loss failsafe.
LOCKSTEP_MAX_RUN_S = 1.0


@dataclass
class RadioSide:
    """One link's radio: a channel each way and the datagrams held on each clock.

    Uplink items are ``(sender, messages, good)``, downlink items ``(datagram, peer, lpn_us)``
    (lpn_us: the vehicle time at which a datagram carrying LOCAL_POSITION_NED was sent, else None).
    Vehicle-clock queues hold integer microseconds of simulated time, wall queues seconds of
    ``now()``.
    """

    up: RadioChannel
    down: RadioChannel
    up_vehicle: DelayQueue = field(default_factory=DelayQueue)
    up_wall: DelayQueue = field(default_factory=DelayQueue)
    down_vehicle: DelayQueue = field(default_factory=DelayQueue)
    down_wall: DelayQueue = field(default_factory=DelayQueue)
    newest_lpn_us: int = -1      # send time of the newest LOCAL_POSITION_NED delivered so far


@dataclass
class Endpoint:
    """A link together with its stream schedule and wall-clock heartbeat."""

    role: str
    link: Link
    schedule: st.StreamSchedule
    heartbeat: WallTimer
    radio: RadioSide | None = None


@dataclass
class Tally:
    """What the server counts for the exit summary."""

    rejected: Counter = field(default_factory=Counter)   # reason kind -> count
    ignored: Counter = field(default_factory=Counter)    # messages not for us / not handled
    handler_errors: int = 0
    sim_step_s: float = 0.0      # wall time spent in Simulator.step
    wire_step_s: float = 0.0     # wall time spent building/queuing streams after steps
    flush_s: float = 0.0         # wall time spent packing datagrams and sending
    advances: int = 0            # lockstep advances (20 ms ticks)


class VehicleServer:
    """MAVLink server around one Simulator.

    Parameters
    ----------
    sim : Simulator (the facade in ``sitl_vehicle.simulator``; anything with its interface).
    api, gcs : the two links (gcs may be None).
    projection : geodetic frame of the local NED origin (home).
    lockstep : advance only on SET_ATTITUDE_TARGET from the API link.
    now : monotonic wall clock (s), injectable for tests.
    radio : the radio link's loss and delay (None or a perfect link: datagrams go straight through).
    seed : seed of the radio link's random streams (the vehicle's ``--seed``).
    allow_other_senders : while one system flies the vehicle in OFFBOARD, accept setpoints and
        commands from other systems too (PX4's behaviour; ``sitl --allow-other-senders``). Off:
        they are refused, counted and announced (docs/wire.md "A second sender").
    """

    def __init__(self, sim: Any, api: Link, gcs: Link | None, projection: LocalProjection,
                 lockstep: bool = False, now: Callable[[], float] = time.monotonic,
                 log: Callable[[str], None] | None = None, radio: RadioConfig | None = None,
                 seed: int = 0, allow_other_senders: bool = False) -> None:
        self.sim = sim
        self.allow_other_senders = allow_other_senders
        #: The system whose DO_SET_MODE put the vehicle in OFFBOARD (None: nobody flies it offboard).
        self.controller_sysid: int | None = None
        self._sender_sysid: int | None = None    # source system of the message being handled
        self.lockstep = lockstep
        self.now = now
        self.log = log or (lambda text: print(text, file=sys.stderr, flush=True))
        self.ctx = st.StreamContext(projection)
        self.step_us = int(round(sim.DT_S * 1e6))
        self.t_us = int(round(getattr(sim, "t_s", 0.0) * 1e6))
        self.steps = 0
        self.endpoints: list[Endpoint] = []
        for role, link in (("api", api), ("gcs", gcs)):
            if link is not None:
                hz = st.HEARTBEAT.api_hz if role == "api" else st.HEARTBEAT.gcs_hz
                self.endpoints.append(Endpoint(role, link, st.StreamSchedule(role), WallTimer(1.0 / hz, now)))
        self.radio = radio if radio is not None and radio.active else None
        self._vehicle_clock_started = False     # lockstep + radio: the first API setpoint has arrived
        self._credited_stamp_ms: int | None = None  # time_boot_ms of the last setpoint that advanced lockstep
        if self.radio is not None:
            for index, ep in enumerate(self.endpoints):
                ep.radio = RadioSide(RadioChannel(self.radio, seed, index, UPLINK),
                                     RadioChannel(self.radio, seed, index, DOWNLINK))
                ep.link.outgoing = (lambda data, peer, ep=ep: self._radio_submit(ep, data, peer))
        self.params = ParamTable(sim)
        self.last_setpoint: AttitudeSetpoint | None = None
        self.tally = Tally()
        self.pacer: RealTimePacer | None = None
        self._stop = False
        self._wake: socket.socket | None = None
        self._reject_text_t_us: dict[str, int] = {}
        self._statustext_id = 0
        self._boot_wall_s = now()
        self._handlers = {
            M.MAVLINK_MSG_ID_HEARTBEAT: None,
            M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET: self._on_set_attitude_target,
            M.MAVLINK_MSG_ID_COMMAND_LONG: self._on_command_long,
            M.MAVLINK_MSG_ID_COMMAND_INT: self._on_command_int,
            M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: self._on_param_request_list,
            M.MAVLINK_MSG_ID_PARAM_REQUEST_READ: self._on_param_request_read,
            M.MAVLINK_MSG_ID_PARAM_SET: self._on_param_set,
            M.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL: self._on_ftp,
            M.MAVLINK_MSG_ID_MISSION_REQUEST_LIST: self._on_mission_request_list,
            M.MAVLINK_MSG_ID_MISSION_COUNT: self._on_mission_upload,
            M.MAVLINK_MSG_ID_MISSION_CLEAR_ALL: self._on_mission_clear_all,
            M.MAVLINK_MSG_ID_MISSION_REQUEST_INT: self._on_mission_request_item,
            M.MAVLINK_MSG_ID_MISSION_REQUEST: self._on_mission_request_item,
            M.MAVLINK_MSG_ID_TIMESYNC: self._on_timesync,
            M.MAVLINK_MSG_ID_PING: self._on_ping,
            M.MAVLINK_MSG_ID_REQUEST_DATA_STREAM: self._on_request_data_stream,
            M.MAVLINK_MSG_ID_SET_MODE: self._on_set_mode,
        }
        self._commands: dict[int, Callable[[Endpoint, tuple[float, ...]], tuple[int, str | None, list]]] = {
            M.MAV_CMD_COMPONENT_ARM_DISARM: self._cmd_arm_disarm,
            M.MAV_CMD_DO_SET_MODE: self._cmd_do_set_mode,
            M.MAV_CMD_NAV_LAND: self._cmd_nav_land,
            M.MAV_CMD_SET_MESSAGE_INTERVAL: self._cmd_set_message_interval,
            M.MAV_CMD_GET_MESSAGE_INTERVAL: self._cmd_get_message_interval,
            M.MAV_CMD_REQUEST_MESSAGE: self._cmd_request_message,
            M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._cmd_request_autopilot_capabilities,
            M.MAV_CMD_REQUEST_PROTOCOL_VERSION: self._cmd_request_protocol_version,
            M.MAV_CMD_GET_HOME_POSITION: self._cmd_get_home_position,
        }

    # == loop ===================================================================================
    def set_wakeup_socket(self, sock: socket.socket) -> None:
        """A socket whose readability interrupts the wait (signal.set_wakeup_fd's other end)."""
        self._wake = sock

    def stop(self) -> None:
        self._stop = True

    def run(self) -> None:
        """Run until ``stop()``: lockstep or real time."""
        if self.lockstep:
            while not self._stop:
                self.poll(min(0.5, self._heartbeat_wait_s(), self._radio_wait_s()))
                if self.radio is not None:
                    self.radio_release_due()
                self.send_heartbeats()
            return
        pacer = self.pacer = RealTimePacer(self.sim.DT_S, self.now)
        while not self._stop:
            wait = pacer.wait_s()
            if wait > 0.0:
                self.poll(min(wait, self._heartbeat_wait_s(), self._radio_wait_s()))
                if self.radio is not None:
                    self.radio_release_due()
                self.send_heartbeats()
                continue
            pacer.begin_step()
            self.step()
            self.flush()
            if self.radio is not None:
                self.radio_release_due()
            self.send_heartbeats()
            if pacer.wait_s() <= 0.0:   # behind: still take input between steps
                self.poll(0.0)

    def _heartbeat_wait_s(self) -> float:
        return max(0.0, min((ep.heartbeat.wait_s() for ep in self.endpoints), default=1.0))

    def poll(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` for input, then handle everything that arrived."""
        socks: list[Any] = [ep.link.sock for ep in self.endpoints]
        if self._wake is not None:
            socks.append(self._wake)
        try:
            readable, _, _ = select.select(socks, [], [], max(0.0, timeout_s))
        except InterruptedError:  # pragma: no cover - PEP 475 retries; kept for safety
            return
        for ep in self.endpoints:
            if ep.link.sock in readable:
                self.receive(ep)
        if self._wake is not None and self._wake in readable:
            try:
                self._wake.recv(4096)
            except OSError:
                pass

    def receive(self, ep: Endpoint) -> None:
        """Handle every message pending on one link, then send the answers."""
        if self.radio is not None:
            self._radio_receive(ep)
            return
        for msg in ep.link.receive():
            self.dispatch(ep, msg)
        self.flush()

    def dispatch(self, ep: Endpoint, msg: Any) -> None:
        """Handle one decoded message; exceptions are counted, never raised."""
        try:
            msg_id = msg.get_msgId()
            if msg_id not in self._handlers:
                self.tally.ignored[msg.get_type()] += 1
                return
            if self._from_other_system(msg):
                self._refuse_other_system(ep, msg)
                return
            self._sender_sysid = msg.get_srcSystem()
            handler = self._handlers[msg_id]
            if handler is not None:
                handler(ep, msg)
        except Exception as exc:  # a handler bug must not stop the vehicle
            self.tally.handler_errors += 1
            if self.tally.handler_errors <= 5:
                self.log(f"sitl: error handling {msg.get_type()} on {ep.role} link: {exc!r}")

    # == a second sender =========================================================================
    def _from_other_system(self, msg: Any) -> bool:
        """Whether ``msg`` is a setpoint or a command from another system than the one flying the
        vehicle in OFFBOARD (and others are not allowed). The hold ends when the vehicle leaves
        OFFBOARD (a failsafe, a landing, a disarm)."""
        if self.controller_sysid is None or self.allow_other_senders:
            return False
        msg_id = msg.get_msgId()
        if msg_id not in CONTROL_MSG_IDS or msg.get_srcSystem() == self.controller_sysid:
            return False
        if msg_id in (M.MAVLINK_MSG_ID_COMMAND_LONG, M.MAVLINK_MSG_ID_COMMAND_INT) and msg.command in READ_ONLY_COMMANDS:
            return False
        if (self.sim.snapshot().custom_mode >> 16) & 0xFF != PX4_MAIN_OFFBOARD:
            self.controller_sysid = None
            return False
        return True

    def _refuse_other_system(self, ep: Endpoint, msg: Any) -> None:
        src = msg.get_srcSystem()
        what = "setpoint" if msg.get_msgId() == M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET else msg.get_type()
        self._reject("other_sender", f"{what} from system {src} refused: system {self.controller_sysid} "
                                     "flies this vehicle in OFFBOARD")
        if msg.get_msgId() in (M.MAVLINK_MSG_ID_COMMAND_LONG, M.MAVLINK_MSG_ID_COMMAND_INT):
            if msg.target_system in (0, ep.link.system_id):
                ep.link.send(ep.link.mav.command_ack_encode(msg.command, M.MAV_RESULT_DENIED, 0, 0, src,
                                                            msg.get_srcComponent()))

    # == simulation steps and streams ===========================================================
    def step(self) -> None:
        """One simulator step, then queue the STATUSTEXTs and the streams that fell due."""
        t0 = time.perf_counter()
        self.sim.step()
        t1 = time.perf_counter()
        self.steps += 1
        t_us = self.t_us = self.t_us + self.step_us
        texts = self.sim.pop_status_texts()
        if texts:
            for severity, text in texts:
                self.queue_statustext(severity, text)
        snap = None
        built: dict[int, bytes] = {}
        for ep in self.endpoints:
            sched = ep.schedule
            if t_us < sched.next_any_us:
                continue
            due = sched.due(t_us)
            if not due:
                continue
            if snap is None:
                snap = self.sim.snapshot()
            streams = sched.streams
            link = ep.link
            for i in due:
                sd = streams[i]
                payload = built.get(i)
                if payload is None:
                    payload = built[i] = sd.build(snap, t_us, self.ctx)
                link.queue_payload(sd.msg_id, sd.crc_extra, payload, sd.last)
        t2 = time.perf_counter()
        self.tally.sim_step_s += t1 - t0
        self.tally.wire_step_s += t2 - t1

    def advance(self, n_steps: int) -> None:
        """Run ``n_steps`` steps and send what fell due as one bundle per link (lockstep tick)."""
        for _ in range(n_steps):
            self.step()
        self.tally.advances += 1
        self.flush()

    def flush(self) -> None:
        t0 = time.perf_counter()
        for ep in self.endpoints:
            ep.link.flush()
        self.tally.flush_s += time.perf_counter() - t0

    def send_heartbeats(self) -> None:
        """HEARTBEAT on each link whose wall-clock period elapsed."""
        snap = None
        for ep in self.endpoints:
            if ep.heartbeat.due():
                if snap is None:
                    snap = self.sim.snapshot()
                hb = st.HEARTBEAT
                payload = hb.build(snap, self.t_us, self.ctx)
                if self.radio is not None:   # a datagram of its own, past a half-built lockstep bundle
                    ep.link.transmit(ep.link.pack_payload(hb.msg_id, hb.crc_extra, payload))
                    continue
                ep.link.queue_payload(hb.msg_id, hb.crc_extra, payload)
                ep.link.flush()

    # == radio link ==============================================================================
    def _on_vehicle_clock(self, kind: int) -> bool:
        """Whether a datagram whose first message is ``kind`` is delayed on the vehicle's clock (lockstep,
        once the first API setpoint started it; HEARTBEAT follows the wall clock) or on the wall clock."""
        return self.lockstep and self._vehicle_clock_started and kind != M.MAVLINK_MSG_ID_HEARTBEAT

    @property
    def _hold_answers(self) -> bool:
        """Lockstep with a radio link, once the vehicle's clock runs: everything leaves in the 20 ms
        tick bundles (answers included), so that datagrams and their fates do not depend on when the
        wall clock let a message in."""
        return self.radio is not None and self.lockstep and self._vehicle_clock_started

    def _credit_setpoint(self, msg: Any) -> bool:
        """Whether this API setpoint advances a lockstep vehicle: not when it carries the same
        non-zero ``time_boot_ms`` as the last one that did. A ground station resends its last
        setpoint when telemetry is late on the wall clock (``VehicleClock``'s kick); on a loaded
        machine the vehicle is merely slow, and advancing on the resend too would run it a tick
        ahead of the ground station and break the flight's determinism. A client that stamps
        every setpoint 0 advances on each, as before."""
        stamp = int(msg.time_boot_ms)
        if stamp != 0 and stamp == self._credited_stamp_ms:
            self.tally.ignored["SET_ATTITUDE_TARGET resent (lockstep: no advance)"] += 1
            return False
        self._credited_stamp_ms = stamp
        return True

    def _is_setpoint_input(self, ep: Endpoint, msg: Any) -> bool:
        """A SET_ATTITUDE_TARGET for us: what advances a lockstep vehicle (valid or not)."""
        return (msg.get_msgId() == M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET
                and msg.target_system in (0, ep.link.system_id)
                and msg.target_component in (0, ep.link.component_id)
                and not self._from_other_system(msg))

    def _radio_receive(self, ep: Endpoint) -> None:
        """Every datagram that arrived on one link meets its fate: lost, or held for its delay; a
        setpoint arriving on the API link in lockstep runs the vehicle (``run_until_delivery``)."""
        r = ep.radio
        for addr, msgs, good in ep.link.receive_datagrams():
            kind = msgs[0].get_msgId() if msgs else -1
            credit = (self.lockstep and ep.role == "api"
                      and any(self._is_setpoint_input(ep, m) and self._credit_setpoint(m) for m in msgs))
            if credit:
                self._vehicle_clock_started = True
            vehicle_clock = self._on_vehicle_clock(kind)
            delay_s = r.up.fate(kind, VEHICLE_CLOCK if vehicle_clock else WALL_CLOCK)
            if delay_s is not None:
                item = (addr, msgs, good)
                if vehicle_clock:
                    r.up_vehicle.push(self.t_us + int(round(delay_s * 1e6)), item)
                else:
                    r.up_wall.push(self.now() + delay_s, item)
            if credit:
                self.run_until_delivery()
        self.radio_release_due()

    def _deliver_up(self, ep: Endpoint, item: tuple) -> None:
        addr, msgs, good = item
        if good:
            ep.link.learn_peer(addr)
        for msg in msgs:
            self.dispatch(ep, msg)

    def _radio_submit(self, ep: Endpoint, data: bytes, peer: tuple[str, int]) -> None:
        """A datagram the link would send: lost, or held for its delay (``Link.outgoing``)."""
        r = ep.radio
        ids = frame_msg_ids(data)
        kind = ids[0] if ids else -1
        vehicle_clock = self._on_vehicle_clock(kind)
        delay_s = r.down.fate(kind, VEHICLE_CLOCK if vehicle_clock else WALL_CLOCK)
        if delay_s is None:
            return
        item = (data, peer, self.t_us if M.MAVLINK_MSG_ID_LOCAL_POSITION_NED in ids else None)
        if vehicle_clock:
            r.down_vehicle.push(self.t_us + int(round(delay_s * 1e6)), item)
            due = r.down_vehicle.pop_due(self.t_us)
        else:
            now = self.now()
            r.down_wall.push(now + delay_s, item)
            due = r.down_wall.pop_due(now)
        for it in due:
            self._transmit(ep, it)

    def _transmit(self, ep: Endpoint, item: tuple) -> None:
        data, peer, lpn_us = item
        ep.link.send_datagram(data, peer)
        if lpn_us is not None and lpn_us > ep.radio.newest_lpn_us:
            ep.radio.newest_lpn_us = lpn_us

    def _release_vehicle_clock(self, uplink: bool) -> None:
        t_us = self.t_us
        for ep in self.endpoints:
            r = ep.radio
            if uplink:
                for item in r.up_vehicle.pop_due(t_us):
                    self._deliver_up(ep, item)
            else:
                for item in r.down_vehicle.pop_due(t_us):
                    self._transmit(ep, item)

    def radio_release_due(self) -> None:
        """Deliver what is due: wall-clock datagrams at ``now()``, vehicle-clock ones at the current
        vehicle time (in lockstep, while paused: those that arrived with no delay); then send the
        answers (one datagram per delivered datagram, so that how the wall clock bunched the requests
        does not change how many datagrams there are) unless they wait for the next tick bundle."""
        now = self.now()
        hold = self._hold_answers
        for ep in self.endpoints:
            r = ep.radio
            due = r.up_wall.pop_due(now)
            if self.lockstep:
                due += r.up_vehicle.pop_due(self.t_us)
            for item in due:
                self._deliver_up(ep, item)
                if not hold:
                    self.flush()
        for ep in self.endpoints:
            r = ep.radio
            for item in r.down_wall.pop_due(now):
                self._transmit(ep, item)
            if self.lockstep:
                for item in r.down_vehicle.pop_due(self.t_us):
                    self._transmit(ep, item)

    def _radio_wait_s(self) -> float:
        """Wall time until the next wall-clock datagram is due (1 s if none)."""
        if self.radio is None:
            return 1.0
        nxt = [t for ep in self.endpoints for t in (ep.radio.up_wall.next_release(), ep.radio.down_wall.next_release())
               if t is not None]
        return max(0.0, min(nxt) - self.now()) if nxt else 1.0

    def run_until_delivery(self) -> None:
        """Lockstep with a radio link: run the vehicle from the arrival of an API setpoint until the
        next LOCAL_POSITION_NED newer than any before reaches the API peer (the ground station's next
        tick), at most LOCKSTEP_MAX_RUN_S; LOCKSTEP_STEPS_PER_SETPOINT steps if the API link does not
        stream LOCAL_POSITION_NED. Before every step the datagrams due are delivered to the vehicle,
        after it those due are sent; the streams leave as one bundle per link every 20 ms of vehicle
        time, on the same grid as without the radio."""
        api = self.endpoints[0]
        r = api.radio
        start_lpn_us = r.newest_lpn_us
        streamed = api.schedule.interval_us(M.MAVLINK_MSG_ID_LOCAL_POSITION_NED) > 0
        tick_us = LOCKSTEP_STEPS_PER_SETPOINT * self.step_us
        max_steps = max(1, int(round(LOCKSTEP_MAX_RUN_S * 1e6 / self.step_us)))
        for k in range(1, max_steps + 1):
            self._release_vehicle_clock(uplink=True)
            self.step()
            if self.t_us % tick_us == 0:
                self.flush()
            self._release_vehicle_clock(uplink=False)
            if r.newest_lpn_us > start_lpn_us:
                break
            if not streamed and k >= LOCKSTEP_STEPS_PER_SETPOINT:
                break
        self.tally.advances += 1

    # == output helpers ==========================================================================
    def queue_statustext(self, severity: int, text: str) -> None:
        """STATUSTEXT on every link; texts over 50 bytes go in chunks (id, chunk_seq)."""
        data = text.encode("ascii", errors="replace")
        chunks = [data[i:i + 50] for i in range(0, max(len(data), 1), 50)]
        if len(chunks) > 1:
            self._statustext_id = self._statustext_id % 0xFFFF + 1
            msg_id = self._statustext_id
        else:
            msg_id = 0
        for ep in self.endpoints:
            for seq, chunk in enumerate(chunks):
                ep.link.send(ep.link.mav.statustext_encode(severity, chunk, msg_id, seq))
            if len(chunks) > 1 and len(chunks[-1]) == 50:   # terminate a chunked text exactly 50*k long
                ep.link.send(ep.link.mav.statustext_encode(severity, b"", msg_id, len(chunks)))

    def _reject(self, kind: str, text: str) -> None:
        """Count a rejected input; STATUSTEXT at most once per REJECT_TEXT_INTERVAL_S per kind."""
        self.tally.rejected[kind] += 1
        last = self._reject_text_t_us.get(kind)
        if last is None or self.t_us - last >= REJECT_TEXT_INTERVAL_S * 1e6:
            self._reject_text_t_us[kind] = self.t_us
            self.queue_statustext(M.MAV_SEVERITY_WARNING, text)

    def _emit_sim_texts(self) -> list[str]:
        """Send the simulator's pending announcements now (command answers); return them."""
        texts = self.sim.pop_status_texts()
        for severity, text in texts:
            self.queue_statustext(severity, text)
        return [t for _, t in texts]

    def _for_us(self, target_system: int, target_component: int) -> bool:
        ep = self.endpoints[0].link
        return target_system in (0, ep.system_id) and target_component in (0, ep.component_id)

    # == setpoints ===============================================================================
    def _on_set_attitude_target(self, ep: Endpoint, msg: Any) -> None:
        sysid = ep.link.system_id
        if msg.target_system not in (0, sysid) or msg.target_component not in (0, ep.link.component_id):
            self._reject("wrong_target", f"setpoint for {msg.target_system}/{msg.target_component} ignored "
                                         f"(this is {sysid}/{ep.link.component_id})")
            return
        mask = int(msg.type_mask)
        current_q = (1.0, 0.0, 0.0, 0.0)
        if mask & IGNORE_ATTITUDE and (self.last_setpoint is None or self.last_setpoint.q_wxyz is None):
            current_q = tuple(self.sim.snapshot().q_wxyz)
        try:
            sp = parse_set_attitude_target(msg.q, msg.thrust, mask,
                                           (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate),
                                           self.last_setpoint, current_q)
            self.sim.set_attitude_target(sp.q_wxyz, sp.thrust_norm, sp.body_rate_frd_rad_s)
            self.last_setpoint = sp
        except SetpointRejected as exc:
            self._reject("setpoint_invalid", exc.reason + ", keeping last valid")
        except ValueError as exc:   # the simulator's own validation
            self._reject("setpoint_invalid", f"setpoint rejected: {exc}, keeping last valid")
        if self.lockstep and ep.role == "api" and self.radio is None and self._credit_setpoint(msg):
            self.advance(LOCKSTEP_STEPS_PER_SETPOINT)   # with a radio link the arrival runs the vehicle

    # == commands ================================================================================
    def _on_command_long(self, ep: Endpoint, msg: Any) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._command(ep, msg, params)

    def _on_command_int(self, ep: Endpoint, msg: Any) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        self._command(ep, msg, params)

    def _command(self, ep: Endpoint, msg: Any, params: tuple[float, ...]) -> None:
        if msg.target_system not in (0, ep.link.system_id):
            self._reject("wrong_target", f"command {msg.command} for system {msg.target_system} ignored")
            return
        if msg.target_component not in (0, ep.link.component_id):
            self.tally.ignored[f"COMMAND for component {msg.target_component}"] += 1
            return   # another component of this system would answer
        handler = self._commands.get(msg.command)
        extra: list = []
        if handler is None:
            result, reason = M.MAV_RESULT_UNSUPPORTED, None
            self.tally.rejected["unsupported_command"] += 1
        else:
            result, reason, extra = handler(ep, params)
        for out in extra:
            out()
        self._ack(ep, msg, msg.command, result, reason)

    def _ack(self, ep: Endpoint, msg: Any, command: int, result: int, reason: str | None) -> None:
        """COMMAND_ACK to the sender of ``msg``, then the simulator's announcements, and the
        refusal reason as a STATUSTEXT unless the simulator announced it already."""
        ep.link.send(ep.link.mav.command_ack_encode(command, result, 0, 0,
                                                    msg.get_srcSystem(), msg.get_srcComponent()))
        announced = self._emit_sim_texts()
        if reason and result != M.MAV_RESULT_ACCEPTED and reason not in announced:
            self.queue_statustext(M.MAV_SEVERITY_WARNING, reason)

    def _cmd_arm_disarm(self, ep: Endpoint, p: tuple[float, ...]):
        if p[0] not in (0.0, 1.0):
            return M.MAV_RESULT_DENIED, f"ARM_DISARM param1 {p[0]:g} (0 or 1)", []
        force = int(round(p[1])) == FORCE_ARM_MAGIC if math.isfinite(p[1]) else False
        out = self.sim.arm(p[0] == 1.0, force=force)
        if out.accepted:
            return M.MAV_RESULT_ACCEPTED, None, []
        return M.MAV_RESULT_TEMPORARILY_REJECTED, out.reason, []

    def _cmd_do_set_mode(self, ep: Endpoint, p: tuple[float, ...]):
        if not all(math.isfinite(v) for v in p[:3]):
            return M.MAV_RESULT_DENIED, "DO_SET_MODE: parameters not finite", []
        base = int(p[0])
        if not base & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return M.MAV_RESULT_DENIED, "DO_SET_MODE needs a PX4 custom mode (param1 bit 1)", []
        main, sub = int(p[1]), int(p[2])
        return self._set_mode(main, sub)

    def _set_mode(self, main: int, sub: int):
        out = self.sim.set_mode(main, sub)
        if out.accepted:
            if main == PX4_MAIN_OFFBOARD:
                self.controller_sysid = self._sender_sysid
            return M.MAV_RESULT_ACCEPTED, None, []
        if main == PX4_MAIN_OFFBOARD:   # can succeed once setpoints stream: retry later
            return M.MAV_RESULT_TEMPORARILY_REJECTED, out.reason, []
        return M.MAV_RESULT_DENIED, out.reason, []

    def _cmd_nav_land(self, ep: Endpoint, p: tuple[float, ...]):
        out = self.sim.land()
        if out.accepted:
            return M.MAV_RESULT_ACCEPTED, None, []
        return M.MAV_RESULT_TEMPORARILY_REJECTED, out.reason, []

    def _cmd_set_message_interval(self, ep: Endpoint, p: tuple[float, ...]):
        if not (math.isfinite(p[0]) and math.isfinite(p[1])):
            return M.MAV_RESULT_DENIED, "SET_MESSAGE_INTERVAL: parameters not finite", []
        msg_id, interval = _message_id(p[0]), int(round(p[1]))
        if msg_id is None:
            return M.MAV_RESULT_DENIED, f"SET_MESSAGE_INTERVAL: message id {p[0]:g} out of range", []
        if not -1 <= interval <= MAX_INTERVAL_US:
            return M.MAV_RESULT_DENIED, f"SET_MESSAGE_INTERVAL: interval {interval} us (-1, 0 or 1..{MAX_INTERVAL_US})", []
        if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            default_hz = st.HEARTBEAT.api_hz if ep.role == "api" else st.HEARTBEAT.gcs_hz
            if interval != 0 and not HEARTBEAT_INTERVAL_US[0] <= interval <= HEARTBEAT_INTERVAL_US[1]:
                return (M.MAV_RESULT_DENIED, f"SET_MESSAGE_INTERVAL: HEARTBEAT interval {interval} us outside "
                        f"{HEARTBEAT_INTERVAL_US[0]}..{HEARTBEAT_INTERVAL_US[1]} (0: default)", [])
            ep.heartbeat.set_period(1.0 / default_hz if interval == 0 else interval / 1e6)
            return M.MAV_RESULT_ACCEPTED, None, []
        if ep.schedule.set_interval(msg_id, interval, self.t_us):
            return M.MAV_RESULT_ACCEPTED, None, []
        return M.MAV_RESULT_DENIED, f"message {msg_id} is not a stream of this vehicle", []

    def _interval_reply(self, ep: Endpoint, msg_id: int) -> Callable[[], None]:
        if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            period = ep.heartbeat.period_s
            interval = int(round(period * 1e6)) if period > 0 else -1
        else:
            interval = ep.schedule.interval_us(msg_id)
        return lambda: ep.link.send(ep.link.mav.message_interval_encode(msg_id, interval))

    def _cmd_get_message_interval(self, ep: Endpoint, p: tuple[float, ...]):
        msg_id = _message_id(p[0])
        if msg_id is None:
            return M.MAV_RESULT_DENIED, f"GET_MESSAGE_INTERVAL: message id {p[0]:g} not valid", []
        return M.MAV_RESULT_ACCEPTED, None, [self._interval_reply(ep, msg_id)]

    def _cmd_request_message(self, ep: Endpoint, p: tuple[float, ...]):
        msg_id = _message_id(p[0])
        if msg_id is None:
            return M.MAV_RESULT_DENIED, f"REQUEST_MESSAGE: message id {p[0]:g} not valid", []
        if msg_id == M.MAVLINK_MSG_ID_MESSAGE_INTERVAL and _message_id(p[1]) is None:
            return M.MAV_RESULT_DENIED, f"REQUEST_MESSAGE MESSAGE_INTERVAL: message id {p[1]:g} not valid", []
        send = self._one_shot(ep, msg_id, p)
        if send is None:
            return M.MAV_RESULT_DENIED, f"REQUEST_MESSAGE: message {msg_id} not available", []
        return M.MAV_RESULT_ACCEPTED, None, [send]

    def _cmd_request_autopilot_capabilities(self, ep: Endpoint, p: tuple[float, ...]):
        return M.MAV_RESULT_ACCEPTED, None, [lambda: self.send_autopilot_version(ep)]

    def _cmd_request_protocol_version(self, ep: Endpoint, p: tuple[float, ...]):
        return M.MAV_RESULT_ACCEPTED, None, [self._one_shot(ep, st.PROTOCOL_VERSION_MSG_ID, p)]

    def _cmd_get_home_position(self, ep: Endpoint, p: tuple[float, ...]):
        return M.MAV_RESULT_ACCEPTED, None, [self._one_shot(ep, M.MAVLINK_MSG_ID_HOME_POSITION, p)]

    def _one_shot(self, ep: Endpoint, msg_id: int, p: tuple[float, ...]) -> Callable[[], None] | None:
        """A sender for REQUEST_MESSAGE ``msg_id`` on ``ep``, or None if not available."""
        link = ep.link
        if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return lambda: self.send_autopilot_version(ep)
        if msg_id == st.PROTOCOL_VERSION_MSG_ID:
            return lambda: link.queue_payload(msg_id, st.PROTOCOL_VERSION_CRC_EXTRA, st.build_protocol_version())
        if msg_id == M.MAVLINK_MSG_ID_MESSAGE_INTERVAL:
            return self._interval_reply(ep, _message_id(p[1]))
        if msg_id == M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN:
            o = self.ctx.projection.origin
            return lambda: link.send(link.mav.gps_global_origin_encode(
                int(round(o.lat_deg * 1e7)), int(round(o.lon_deg * 1e7)), int(round(o.alt_m * 1000)), self.t_us))
        defs = st.STATE_MESSAGES.get(msg_id)
        if defs is None:
            return None

        def send() -> None:
            snap = self.sim.snapshot()
            for sd in defs:
                link.queue_payload(sd.msg_id, sd.crc_extra, sd.build(snap, self.t_us, self.ctx), sd.last)
        return send

    def send_autopilot_version(self, ep: Endpoint) -> None:
        link = ep.link
        link.send(link.mav.autopilot_version_encode(
            CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, VEHICLE_UID))

    def _on_set_mode(self, ep: Endpoint, msg: Any) -> None:
        """Legacy SET_MODE (no COMMAND_ACK in the protocol; answered as DO_SET_MODE like PX4)."""
        if msg.target_system not in (0, ep.link.system_id):
            return
        if not msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            result, reason = M.MAV_RESULT_DENIED, "SET_MODE needs a PX4 custom mode"
        else:
            main, sub = (msg.custom_mode >> 16) & 0xFF, (msg.custom_mode >> 24) & 0xFF
            result, reason, _ = self._set_mode(main, sub)
        self._ack(ep, msg, M.MAV_CMD_DO_SET_MODE, result, reason)

    # == parameters ==============================================================================
    def _on_param_request_list(self, ep: Endpoint, msg: Any) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        for r in self.params.all():
            ep.link.send(param_value_message(ep.link.mav, r))

    def _on_param_request_read(self, ep: Endpoint, msg: Any) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        r = self.params.read(_text(msg.param_id), int(msg.param_index))
        if r is None:
            self.tally.rejected["unknown_param"] += 1
            return
        ep.link.send(param_value_message(ep.link.mav, r))

    def _on_param_set(self, ep: Endpoint, msg: Any) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        res = self.params.set(_text(msg.param_id), float(msg.param_value))
        if res.reply is not None:
            for e in self.endpoints:   # every link learns the value in force
                e.link.send(param_value_message(e.link.mav, res.reply))
        if res.refused_reason:
            self.tally.rejected["param_set_refused"] += 1
            announced = self._emit_sim_texts()
            if res.refused_reason not in announced:
                self.queue_statustext(M.MAV_SEVERITY_WARNING, res.refused_reason)

    # == small services ==========================================================================
    def _on_ftp(self, ep: Endpoint, msg: Any) -> None:
        """MAVLink FTP is not offered: NAK every request so clients fall back (MAVProxy's
        parameter download then uses PARAM_REQUEST_LIST)."""
        if msg.target_system not in (0, ep.link.system_id):
            return
        req = bytes(msg.payload)
        seq = int.from_bytes(req[0:2], "little")
        session, opcode = req[2], req[3]
        if opcode in (FTP_OP_TERMINATE_SESSION, FTP_OP_RESET_SESSIONS):
            reply_op, size, data = FTP_OP_ACK, 0, b""
        else:
            reply_op, size = FTP_OP_NAK, 1
            data = bytes((FTP_ERR_FILE_NOT_FOUND if opcode == FTP_OP_OPEN_FILE_RO else FTP_ERR_UNKNOWN_COMMAND,))
        head = ((seq + 1) & 0xFFFF).to_bytes(2, "little") + bytes((session, reply_op, size, opcode, 0, 0)) + bytes(4)
        payload = list((head + data).ljust(251, b"\0"))
        ep.link.send(ep.link.mav.file_transfer_protocol_encode(0, msg.get_srcSystem(), msg.get_srcComponent(), payload))

    def _on_mission_request_list(self, ep: Endpoint, msg: Any) -> None:
        if self._for_us(msg.target_system, msg.target_component):
            ep.link.send(ep.link.mav.mission_count_encode(msg.get_srcSystem(), msg.get_srcComponent(), 0,
                                                          getattr(msg, "mission_type", 0)))

    def _on_mission_upload(self, ep: Endpoint, msg: Any) -> None:
        if self._for_us(msg.target_system, msg.target_component):
            ep.link.send(ep.link.mav.mission_ack_encode(msg.get_srcSystem(), msg.get_srcComponent(),
                                                        M.MAV_MISSION_UNSUPPORTED, getattr(msg, "mission_type", 0)))

    def _on_mission_clear_all(self, ep: Endpoint, msg: Any) -> None:
        if self._for_us(msg.target_system, msg.target_component):
            ep.link.send(ep.link.mav.mission_ack_encode(msg.get_srcSystem(), msg.get_srcComponent(),
                                                        M.MAV_MISSION_ACCEPTED, getattr(msg, "mission_type", 0)))

    def _on_mission_request_item(self, ep: Endpoint, msg: Any) -> None:
        if self._for_us(msg.target_system, msg.target_component):
            ep.link.send(ep.link.mav.mission_ack_encode(msg.get_srcSystem(), msg.get_srcComponent(),
                                                        M.MAV_MISSION_INVALID_SEQUENCE, getattr(msg, "mission_type", 0)))

    def time_since_boot_ns(self) -> int:
        """Our clock for TIMESYNC: simulated time in lockstep (reproducible), the monotonic wall
        clock since start in real time (what the simulated clock follows)."""
        if self.lockstep:
            return self.t_us * 1000
        return int((self.now() - self._boot_wall_s) * 1e9)

    def _on_timesync(self, ep: Endpoint, msg: Any) -> None:
        """Answer a TIMESYNC request (tc1 == 0) with tc1 = our time, ts1 echoed (as PX4)."""
        if msg.tc1 != 0:
            return   # a reply to a request we never send
        ep.link.send(ep.link.mav.timesync_encode(self.time_since_boot_ns(), msg.ts1))

    def _on_ping(self, ep: Endpoint, msg: Any) -> None:
        if msg.target_system == 0 and msg.target_component == 0:   # a request, not a reply
            ep.link.send(ep.link.mav.ping_encode(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()))

    def _on_request_data_stream(self, ep: Endpoint, msg: Any) -> None:
        """Legacy REQUEST_DATA_STREAM (MAVProxy): set the group's streams on this link to
        ``req_message_rate`` Hz (0 Hz or start_stop 0: off), ArduPilot's grouping."""
        if not self._for_us(msg.target_system, msg.target_component):
            return
        ids = st.DATA_STREAM_GROUPS.get(msg.req_stream_id)
        if ids is None:
            self.tally.ignored[f"REQUEST_DATA_STREAM {msg.req_stream_id}"] += 1
            return
        interval = st.interval_us_from_hz(msg.req_message_rate) if msg.start_stop else -1
        for msg_id in ids:
            ep.schedule.set_interval(msg_id, interval, self.t_us)

    # == summary =================================================================================
    def summary(self) -> dict[str, Any]:
        links = [ep.link for ep in self.endpoints]
        rejected = Counter(self.tally.rejected)
        for link in links:
            if link.rx_bad:
                rejected["bad_frames"] += link.rx_bad
            for kind, n in (("unsigned", link.rx_unsigned_rejected), ("bad_signature", link.rx_bad_signature),
                            ("replayed", link.rx_replayed)):
                if n:
                    rejected[kind] += n
        if self.tally.handler_errors:
            rejected["handler_errors"] += self.tally.handler_errors
        ticks = self.tally.advances if self.lockstep else self.steps / LOCKSTEP_STEPS_PER_SETPOINT
        wire_s = self.tally.wire_step_s + self.tally.flush_s
        return {
            "sim_time_s": self.t_us / 1e6,
            "steps": self.steps,
            "late_steps": self.pacer.late_steps if self.pacer else 0,
            "slipped_steps": self.pacer.slipped_steps if self.pacer else 0,
            "messages_in": sum(link.rx_messages for link in links),
            "messages_out": sum(link.tx_messages for link in links),
            "rejected": dict(rejected),
            "wire_us_per_tick": (wire_s / ticks * 1e6) if ticks else 0.0,
            "build_us_per_tick": (self.tally.wire_step_s / ticks * 1e6) if ticks else 0.0,
            "send_us_per_tick": (self.tally.flush_s / ticks * 1e6) if ticks else 0.0,
            "sim_us_per_step": (self.tally.sim_step_s / self.steps * 1e6) if self.steps else 0.0,
            "radio": {f"{ep.role} {way}": getattr(ep.radio, way).stats.as_dict()
                      for ep in self.endpoints if ep.radio is not None for way in ("up", "down")},
        }


#: Largest message id MESSAGE_INTERVAL can carry (its message_id field is uint16).
MAX_MESSAGE_ID = 0xFFFF
#: Largest interval MESSAGE_INTERVAL can carry (its interval_us field is int32), about 36 min.
MAX_INTERVAL_US = 0x7FFFFFFF


def _message_id(value: float) -> int | None:
    """A command parameter as a message id (0..MAX_MESSAGE_ID), or None if it is not one: a NaN or
    a huge float used to reach MESSAGE_INTERVAL's encoder and raise there (found by the fuzzer)."""
    if not math.isfinite(value) or not 0 <= value <= MAX_MESSAGE_ID:
        return None
    return int(value)


def _text(value: Any) -> str:
    if isinstance(value, (bytes, bytearray)):
        return value.decode("ascii", errors="replace").rstrip("\0")
    return str(value).rstrip("\0")
