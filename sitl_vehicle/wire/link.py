"""One MAVLink 2 endpoint over UDP: framing, optional signing, the peer it answers, an outbox.

The vehicle has two of these (the API link and the GCS link). A link sends from its own
socket; whoever writes a valid message to that socket becomes the peer it answers (like PX4,
which learns the partner address from incoming traffic), with two guards against a rogue or
broken sender (docs/wire.md "Who the link answers"): a ``udpout`` link keeps sending to its
configured address whoever else it answers, and a learned peer is not replaced while it has
been heard from within PEER_HOLD_S. Outgoing frames are collected in an outbox and
sent as few datagrams as possible (PX4 also packs several messages into one UDP datagram);
the order of frames is kept, and frames queued with ``last=True`` (LOCAL_POSITION_NED, the
end of a tick for the ground station) go after all others of the same flush.

Decoding uses pymavlink's parser; encoding of the telemetry streams uses a lean framing
path (`queue_payload`) that produces byte-identical MAVLink 2 frames without building
pymavlink message objects.
"""

from __future__ import annotations

import errno
import hashlib
import socket
import struct
import time
from dataclasses import dataclass
from typing import Callable
from pymavlink.dialects.v20 import common as mavlink

from sitl_vehicle.wire.errors import LinkUrlError

#: Largest datagram the outbox builds (bytes). Below the Ethernet MTU less IP/UDP headers,
#: so that a link to another machine is never fragmented.
DATAGRAM_LIMIT_BYTES = 1400

#: MAVLink 2 signing timestamps count 10 microseconds since 2015-01-01 00:00 UTC.
SIGNING_EPOCH_UNIX_S = 1420070400

#: How far behind our own signing timestamp a new stream's first timestamp may be (10 us units):
#: one minute, as the MAVLink signing specification and pymavlink say. An older frame is a replay.
SIGNING_NEW_STREAM_BEHIND = 60 * 100_000

#: Datagrams read per ``receive`` call at most: a flooding sender cannot starve the steps.
RECEIVE_BATCH_DATAGRAMS = 256

#: A learned peer that has sent a valid message within this many wall seconds keeps the link: another
#: sender's traffic does not redirect it (PX4 waits 3 s before it takes a partner that is not on
#: localhost; a ground station sends HEARTBEAT at 1 Hz, so a live one is never silent this long).
PEER_HOLD_S = 3.0

#: Messages accepted unsigned when signing is on: they carry no command and no setpoint.
UNSIGNED_ALLOWED_MSG_IDS = frozenset({mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_RADIO_STATUS})

_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
_SIGN_TS = struct.Struct("<BQ")
_MAGIC_V2 = 0xFD

try:  # pymavlink's own C-speed CRC-16/MCRF4XX (a pymavlink dependency)
    from fastcrc import crc16 as _fastcrc16

    def _crc16_mcrf4xx(data: bytes) -> int:
        return _fastcrc16.mcrf4xx(data, 0xFFFF)
except ImportError:  # pragma: no cover - fallback when pymavlink runs without fastcrc
    def _crc16_mcrf4xx(data: bytes) -> int:
        return mavlink.x25crc(data).crc


@dataclass(frozen=True)
class LinkUrl:
    """A parsed endpoint address: ``udpout:HOST:PORT`` (send there first, then answer the
    latest writer) or ``udpin:HOST:PORT`` (bind there, answer the latest writer)."""

    mode: str
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.mode}:{self.host}:{self.port}"


def parse_link_url(url: str) -> LinkUrl:
    """Parse ``udpout:HOST:PORT`` or ``udpin:HOST:PORT`` (also accepted: ``udp:`` = udpin,
    pymavlink's spelling). Raises LinkUrlError naming the URL."""
    parts = url.strip().split(":")
    if len(parts) != 3:
        raise LinkUrlError(url, "expected udpout:HOST:PORT or udpin:HOST:PORT")
    mode, host, port_text = parts
    mode = {"udp": "udpin"}.get(mode, mode)
    if mode not in ("udpout", "udpin"):
        raise LinkUrlError(url, f"unknown scheme {mode!r} (udpout or udpin)")
    if not host:
        raise LinkUrlError(url, "missing host")
    try:
        port = int(port_text)
    except ValueError:
        raise LinkUrlError(url, f"port {port_text!r} is not an integer") from None
    if not 0 < port < 65536:
        raise LinkUrlError(url, f"port {port} outside 1..65535")
    return LinkUrl(mode, host, port)


def signing_timestamp_now() -> int:
    """MAVLink 2 signing timestamp for the current wall-clock time (10 us units since 2015)."""
    return int((time.time() - SIGNING_EPOCH_UNIX_S) * 100_000)


class Link:
    """A MAVLink 2 endpoint on one UDP socket.

    Parameters
    ----------
    name : str
        ``"api"`` or ``"gcs"``; used in counters and messages.
    url : LinkUrl
        Where to send first (udpout) or where to bind (udpin).
    system_id, component_id : int
        Our MAVLink address (1, 1 for the autopilot).
    signing_key : bytes | None
        32-byte MAVLink 2 signing key. With a key, every outgoing frame is signed and incoming
        frames that are unsigned or wrongly signed are dropped (counted in
        ``rx_signature_rejected``), except HEARTBEAT and RADIO_STATUS.
    link_id : int
        MAVLink 2 signing link id of this endpoint.
    """

    def __init__(self, name: str, url: LinkUrl, system_id: int = 1, component_id: int = 1,
                 signing_key: bytes | None = None, link_id: int = 0,
                 now: Callable[[], float] = time.monotonic) -> None:
        self.name = name
        self.url = url
        self.system_id = system_id
        self.component_id = component_id
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
        self.now = now
        #: Where a ``udpout`` link always sends (None for ``udpin``): the configured address.
        self.home: tuple[str, int] | None = None
        if url.mode == "udpin":
            self.sock.bind((url.host, url.port))
        else:
            self.sock.bind(("0.0.0.0" if url.host not in ("127.0.0.1", "localhost") else "127.0.0.1", 0))
            self.home = (socket.gethostbyname(url.host), url.port)
        #: The address answered: the configured one until a sender of a valid message is learned.
        self.peer: tuple[str, int] | None = self.home
        self._peer_heard_s = -float("inf")
        self.sock.setblocking(False)
        self.mav = mavlink.MAVLink(self, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self.signed = signing_key is not None
        if signing_key is not None:
            sg = self.mav.signing
            sg.secret_key = bytes(signing_key)
            sg.link_id = link_id
            sg.sign_outgoing = True
            sg.timestamp = signing_timestamp_now()
            sg.allow_unsigned_callback = self._allow_unsigned
            # pymavlink's own check stores a frame's timestamp before it checks the signature, so one
            # forged frame with a far-future timestamp would make every later genuine frame of that
            # stream "old" (a denial of service by anyone on the network): check the hash first
            self.mav.check_signature = self._check_signature
        self._frames: list[bytes] = []
        self._tail: list[bytes] = []
        #: Where outgoing datagrams go instead of the socket, ``outgoing(datagram, peer)``: the
        #: radio link's delay queue (None: straight to the socket).
        self.outgoing: Callable[[bytes, tuple[str, int]], None] | None = None
        # counters
        self.rx_datagrams = 0
        self.rx_messages = 0
        self.rx_bad = 0              # garbage, bad CRC, truncated frames
        self.rx_signature_rejected = 0   # the three below together
        self.rx_unsigned_rejected = 0    # unsigned, of a type that must be signed
        self.rx_bad_signature = 0        # signed with another key, or altered
        self.rx_replayed = 0             # validly signed, timestamp not newer than its stream's last
        self._sig_failed = False
        self.rx_unknown_ids = 0      # frames of ids the dialect lacks (their CRC cannot be checked)
        self.peer_refused = 0        # valid datagrams from another sender while the peer was live
        self.tx_messages = 0
        self.tx_datagrams = 0
        self.tx_errors = 0

    # -- address ---------------------------------------------------------------------------
    @property
    def local_address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def fileno(self) -> int:
        return self.sock.fileno()

    def close(self) -> None:
        self.sock.close()

    # -- receive ---------------------------------------------------------------------------
    def _allow_unsigned(self, mav: object, msg_id: int) -> bool:
        """pymavlink asks this for an unsigned frame, and for a signed one that failed the check."""
        failed, self._sig_failed = self._sig_failed, False
        if msg_id in UNSIGNED_ALLOWED_MSG_IDS:
            return True
        self.rx_signature_rejected += 1
        if not failed:
            self.rx_unsigned_rejected += 1
        return False

    def _check_signature(self, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        """MAVLink 2 signature check (mavlink.io "Message signing"): the hash over the frame with the
        key, then the timestamp against the stream's (link id, system, component) last one; a new
        stream may start at most a minute behind our own timestamp. A stream's timestamp moves only
        with a frame whose hash is right."""
        sg = self.mav.signing
        link_id = msgbuf[-13]
        timestamp = int.from_bytes(bytes(msgbuf[-12:-6]), "little")
        if hashlib.sha256(sg.secret_key + bytes(msgbuf[:-6])).digest()[:6] != bytes(msgbuf[-6:]):
            self.rx_bad_signature += 1
            self._sig_failed = True
            return False
        stream = (link_id, src_system, src_component)
        last = sg.stream_timestamps.get(stream)
        if (timestamp <= last) if last is not None else (timestamp + SIGNING_NEW_STREAM_BEHIND < sg.timestamp):
            self.rx_replayed += 1
            self._sig_failed = True
            return False
        sg.stream_timestamps[stream] = timestamp
        sg.timestamp = max(sg.timestamp, timestamp)
        return True

    def receive(self) -> list[mavlink.MAVLink_message]:
        """Read every pending datagram and return the valid messages in arrival order.

        Each datagram is parsed on its own (a truncated frame at its end is dropped, never
        joined with the next datagram). Bad data is counted in ``rx_bad``, not returned.
        The sender of the latest datagram that held a valid message (with signing: a validly
        signed one) becomes the peer. At most RECEIVE_BATCH_DATAGRAMS are read per call.
        """
        out: list[mavlink.MAVLink_message] = []
        for addr, msgs, good in self.receive_datagrams():
            out.extend(msgs)
            if good:
                self.learn_peer(addr)
        return out

    def learn_peer(self, addr: tuple[str, int]) -> bool:
        """``addr`` sent a valid message: make it the peer unless another learned peer is live.

        The configured (``udpout``) address always takes the link back at once; any other sender
        takes it only when the current peer is the configured address that never wrote, or has
        been silent for PEER_HOLD_S. Returns whether ``addr`` is the peer now.
        """
        now = self.now()
        if addr == self.peer:
            self._peer_heard_s = now
            return True
        if addr != self.home and now - self._peer_heard_s < PEER_HOLD_S:
            self.peer_refused += 1
            return False
        self.peer = addr
        self._peer_heard_s = now
        return True

    def destinations(self) -> list[tuple[str, int]]:
        """Where outgoing datagrams go: the peer and, if it is another address, the configured one."""
        if self.peer is None:
            return [] if self.home is None else [self.home]
        if self.home is None or self.home == self.peer:
            return [self.peer]
        return [self.peer, self.home]

    def receive_datagrams(self) -> list[tuple[tuple[str, int], list[mavlink.MAVLink_message], bool]]:
        """Read every pending datagram (at most RECEIVE_BATCH_DATAGRAMS): one ``(sender, messages,
        good)`` per datagram, ``good`` when it may make its sender the peer (see ``receive``, which
        applies it; the radio link applies it when the datagram is delivered). Signatures are
        checked here, on arrival."""
        out: list[tuple[tuple[str, int], list[mavlink.MAVLink_message], bool]] = []
        for _ in range(RECEIVE_BATCH_DATAGRAMS):
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return out
            except OSError as exc:  # ICMP port unreachable from an earlier send, etc.
                if exc.errno in (errno.ECONNREFUSED, errno.ECONNRESET):
                    continue
                return out
            self.rx_datagrams += 1
            msgs: list[mavlink.MAVLink_message] = []
            good = self._parse_datagram(data, msgs)
            out.append((addr, msgs, good))
        return out

    def _parse_datagram(self, data: bytes, out: list) -> bool:
        """Parse one datagram into ``out``; True if it held a valid message (signed, when
        signing is on: an unsigned HEARTBEAT must not redirect the telemetry).

        A frame that runs past the end of the datagram (truncated, or a stray start byte
        whose length field claims more bytes than follow) is dropped and parsing resumes at
        the next start byte after it, so garbage cannot hide a valid frame behind it.
        """
        mav = self.mav
        good = False
        while data:
            mav.buf = bytearray()
            mav.buf_index = 0
            mav.expected_length = mavlink.HEADER_LEN_V1 + 2
            mav.have_prefix_error = False
            try:
                msgs = mav.parse_buffer(data) or []
            except Exception:  # pymavlink raising despite robust parsing: count, never die
                self.rx_bad += 1
                return good
            for m in msgs:
                if m.get_type() == "BAD_DATA":
                    if getattr(m, "reason", "") != "Invalid signature":
                        self.rx_bad += 1
                    continue
                if isinstance(m, mavlink.MAVLink_unknown):
                    # pymavlink returns an unknown id without checking its CRC (it lacks the
                    # CRC_EXTRA): two random bytes after a start byte make one, so it is not
                    # evidence of a peer (a burst of garbage used to steal the telemetry)
                    self.rx_unknown_ids += 1
                    self.rx_messages += 1
                    out.append(m)
                    continue
                good = good or not self.signed or m.get_signed()
                self.rx_messages += 1
                out.append(m)
            left = mav.buf_len()
            if left == 0:
                return good
            self.rx_bad += 1            # incomplete frame at the end of the datagram
            start = len(data) - left
            nxt = min((i for i in (data.find(b"\xfd", start + 1), data.find(b"\xfe", start + 1)) if i >= 0),
                      default=-1)
            if nxt < 0:
                return good
            data = data[nxt:]
        return good

    # -- send ------------------------------------------------------------------------------
    def write(self, buf: bytes) -> None:
        """File-like sink for pymavlink's ``MAVLink.send``: queue one packed frame."""
        self._frames.append(bytes(buf))
        self.tx_messages += 1

    def send(self, msg: mavlink.MAVLink_message) -> None:
        """Queue a pymavlink message object (used for the infrequent messages)."""
        self.mav.send(msg)

    def queue_payload(self, msg_id: int, crc_extra: int, payload: bytes, last: bool = False) -> None:
        """Frame a packed payload as MAVLink 2 (trailing zeros trimmed, CRC, signature) and queue it.

        Byte-identical to pymavlink's ``MAVLink_message.pack`` for the same sequence number.
        """
        (self._tail if last else self._frames).append(self.pack_payload(msg_id, crc_extra, payload))

    def pack_payload(self, msg_id: int, crc_extra: int, payload: bytes) -> bytes:
        """One MAVLink 2 frame of a packed payload (takes the next sequence number; counted as sent)."""
        n = len(payload)
        while n > 1 and payload[n - 1] == 0:
            n -= 1
        if n != len(payload):
            payload = payload[:n]
        mav = self.mav
        seq = mav.seq
        mav.seq = (seq + 1) & 0xFF
        head = _HEADER.pack(_MAGIC_V2, n, 1 if self.signed else 0, 0, seq, self.system_id,
                            self.component_id, msg_id & 0xFFFF, msg_id >> 16)
        body = head + payload
        frame = body + _CRC.pack(_crc16_mcrf4xx(body[1:] + bytes((crc_extra,))))
        if self.signed:
            sg = mav.signing
            frame += _SIGN_TS.pack(sg.link_id, sg.timestamp)[:7]
            frame += hashlib.sha256(sg.secret_key + frame).digest()[:6]
            sg.timestamp += 1
        self.tx_messages += 1
        return frame

    def transmit(self, datagram: bytes) -> None:
        """Send one datagram to the peer now, past the outbox (through ``outgoing`` if set)."""
        self._sendto(datagram)

    def flush(self) -> None:
        """Send the queued frames to the peer, packed into datagrams of at most
        DATAGRAM_LIMIT_BYTES, in queue order with the ``last`` frames at the end."""
        if not self._frames and not self._tail:
            return
        frames = self._frames + self._tail if self._tail else self._frames
        self._frames = []
        self._tail = []
        if self.peer is None and self.home is None:
            return
        chunk: list[bytes] = []
        size = 0
        for f in frames:
            if size + len(f) > DATAGRAM_LIMIT_BYTES and chunk:
                self._sendto(b"".join(chunk))
                chunk, size = [], 0
            chunk.append(f)
            size += len(f)
        if chunk:
            self._sendto(b"".join(chunk))

    def _sendto(self, data: bytes) -> None:
        for dest in self.destinations():
            if self.outgoing is not None:
                self.outgoing(data, dest)
            else:
                self.send_datagram(data, dest)

    def send_datagram(self, data: bytes, peer: tuple[str, int]) -> None:
        """Put one datagram on the socket (the radio link calls this when it delivers one)."""
        try:
            self.sock.sendto(data, peer)
            self.tx_datagrams += 1
        except OSError:  # nobody listening (ICMP), buffer full: telemetry is best effort
            self.tx_errors += 1

