"""``sitl``: run the simulated vehicle behind its two MAVLink links.

    sitl [--world NAME|PATH] [--lockstep] [--seed N] [--api-url URL] [--gcs-url URL]
         [--signing-key-file F] [--spawn N,E[,D]] [--params FILE] [--[no-]vibration]
         [--home LAT,LON,ALT] [--link-loss P] [--link-delay-ms D] [--link-jitter-ms J]
         [--parent-pid PID] [--allow-other-senders]
    sitl --firmware px4|ardupilot [--firmware-url URL] [--truth-url URL] [--origin-url URL] [--speed X]
         [--world ...] [--seed N] [--spawn ...] [--params FILE|iris] [--home ...] [--parent-pid PID]

With ``--firmware``, sitl is the physics of a real PX4 or ArduPilot SITL build (which serves
the MAVLink API itself): sitl_vehicle/firmware/.

Exit codes: 0 stopped by SIGINT/SIGTERM (or its parent's exit, ``--parent-pid``); 2 bad input
(the message names the file/option, the key and the problem).
"""

from __future__ import annotations

import argparse
import importlib.resources
import math
import os
import re
import signal
import socket
import sys
import threading
from pathlib import Path
from typing import Sequence

from sitl_vehicle.wire.errors import CliValueError, SigningKeyError, WireError
from sitl_vehicle.wire.geo import GeoPoint, LocalProjection
from sitl_vehicle.wire.link import Link, parse_link_url
from sitl_vehicle.wire.radio import RadioConfig
from windback_schema import add_version_option

DEFAULT_API_URL = "udpout:127.0.0.1:14540"
DEFAULT_GCS_URL = "udpout:127.0.0.1:14550"
#: Default home (the local NED origin): PX4 SITL's default, Zurich, 488 m AMSL.
DEFAULT_HOME = "47.397742,8.545594,488.0"
EXIT_BAD_INPUT = 2

#: MAVLink 2 signing link ids of the two links.
API_LINK_ID = 0
GCS_LINK_ID = 1
#: Wall seconds between two checks that the ``--parent-pid`` process still runs.
PARENT_POLL_S = 0.5


def packaged_world_names() -> list[str]:
    """The worlds shipped in the package (``sitl_vehicle/worlds/*.yaml``), without importing the
    physics (``--help`` stays fast)."""
    try:
        files = importlib.resources.files("sitl_vehicle") / "worlds"
        return sorted(f.name[:-5] for f in files.iterdir() if f.name.endswith(".yaml"))
    except OSError:
        return []


def parent_gone(pid: int, was_child: bool) -> bool:
    """True once process ``pid`` has exited: it no longer exists, or (``was_child``: we started
    as its child) we have been handed to another parent, as POSIX does when a parent dies."""
    if was_child and os.getppid() != pid:
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:  # exists, owned by someone else
        return False
    return False


def watch_parent(pid: int, stop, poll_s: float = PARENT_POLL_S) -> threading.Thread:
    """Call ``stop(message)`` from a daemon thread once process ``pid`` has exited (checked
    every ``poll_s`` wall seconds). ``gcs fly --sitl`` passes its own pid, so a ground station
    killed with SIGKILL leaves no vehicle running."""
    was_child = os.getppid() == pid

    def run() -> None:
        while not parent_gone(pid, was_child):
            threading.Event().wait(poll_s)
        stop(f"parent process {pid} exited")

    thread = threading.Thread(target=run, name="parent-watch", daemon=True)
    thread.start()
    return thread


def _floats(option: str, text: str, counts: tuple[int, ...]) -> tuple[float, ...]:
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise CliValueError(option, text, "expected comma-separated numbers") from None
    if len(vals) not in counts:
        raise CliValueError(option, text, f"expected {' or '.join(str(c) for c in counts)} numbers")
    if not all(math.isfinite(v) for v in vals):
        raise CliValueError(option, text, "numbers must be finite")
    return vals


def parse_spawn(text: str) -> tuple[float, float, float]:
    """``N,E[,D]`` metres NED (D defaults to 0, on the ground)."""
    v = _floats("--spawn", text, (2, 3))
    return (v[0], v[1], v[2] if len(v) == 3 else 0.0)


def parse_home(text: str) -> GeoPoint:
    """``LAT,LON,ALT``: degrees, degrees, metres AMSL."""
    lat, lon, alt = _floats("--home", text, (3,))
    if not -90.0 <= lat <= 90.0:
        raise CliValueError("--home", text, f"latitude {lat:g} outside -90..90")
    if not -180.0 <= lon <= 180.0:
        raise CliValueError("--home", text, f"longitude {lon:g} outside -180..180")
    return GeoPoint(lat, lon, alt)


def read_signing_key(path: str) -> bytes:
    """A MAVLink 2 signing key file: exactly 32 raw bytes, or 64 hexadecimal characters
    (surrounding whitespace allowed). Raises SigningKeyError."""
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise SigningKeyError(path, exc.strerror or str(exc)) from None
    if len(data) == 32:
        return data
    text = data.strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    raise SigningKeyError(path, f"expected 32 raw bytes or 64 hex characters, found {len(data)} bytes")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sitl", description="windback SITL vehicle: a simulated PX4-like quadrotor "
                                "in wind, speaking MAVLink 2 over UDP.")
    add_version_option(p)
    p.add_argument("--world", default="still", help="wind world: a packaged name (" +
                   ", ".join(packaged_world_names()) + ") or a YAML path (default: still)")
    p.add_argument("--lockstep", action="store_true", help="advance 20 ms per SET_ATTITUDE_TARGET on the "
                   "API link, paused otherwise (default: real time)")
    p.add_argument("--seed", type=int, default=0, help="seed of the sensor noise and turbulence (default 0; "
                   "gcs fly --sitl passes the mission's sitl.seed, 1 in the shipped missions)")
    p.add_argument("--api-url", default=DEFAULT_API_URL, help=f"offboard API link (default {DEFAULT_API_URL})")
    p.add_argument("--gcs-url", default=DEFAULT_GCS_URL, help=f"ground-station link (default {DEFAULT_GCS_URL}); "
                   "'none' disables it")
    p.add_argument("--signing-key-file", help="MAVLink 2 signing key: 32 raw bytes or 64 hex characters")
    p.add_argument("--spawn", default="0,0,0", help="start position N,E[,D] in metres NED (default 0,0,0; "
                   "gcs fly --sitl spawns on the ground below the mission's A)")
    p.add_argument("--spawn-yaw-deg", type=float, default=0.0, help="start heading, degrees (default 0)")
    p.add_argument("--params", help="vehicle parameter YAML (default: the packaged vehicle_params.yaml)")
    p.add_argument("--vibration", action=argparse.BooleanOptionalAction, default=None,
                   help="rotor vibration in the accelerometer on (--vibration) or off (--no-vibration); "
                        "default: the parameter file's imu_vibration_enabled (on in the packaged file)")
    p.add_argument("--home", default=None, help="LAT,LON,ALT of the local NED origin "
                   f"(default {DEFAULT_HOME}, as PX4 SITL; with --firmware ardupilot, ArduPilot SITL's "
                   "default home, which must be the one arducopter was given)")
    p.add_argument("--parent-pid", type=int, metavar="PID", help="stop, as on SIGTERM, once process PID has "
                   "exited (gcs fly --sitl passes its own, so the vehicle never outlives it)")
    p.add_argument("--allow-other-senders", action="store_true", help="while one system flies the vehicle in "
                   "OFFBOARD, accept setpoints and commands from other system ids too, as PX4 does (default: "
                   "refuse them with a STATUSTEXT)")
    fw = p.add_argument_group("firmware", "run only the physics, wind and sensors, for a real PX4 or ArduPilot "
                              "SITL build that does the control, estimation and MAVLink (docs/guide.md "
                              "\"Real firmware on windback's physics\")")
    fw.add_argument("--firmware", choices=("px4", "ardupilot"), help="px4: accept PX4's simulator_mavlink on "
                    "TCP (PX4_SIM_MODEL=none_iris); ardupilot: answer arducopter --model JSON on UDP")
    fw.add_argument("--firmware-url", help="where the firmware reaches the physics: tcp:HOST:PORT for px4 "
                    "(default tcp:127.0.0.1:4560), udp:HOST:PORT for ardupilot (default udp:127.0.0.1:9002)")
    fw.add_argument("--truth-url", default=None, help="the truth link (DEBUG_VECT TRUE_FD, TRUE_POS) to the "
                    "ground station (default udpout:127.0.0.1:14600; 'none' disables it)")
    fw.add_argument("--truth-sysid", type=int, default=1, help="system id of the truth link's messages: the "
                    "firmware's own (PX4 instance N is system N + 1; default 1)")
    fw.add_argument("--origin-url", default=None, help="ardupilot: the MAVLink port on which the physics sets "
                    "ArduPilot's EKF origin to --home, so that its local frame is the world's (default "
                    "tcp:127.0.0.1:5762, SITL's SERIAL1; 'none' leaves the origin to ArduPilot: its first GNSS fix)")
    fw.add_argument("--speed", type=float, default=1.0, help="px4: simulated seconds per wall second, 0 = as "
                    "fast as PX4 answers (default 1, real time; ArduPilot paces itself with its --speedup)")
    radio = p.add_argument_group("radio link", "applied to every datagram, both ways, on both links; in "
                                 "lockstep the delay runs on the vehicle's clock (docs/wire.md \"Radio link\")")
    radio.add_argument("--link-loss", type=float, default=0.0, metavar="P",
                       help="probability that a datagram is lost, 0 <= P < 1 (default 0)")
    radio.add_argument("--link-delay-ms", type=float, default=0.0, metavar="D",
                       help="one-way delay of each datagram, ms, >= 0 (default 0)")
    radio.add_argument("--link-jitter-ms", type=float, default=0.0, metavar="J",
                       help="each datagram waits D + uniform(-J, +J) ms, 0 <= J <= D (default 0)")
    return p


#: Options whose value is a comma-separated list of numbers that may start with a minus sign.
_NUMBER_LIST_OPTIONS = ("--spawn", "--home")
_NEGATIVE_LIST = re.compile(r"^-[0-9.]")


def join_number_lists(argv: Sequence[str]) -> list[str]:
    """``--spawn -0.5,1`` as ``--spawn=-0.5,1``: argparse takes a value that starts with ``-`` and
    is not a single plain number for an option, so a spawn north of the origin's south would be
    refused ("expected one argument")."""
    out: list[str] = []
    items = list(argv)
    i = 0
    while i < len(items):
        a = items[i]
        if a in _NUMBER_LIST_OPTIONS and i + 1 < len(items) and _NEGATIVE_LIST.match(items[i + 1]):
            out.append(f"{a}={items[i + 1]}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


def vehicle_params(args: argparse.Namespace):
    """The vehicle's parameters: ``--params`` (a file, or a packaged airframe name such as
    ``iris``; default the packaged vehicle_params.yaml), then ``--[no-]vibration``.
    Raises ParamsError."""
    from sitl_vehicle.params import load_params, resolve_params_path
    overrides = None if args.vibration is None else {"imu_vibration_enabled": bool(args.vibration)}
    path = None if args.params is None else resolve_params_path(args.params)
    return load_params(path, overrides=overrides)


def default_home(firmware: str | None) -> str:
    """``--home`` when not given: the firmware's own SITL default (ArduPilot's CMAC; PX4's Zurich,
    which windback's own vehicle uses too)."""
    if firmware == "ardupilot":
        from sitl_vehicle.firmware.origin import ARDUPILOT_DEFAULT_HOME
        return ARDUPILOT_DEFAULT_HOME
    return DEFAULT_HOME


def check_common_options(args: argparse.Namespace) -> tuple[tuple[float, float, float], GeoPoint]:
    """The options both kinds of ``sitl`` take, checked: seed, parent pid, spawn, heading and
    home. Returns (spawn N, E, D, home); raises CliValueError."""
    if args.seed < 0:
        raise CliValueError("--seed", str(args.seed), "must be >= 0")
    if args.parent_pid is not None and args.parent_pid <= 0:
        raise CliValueError("--parent-pid", str(args.parent_pid), "must be a process id > 0")
    spawn = parse_spawn(args.spawn)
    home = parse_home(args.home if args.home is not None else default_home(getattr(args, "firmware", None)))
    if not math.isfinite(args.spawn_yaw_deg):
        raise CliValueError("--spawn-yaw-deg", str(args.spawn_yaw_deg), "must be finite")
    return spawn, home


def install_stop(stop, parent_pid: int | None) -> None:
    """Call ``stop()`` on SIGINT and SIGTERM, and (``parent_pid``) once that process has exited,
    by sending ourselves SIGTERM from the watch thread."""
    def _stop(signum: int, frame: object) -> None:
        stop()
    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    if parent_pid is not None:
        def _parent_exited(message: str) -> None:
            print(f"sitl: {message}: stopping", flush=True)
            os.kill(os.getpid(), signal.SIGTERM)
        watch_parent(parent_pid, _parent_exited)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    argv = join_number_lists(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(argv)          # exits 2 on unknown options / bad types
    if args.firmware:
        from sitl_vehicle.firmware.run import run_firmware
        return run_firmware(args)
    # the physics packages are imported here so that --help stays fast
    from sitl_vehicle.params import ParamsError
    from sitl_vehicle.physics.wind import WorldError, load_world
    from sitl_vehicle.simulator import Simulator
    from sitl_vehicle.wire.server import VehicleServer

    try:
        spawn, home = check_common_options(args)
        api_url = parse_link_url(args.api_url)
        gcs_url = None if args.gcs_url.strip().lower() in ("", "none") else parse_link_url(args.gcs_url)
        key = read_signing_key(args.signing_key_file) if args.signing_key_file else None
        radio = RadioConfig.from_options(args.link_loss, args.link_delay_ms, args.link_jitter_ms)
        params = vehicle_params(args)
        world = load_world(args.world, seed=args.seed)
        sim = Simulator(params, world, seed=args.seed, spawn_ned_m=spawn,
                        spawn_yaw_rad=math.radians(args.spawn_yaw_deg))
    except (WireError, ParamsError, WorldError) as exc:
        print(f"sitl: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT

    try:
        api = Link("api", api_url, signing_key=key, link_id=API_LINK_ID)
        gcs = Link("gcs", gcs_url, signing_key=key, link_id=GCS_LINK_ID) if gcs_url else None
    except OSError as exc:
        print(f"sitl: cannot open link: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    server = VehicleServer(sim, api, gcs, LocalProjection(home), lockstep=args.lockstep,
                           radio=radio, seed=args.seed, allow_other_senders=args.allow_other_senders)

    wake_r, wake_w = socket.socketpair()
    wake_r.setblocking(False)
    wake_w.setblocking(False)
    signal.set_wakeup_fd(wake_w.fileno())
    server.set_wakeup_socket(wake_r)

    install_stop(server.stop, args.parent_pid)  # the handler wakes the server through the wakeup fd

    links = " ".join(f"{ep.role} {ep.link.url} (from {ep.link.local_address[0]}:{ep.link.local_address[1]})"
                     for ep in server.endpoints)
    print(f"sitl ready: {links}; world {world.name}; {'lockstep' if args.lockstep else 'real-time'}; "
          f"seed {args.seed}; signing {'on' if key else 'off'}"
          f"{'; radio link ' + radio.describe() if radio.active else ''}", flush=True)
    try:
        server.run()
    finally:
        s = server.summary()
        rejected = ", ".join(f"{k} {v}" for k, v in sorted(s["rejected"].items())) or "none"
        print(f"sitl stopped: simulated {s['sim_time_s']:.3f} s, {s['steps']} steps, "
              f"late steps {s['late_steps']} (slipped {s['slipped_steps']}), messages in {s['messages_in']} "
              f"out {s['messages_out']}, rejected inputs: {rejected}; wire {s['wire_us_per_tick']:.0f} us "
              f"per 20 ms tick (build {s['build_us_per_tick']:.0f}, send {s['send_us_per_tick']:.0f}), "
              f"simulator {s['sim_us_per_step']:.0f} us per step", flush=True)
        for name, r in s["radio"].items():
            print(f"sitl radio {name}: {r['datagrams']} datagrams, lost {r['lost']} ({100 * r['loss_fraction']:.1f} %), "
                  f"delay {r['delay_mean_ms']:.1f} ms mean ({r['delay_min_ms']:.1f} .. {r['delay_max_ms']:.1f})",
                  flush=True)
        for ep in server.endpoints:
            ep.link.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
