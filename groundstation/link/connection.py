"""MAVLink 2 transport: a port chosen by URL, framing, signing, the tlog and sequence-loss counts.

The lowest layer of the ground station. A ``Connection`` owns one byte transport (a pymavlink
port opened from a URL such as ``udpin:127.0.0.1:14540``, or an in-process loopback pair for
tests), one MAVLink 2 parser/encoder, the raw log and the link statistics. It knows nothing of
heartbeats, commands or vehicles: that is the session's job (``session.py``).

URL forms (pymavlink's, as MAVProxy and QGroundControl users write them):

- ``udpin:HOST:PORT``  listen on HOST:PORT (the vehicle sends there; PX4's offboard API link)
- ``udpout:HOST:PORT`` send to HOST:PORT (the vehicle answers to the port we write from)
- ``udp:HOST:PORT``    the same as ``udpin``
- ``tcp:HOST:PORT``    connect to a TCP server (ArduPilot SITL serves ``tcp:127.0.0.1:5760``)
- ``tcpin:HOST:PORT``  accept one TCP client
- a serial device, optionally with a baud rate: ``/dev/ttyACM0``, ``/dev/ttyUSB0,921600``, ``COM3``

The tlog is pymavlink's telemetry-log format (what MAVProxy and QGroundControl write): every
message, received and sent, as an 8-byte big-endian wall-clock time stamp in microseconds since
the Unix epoch followed by the message's bytes, so ``mavlogdump.py telemetry.tlog`` reads it.
pymavlink's own ``setup_logfile`` cannot be used: its UDP port overrides ``recv_msg`` and never
writes the log.
"""

from __future__ import annotations

import collections
import hashlib
import os
import re
import select
import struct
import time
from dataclasses import dataclass
from typing import Protocol

from pymavlink.dialects.v20 import all as mavlink2
from pymavlink.generator.mavcrc import x25crc

GCS_SYSTEM_ID = 255
"""Our MAVLink system id: 255, what QGroundControl and MAVProxy use for a ground station."""
GCS_COMPONENT_ID = 190
"""Our component id: MAV_COMP_ID_MISSIONPLANNER (190)."""

READ_CHUNK_BYTES = 4096
"""Bytes asked of a stream transport (TCP, serial) per read; a UDP read returns one datagram."""

SIGNING_EPOCH_UNIX_S = 1420070400
"""MAVLink 2 signing time stamps count 10 us units from 2015-01-01T00:00:00Z."""
SIGNING_NEW_STREAM_BEHIND = 60 * 100_000
"""How far behind our signing timestamp a new stream's first frame may be (10 us units): one
minute, as the MAVLink signing specification says; an older one is a replay."""

_TLOG_STAMP = struct.Struct(">Q")
MAVLINK_IFLAG_SIGNED = mavlink2.MAVLINK_IFLAG_SIGNED
"""Bit of a MAVLink 2 frame's incompat_flags that says it carries a signature."""

URL_KINDS = ("udpin", "udpout", "udp", "tcp", "tcpin")


FAST_DECODE_TYPES = ("LOCAL_POSITION_NED", "ATTITUDE_QUATERNION", "HIGHRES_IMU", "DEBUG_VECT", "EXTENDED_SYS_STATE")
"""The telemetry of every control tick (six frames of a 20 ms bundle: one position, one attitude, two
IMU samples, DEBUG_VECT TAU_D and TRUE_FD; EXTENDED_SYS_STATE at 5 Hz), decoded by ``FastDecoder``
instead of pymavlink's generic decoder (a third of the cost; same fields, same checks)."""


class LinkError(Exception):
    """The transport could not be opened or used; the message names the URL and the cause."""


class SigningKeyError(ValueError):
    """A signing key file that cannot be read or holds no key: bad input (exit 2), not a link
    problem. ``path`` is the file, ``problem`` what is wrong with it."""

    def __init__(self, path: str | os.PathLike, problem: str):
        super().__init__(f"{path}: {problem}")
        self.path = str(path)
        self.problem = problem


class ConnectionUrlError(ValueError):
    """A connection URL is malformed. ``problem`` says what is wrong, without the URL."""

    def __init__(self, url: str, problem: str):
        super().__init__(f"{url!r}: {problem}")
        self.url = url
        self.problem = problem


@dataclass(frozen=True)
class ConnectionUrl:
    """A parsed connection URL: ``kind`` is one of URL_KINDS or ``serial``."""

    kind: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0

    def __str__(self) -> str:
        if self.kind == "serial":
            return f"{self.device},{self.baud}" if self.baud else self.device
        return f"{self.kind}:{self.host}:{self.port}"


_HOST_RE = re.compile(r"^[A-Za-z0-9.\-]+$")


def parse_connection_url(url: str) -> ConnectionUrl:
    """Parse and check a connection URL (module docstring lists the forms).

    Raises ConnectionUrlError naming the problem. Port 0 is allowed for the listening forms
    (``udpin``, ``udp``, ``tcpin``): the system picks a free port, see ``Connection.local_port``.
    """
    if not isinstance(url, str) or not url.strip():
        raise ConnectionUrlError(str(url), "empty connection URL")
    url = url.strip()
    if "://" in url:
        raise ConnectionUrlError(url, "write KIND:HOST:PORT without '//' (pymavlink's form, e.g. udpin:127.0.0.1:14540)")
    kind, sep, rest = url.partition(":")
    if sep and kind in URL_KINDS:
        host, sep2, port_text = rest.rpartition(":")
        if not sep2 or not host:
            raise ConnectionUrlError(url, f"expected {kind}:HOST:PORT")
        if not _HOST_RE.match(host):
            raise ConnectionUrlError(url, f"bad host {host!r}")
        try:
            port = int(port_text)
        except ValueError:
            raise ConnectionUrlError(url, f"port must be an integer, got {port_text!r}") from None
        low = 0 if kind in ("udpin", "udp", "tcpin") else 1
        if not low <= port <= 65535:
            raise ConnectionUrlError(url, f"port must be in {low}..65535, got {port}")
        return ConnectionUrl(kind, host, port)
    if url.startswith("/dev/") or re.match(r"^COM\d+", url, re.IGNORECASE):
        device, _, baud_text = url.partition(",")
        baud = 0
        if baud_text:
            try:
                baud = int(baud_text)
            except ValueError:
                raise ConnectionUrlError(url, f"baud rate must be an integer, got {baud_text!r}") from None
            if baud <= 0:
                raise ConnectionUrlError(url, f"baud rate must be > 0, got {baud}")
        return ConnectionUrl("serial", device=device, baud=baud)
    raise ConnectionUrlError(
        url, "expected udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT or a serial device (/dev/...)")


def load_signing_key(path: str | os.PathLike) -> bytes:
    """Read a MAVLink 2 signing key (32 bytes) from a file, in the form ``sitl --signing-key-file`` reads:
    64 hexadecimal characters (surrounding white space ignored) or exactly 32 raw bytes.

    Raises SigningKeyError naming the file when it cannot be read or holds neither form.
    """
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError as exc:
        raise SigningKeyError(path, f"cannot read the signing key ({exc.strerror or exc})") from None
    text = data.strip()
    if re.fullmatch(rb"[0-9A-Fa-f]{64}", text):
        return bytes.fromhex(text.decode("ascii"))
    if len(data) == 32:
        return data
    raise SigningKeyError(path, f"not a signing key: it holds {len(data)} bytes, neither 64 hexadecimal "
                                "characters nor 32 raw bytes")


class Transport(Protocol):
    """Bytes in, bytes out; never blocks except in ``wait_readable``. A transport whose ``read``
    returns one datagram at a time (UDP) says so with a true ``datagrams`` attribute: a frame
    then never continues into the next read."""

    def read(self) -> bytes: ...

    def write(self, data: bytes) -> None: ...

    def wait_readable(self, timeout_s: float) -> bool: ...

    def close(self) -> None: ...


class PymavlinkTransport:
    """A pymavlink port (``mavutil.mavlink_connection``) used as a plain byte transport.

    Only pymavlink's sockets and serial handling are used; framing and parsing happen in
    ``Connection`` with an explicit MAVLink 2 dialect, independent of pymavlink's
    environment-variable dialect selection.
    """

    def __init__(self, url: str, source_system: int = GCS_SYSTEM_ID, source_component: int = GCS_COMPONENT_ID):
        spec = parse_connection_url(url)
        from pymavlink import mavutil  # imported here: mavutil reads environment variables at import

        try:
            if spec.kind == "serial":
                self._port = mavutil.mavlink_connection(spec.device, baud=spec.baud or 57600,
                                                        source_system=source_system,
                                                        source_component=source_component)
            else:
                self._port = mavutil.mavlink_connection(str(spec), source_system=source_system,
                                                        source_component=source_component, retries=0)
        except Exception as exc:  # OSError, serial.SerialException, ValueError: all "cannot open"
            raise LinkError(f"{url}: cannot open ({exc})") from None
        self.url = url
        self.spec = spec
        self.datagrams = spec.kind in ("udpin", "udpout", "udp")
        self._fd = getattr(self._port, "fd", None)

    @property
    def local_port(self) -> int | None:
        """The local port of a socket transport (useful with ``udpin:127.0.0.1:0``), else None."""
        sock = getattr(self._port, "port", None)
        try:
            return int(sock.getsockname()[1])
        except Exception:
            return None

    def read(self) -> bytes:
        data = self._port.recv(READ_CHUNK_BYTES)
        return data if data else b""

    def write(self, data: bytes) -> None:
        self._port.write(data)

    def wait_readable(self, timeout_s: float) -> bool:
        if self._fd is None:
            time.sleep(min(timeout_s, 0.005))
            return True
        try:
            readable, _, _ = select.select([self._fd], [], [], max(0.0, timeout_s))
        except (OSError, ValueError):
            return False
        return bool(readable)

    def close(self) -> None:
        try:
            self._port.close()
        except Exception:
            pass


class LoopbackTransport:
    """One end of an in-process byte pipe (see ``loopback_pair``); datagram-like, for tests."""

    datagrams = False  # a byte stream, as TCP; True: each write is one datagram, as UDP

    def __init__(self) -> None:
        self._inbox: collections.deque[bytes] = collections.deque()
        self.peer: LoopbackTransport | None = None
        self.closed = False
        self.drop_next_writes = 0  # tests: silently lose this many of our next writes

    def read(self) -> bytes:
        return self._inbox.popleft() if self._inbox else b""

    def write(self, data: bytes) -> None:
        if self.drop_next_writes > 0:
            self.drop_next_writes -= 1
            return
        if self.peer is not None and not self.peer.closed:
            self.peer._inbox.append(bytes(data))

    def wait_readable(self, timeout_s: float) -> bool:
        return bool(self._inbox)

    def close(self) -> None:
        self.closed = True


def loopback_pair() -> tuple[LoopbackTransport, LoopbackTransport]:
    """Two connected in-process transports: what one writes, the other reads."""
    a, b = LoopbackTransport(), LoopbackTransport()
    a.peer, b.peer = b, a
    return a, b


@dataclass
class LinkStats:
    """Counters of one connection. Loss comes from gaps in each sender's sequence numbers."""

    packets_received: int = 0
    packets_lost: int = 0
    packets_sent: int = 0
    bytes_received: int = 0
    bad_data: int = 0  # frames that failed CRC, length or signature checks
    unsigned_received: int = 0  # accepted although unsigned (signing on, see Connection)
    signed_received: int = 0  # frames that carry a signature (checked only when we have a key)
    unsigned_rejected: int = 0  # refused: unsigned while signing is on (in bad_data too)
    bad_signature: int = 0  # refused: signed with another key or altered (in bad_data too)
    replayed: int = 0  # refused: validly signed, timestamp not newer than its stream's last (in bad_data too)

    @property
    def loss_fraction(self) -> float:
        total = self.packets_received + self.packets_lost
        return self.packets_lost / total if total else 0.0


class FrameHeader:
    """The header fields the session reads (pymavlink's ``MAVLink_header`` names)."""

    __slots__ = ("msgId", "seq", "srcSystem", "srcComponent", "mlen", "incompat_flags", "compat_flags")

    def __init__(self, msg_id: int, seq: int, src_system: int, src_component: int, mlen: int):
        self.msgId = msg_id
        self.seq = seq
        self.srcSystem = src_system
        self.srcComponent = src_component
        self.mlen = mlen
        self.incompat_flags = 0
        self.compat_flags = 0


class FastMessage:
    """A message decoded by ``FastDecoder``: pymavlink's field names as attributes, ``get_type()``,
    ``get_msgbuf()``, ``get_signed()`` and ``_header`` (what the session and telemetry use)."""

    def __init__(self, mtype: str, header: FrameHeader, msgbuf: bytes, fields: dict):
        self.__dict__.update(fields)
        self._type = mtype
        self._header = header
        self._msgbuf = msgbuf

    def get_type(self) -> str:
        return self._type

    def get_msgbuf(self) -> bytes:
        return self._msgbuf

    def get_signed(self) -> bool:
        return False

    def get_srcSystem(self) -> int:
        return self._header.srcSystem

    def get_srcComponent(self) -> int:
        return self._header.srcComponent

    def get_seq(self) -> int:
        return self._header.seq


class FastDecoder:
    """Decodes one message type from an unsigned MAVLink 2 frame with the dialect's own metadata.

    Checks what pymavlink checks (length, CRC with the message's CRC_EXTRA), zero-pads a
    truncated payload (MAVLink 2 drops trailing zeros), unpacks with the message class's
    ``struct`` and names the fields as pymavlink does (arrays as lists, strings without their NULs,
    as ``str``). ``decode`` returns None for a frame that fails a check.
    """

    __slots__ = ("mtype", "msg_id", "crc_extra", "size", "unpack", "plan")

    def __init__(self, mtype: str):
        cls = mavlink2.mavlink_map[getattr(mavlink2, f"MAVLINK_MSG_ID_{mtype}")]
        self.mtype = mtype
        self.msg_id = cls.id
        self.crc_extra = cls.crc_extra
        self.size = cls.unpacker.size
        self.unpack = cls.unpacker.unpack
        plan = []
        for i, name in enumerate(cls.fieldnames):
            order = cls.orders[i]
            length = cls.lengths[order]
            tip = sum(cls.lengths[:order])
            plan.append((name, tip, length))
        self.plan = tuple(plan)

    def decode(self, frame: bytes, header: FrameHeader) -> FastMessage | None:
        mlen = header.mlen
        end = 10 + mlen
        if len(frame) != end + 2:
            return None
        crc = x25crc(frame[1:end])
        crc.accumulate(bytes((self.crc_extra,)))
        if crc.crc != (frame[end] | (frame[end + 1] << 8)):
            return None
        payload = frame[10:end]
        if mlen < self.size:
            payload = payload + bytes(self.size - mlen)
        elif mlen > self.size:
            payload = payload[: self.size]
        t = self.unpack(payload)
        fields = {}
        for name, tip, length in self.plan:
            v = t[tip]
            if length == 1 or isinstance(v, bytes):
                if isinstance(v, bytes):
                    v = v.rstrip(b"\x00").decode("ascii", "replace")
                fields[name] = v
            else:
                fields[name] = list(t[tip:tip + length])
        return FastMessage(self.mtype, header, frame, fields)


_FAST_DECODERS = {d.msg_id: d for d in (FastDecoder(t) for t in FAST_DECODE_TYPES)}


class Connection:
    """MAVLink 2 framing over a transport, with signing, the tlog and link statistics.

    Parameters
    ----------
    transport : Transport
        Where the bytes go (``PymavlinkTransport`` for real links).
    source_system, source_component : int
        Our ids in every frame we send (255/190, a ground station).
    tlog_path : path or None
        Write every received and sent message there (pymavlink tlog format).
    signing_key : bytes or None
        32-byte MAVLink 2 signing key. With a key, everything we send is signed; received
        frames with a bad signature or a replayed timestamp are dropped (``stats.bad_signature``,
        ``stats.replayed``); unsigned received frames are accepted only if ``accept_unsigned``
        (counted in ``stats.unsigned_received``; else ``stats.unsigned_rejected``), except
        RADIO_STATUS, which a telemetry radio injects unsigned.
    """

    def __init__(self, transport: Transport, *, source_system: int = GCS_SYSTEM_ID,
                 source_component: int = GCS_COMPONENT_ID, tlog_path: str | os.PathLike | None = None,
                 signing_key: bytes | None = None, accept_unsigned: bool = False):
        self.transport = transport
        self.mav = mavlink2.MAVLink(_Writer(self), srcSystem=source_system, srcComponent=source_component)
        self.mav.robust_parsing = True
        self.stats = LinkStats()
        self._last_seq: dict[tuple[int, int], int] = {}
        self.decode_ids: frozenset[int] | None = None  # None: decode every message
        self.skipped_by_id: dict[int, int] = {}  # frames not decoded (decode_ids), by message id
        self._tlog = open(tlog_path, "wb") if tlog_path is not None else None
        self._closed = False
        if signing_key is not None:
            self.setup_signing(signing_key, accept_unsigned=accept_unsigned)

    # -- sending -------------------------------------------------------------------------------
    def send(self, msg) -> None:
        """Pack (and sign) ``msg`` as MAVLink 2, write it and log it."""
        self.mav.send(msg)

    def _write_frame(self, buf: bytes) -> None:
        self.transport.write(buf)
        self.stats.packets_sent += 1
        if self._tlog is not None:
            self._tlog.write(_TLOG_STAMP.pack(int(time.time() * 1e6)) + bytes(buf))

    # -- receiving -----------------------------------------------------------------------------
    def receive(self) -> list:
        """Every complete message available now (never blocks). Bad frames are counted, not returned.

        With ``decode_ids`` set, frames of other message ids are not decoded (no CRC check, no
        message object): they are only counted (``skipped_by_id``, sequence loss) and logged.
        """
        out = []
        transport, mav = self.transport, self.mav
        datagrams = getattr(transport, "datagrams", False)
        while True:
            data = transport.read()
            if not data:
                break
            self.stats.bytes_received += len(data)
            if datagrams and mav.buf_len():
                self._drop_partial_frame()
            if self.decode_ids is not None and mav.buf_len() == 0:
                data = self._receive_frames(data, out)
                if not data:
                    continue
            msgs = mav.parse_buffer(data)  # every complete frame buffered; a partial one waits for more bytes
            if msgs:
                for m in msgs:
                    self._accept(m, out)
        return out

    def _drop_partial_frame(self) -> None:
        """A datagram ended inside a frame: drop it (counted as bad data) so that it cannot swallow
        the start of the next datagram, which holds whole frames of its own. Only a stream
        transport (TCP, serial) continues a frame in the next read."""
        mav = self.mav
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
        mav.have_prefix_error = False
        self.stats.bad_data += 1

    def _receive_frames(self, data: bytes, out: list) -> bytes:
        """Walk the whole frames at the start of ``data`` (a datagram); decode only the wanted ones.

        Returns what is left (a partial frame or bytes that are not a frame) for the parser.
        """
        wanted = self.decode_ids
        mav = self.mav
        # unsigned frames only, and only while no key is set (then pymavlink checks signatures)
        fast_decoders = _FAST_DECODERS if mav.signing.secret_key is None else {}
        i, n = 0, len(data)
        while i < n:
            magic = data[i]
            if magic == 0xFD:
                if i + 10 > n:
                    break
                flen = 12 + data[i + 1] + (13 if data[i + 2] & 0x01 else 0)
                msg_id = data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)
                seq, sysid, compid = data[i + 4], data[i + 5], data[i + 6]
            elif magic == 0xFE:
                if i + 6 > n:
                    break
                flen = 8 + data[i + 1]
                msg_id, seq, sysid, compid = data[i + 5], data[i + 2], data[i + 3], data[i + 4]
            else:
                break
            if i + flen > n:
                break
            frame = data[i:i + flen]
            i += flen
            fast = fast_decoders.get(msg_id) if magic == 0xFD and not data[i - flen + 2] else None
            if fast is not None and msg_id in wanted:
                header = FrameHeader(msg_id, seq, sysid, compid, data[i - flen + 1])
                m = fast.decode(frame, header)
                if m is None:
                    self.stats.bad_data += 1
                    continue
                self._count_seq(sysid, compid, seq)
                if self._tlog is not None:
                    self._tlog.write(_TLOG_STAMP.pack(int(time.time() * 1e6)) + frame)
                out.append(m)
                continue
            if msg_id in wanted:
                msgs = mav.parse_buffer(frame)
                if msgs:
                    for m in msgs:
                        self._accept(m, out)
                continue
            self._count_seq(sysid, compid, seq)
            if magic == 0xFD and frame[2] & MAVLINK_IFLAG_SIGNED:
                self.stats.signed_received += 1
            self.skipped_by_id[msg_id] = self.skipped_by_id.get(msg_id, 0) + 1
            if self._tlog is not None:
                self._tlog.write(_TLOG_STAMP.pack(int(time.time() * 1e6)) + frame)
        return data[i:]

    def _count_seq(self, sysid: int, compid: int, seq: int) -> None:
        key = (sysid, compid)
        last = self._last_seq.get(key)
        if last is not None:
            gap = (seq - last - 1) & 0xFF
            if gap:
                self.stats.packets_lost += gap
        self._last_seq[key] = seq
        self.stats.packets_received += 1

    def _accept(self, m, out: list) -> None:
        if m.get_type() == "BAD_DATA":
            self.stats.bad_data += 1
            return
        header = m._header
        self._count_seq(header.srcSystem, header.srcComponent, header.seq)
        if header.incompat_flags & MAVLINK_IFLAG_SIGNED:
            self.stats.signed_received += 1
        if self._tlog is not None:
            self._tlog.write(_TLOG_STAMP.pack(int(time.time() * 1e6)) + bytes(m.get_msgbuf()))
        out.append(m)

    def wait(self, timeout_s: float) -> bool:
        """Block up to ``timeout_s`` for incoming data; True if some may be available."""
        return self.transport.wait_readable(timeout_s)

    # -- signing -------------------------------------------------------------------------------
    def setup_signing(self, key: bytes, *, accept_unsigned: bool = False, link_id: int = 0) -> None:
        """Sign everything we send with ``key`` (32 bytes) and check received signatures (class
        docstring for what is accepted)."""
        if len(key) != 32:
            raise LinkError(f"signing key must be 32 bytes, got {len(key)}")
        signing = self.mav.signing
        signing.secret_key = bytes(key)
        signing.sign_outgoing = True
        signing.link_id = link_id
        signing.timestamp = int(max(0.0, time.time() - SIGNING_EPOCH_UNIX_S) * 1e5)
        stats = self.stats
        failed = [False]  # the frame being decoded was signed and failed the check

        def check_signature(msgbuf, src_system: int, src_component: int) -> bool:
            # pymavlink 2.4.50 stores the timestamp before it checks the hash: one forged frame with
            # a far-future timestamp would make every genuine frame of its stream "old"
            link, timestamp = msgbuf[-13], int.from_bytes(bytes(msgbuf[-12:-6]), "little")
            if hashlib.sha256(signing.secret_key + bytes(msgbuf[:-6])).digest()[:6] != bytes(msgbuf[-6:]):
                stats.bad_signature += 1
                failed[0] = True
                return False
            stream = (link, src_system, src_component)
            last = signing.stream_timestamps.get(stream)
            if (timestamp <= last) if last is not None else (timestamp + SIGNING_NEW_STREAM_BEHIND < signing.timestamp):
                stats.replayed += 1
                failed[0] = True
                return False
            signing.stream_timestamps[stream] = timestamp
            signing.timestamp = max(signing.timestamp, timestamp)
            return True

        def allow_unsigned(_mav, msg_id: int) -> bool:
            was_signed, failed[0] = failed[0], False
            if was_signed:
                return False  # counted as a bad signature or a replay
            if msg_id == mavlink2.MAVLINK_MSG_ID_RADIO_STATUS or accept_unsigned:
                stats.unsigned_received += 1
                return True
            stats.unsigned_rejected += 1
            return False

        self.mav.check_signature = check_signature
        signing.allow_unsigned_callback = allow_unsigned

    @property
    def signing(self) -> bool:
        return self.mav.signing.sign_outgoing

    # -- closing -------------------------------------------------------------------------------
    def flush_log(self) -> None:
        if self._tlog is not None:
            self._tlog.flush()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.transport.close()
        if self._tlog is not None:
            self._tlog.flush()
            try:
                os.fsync(self._tlog.fileno())
            except OSError:
                pass
            self._tlog.close()

    def __enter__(self) -> "Connection":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class _Writer:
    """The file object pymavlink's encoder writes packed frames to."""

    __slots__ = ("_conn",)

    def __init__(self, conn: Connection):
        self._conn = conn

    def write(self, buf: bytes) -> None:
        self._conn._write_frame(buf)


def open_connection(url: str, *, tlog_path: str | os.PathLike | None = None, signing_key: bytes | None = None,
                    accept_unsigned: bool = False) -> Connection:
    """Open ``url`` (module docstring) as a MAVLink 2 connection with our ground-station ids."""
    transport = PymavlinkTransport(url)
    return Connection(transport, tlog_path=tlog_path, signing_key=signing_key, accept_unsigned=accept_unsigned)
