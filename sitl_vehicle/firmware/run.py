"""``sitl --firmware px4|ardupilot``: windback's physics, wind and sensors for a real firmware.

Parses the firmware options, builds the physics and the bridge, and runs it until SIGINT or
SIGTERM (or the ``--parent-pid`` process's exit). Exit codes as ``sitl``: 0 stopped, 2 bad
input, 3 the firmware connection failed (PX4 never connected or stopped answering).
"""

from __future__ import annotations

import argparse
import math
import sys

from sitl_vehicle.wire.errors import CliValueError, WireError

DEFAULT_TRUTH_URL = "udpout:127.0.0.1:14600"
DEFAULT_FIRMWARE_URL = {"px4": "tcp:127.0.0.1:4560", "ardupilot": "udp:127.0.0.1:9002"}
EXIT_BAD_INPUT = 2
EXIT_FIRMWARE_LINK = 3


def _host_port(option: str, text: str, scheme: str, expected: str, lowest_port: int) -> tuple[str, int]:
    """``SCHEME:HOST:PORT`` for ``option`` to (host, port); ``expected`` is the error's wording."""
    parts = text.strip().split(":")
    if len(parts) != 3 or parts[0] != scheme or not parts[1]:
        raise CliValueError(option, text, expected)
    try:
        port = int(parts[2])
    except ValueError:
        raise CliValueError(option, text, "port must be a number") from None
    if not lowest_port <= port <= 65535:
        raise CliValueError(option, text, f"port must be in {lowest_port}..65535")
    return parts[1], port


def parse_firmware_url(firmware: str, text: str) -> tuple[str, int]:
    """``tcp:HOST:PORT`` (px4) or ``udp:HOST:PORT`` (ardupilot) to (host, port); port 0: any free one."""
    want = "tcp" if firmware == "px4" else "udp"
    return _host_port("--firmware-url", text, want, f"expected {want}:HOST:PORT for --firmware {firmware}", 0)


def parse_origin_url(text: str) -> str:
    """``tcp:HOST:PORT`` of ArduPilot's MAVLink port for ``--origin-url``, checked (pymavlink's form)."""
    _host_port("--origin-url", text, "tcp", "expected tcp:HOST:PORT (ArduPilot SITL's SERIAL1 is "
               "tcp:127.0.0.1:5762) or none", 1)
    return text.strip()


def _refuse_own_autopilot_options(args: argparse.Namespace) -> None:
    """Options that configure windback's own autopilot or its links mean nothing with a firmware."""
    if args.lockstep:
        raise CliValueError("--lockstep", "", "the firmware and the physics run in lockstep with each other; "
                            "--lockstep (per ground-station setpoint) applies to windback's own autopilot only")
    if args.signing_key_file:
        raise CliValueError("--signing-key-file", args.signing_key_file, "signing is the firmware's (its own parameters)")
    if args.link_loss or args.link_delay_ms or args.link_jitter_ms:
        raise CliValueError("--link-loss/--link-delay-ms/--link-jitter-ms", "",
                            "the radio model sits on windback's own vehicle links; with a firmware, put it between "
                            "the firmware and the ground station")


def run_firmware(args: argparse.Namespace) -> int:
    from sitl_vehicle.firmware import FirmwareLinkError
    from sitl_vehicle.firmware.physics import FirmwarePhysics
    from sitl_vehicle.firmware.truth import TruthLink
    from sitl_vehicle.params import ParamsError
    from sitl_vehicle.physics.wind import WorldError, load_world
    from sitl_vehicle.wire.cli import check_common_options, install_stop, vehicle_params
    from sitl_vehicle.wire.geo import LocalProjection
    from sitl_vehicle.wire.link import parse_link_url

    try:
        _refuse_own_autopilot_options(args)
        spawn, home = check_common_options(args)
        if not 1 <= args.truth_sysid <= 255:
            raise CliValueError("--truth-sysid", str(args.truth_sysid), "must be a MAVLink system id, 1..255")
        if not (math.isfinite(args.speed) and args.speed >= 0.0):
            raise CliValueError("--speed", str(args.speed), "must be >= 0 (0: as fast as the firmware answers)")
        listen = parse_firmware_url(args.firmware, args.firmware_url or DEFAULT_FIRMWARE_URL[args.firmware])
        truth_text = DEFAULT_TRUTH_URL if args.truth_url is None else args.truth_url
        truth_url = None if truth_text.strip().lower() in ("", "none") else parse_link_url(truth_text)
        origin_url = None
        if args.firmware == "ardupilot":
            from sitl_vehicle.firmware.origin import DEFAULT_ORIGIN_URL
            origin_text = DEFAULT_ORIGIN_URL if args.origin_url is None else args.origin_url.strip()
            if origin_text.lower() not in ("", "none"):
                origin_url = parse_origin_url(origin_text)
        elif args.origin_url is not None:
            raise CliValueError("--origin-url", args.origin_url, "applies to --firmware ardupilot only (PX4's "
                                "local frame is the motion-capture pose's, the world's)")
        params = vehicle_params(args)
        world = load_world(args.world, seed=args.seed)
        physics = FirmwarePhysics(params, world, seed=args.seed, spawn_ned_m=spawn,
                                  spawn_yaw_rad=math.radians(args.spawn_yaw_deg))
    except (WireError, ParamsError, WorldError) as exc:
        print(f"sitl: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT

    def log(line: str) -> None:
        print(line, flush=True)

    try:
        truth = TruthLink(truth_url, system_id=args.truth_sysid) if truth_url is not None else None
        if args.firmware == "px4":
            from sitl_vehicle.firmware.px4 import Px4Bridge
            bridge = Px4Bridge(physics, LocalProjection(home), listen=listen, speed=args.speed,
                               truth=truth, log=log)
        else:
            from sitl_vehicle.firmware.ardupilot import ArduPilotBridge
            bridge = ArduPilotBridge(physics, listen=listen, truth=truth, log=log)
    except OSError as exc:
        print(f"sitl: cannot open the firmware link {listen[0]}:{listen[1]}: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT

    install_stop(bridge.stop, args.parent_pid)
    origin = None
    if origin_url is not None:
        from sitl_vehicle.firmware.origin import OriginSetter
        origin = OriginSetter(origin_url, home, log=log).start()

    print(f"sitl ready: firmware {args.firmware} on {listen[0]}:{bridge.port}; world {world.name}; "
          f"airframe {args.params or 'windback'} ({params.mass_kg:g} kg, {params.max_thrust_total_n:g} N); "
          f"truth {truth_text}; seed {args.seed}", flush=True)
    code = 0
    try:
        bridge.run()
    except FirmwareLinkError as exc:
        print(f"sitl: firmware link: {exc}", file=sys.stderr, flush=True)
        code = EXIT_FIRMWARE_LINK
    finally:
        print(f"sitl stopped: firmware {args.firmware}, simulated {physics.t_s:.3f} s, {physics.steps} steps, "
              f"{bridge.stats.firmware_messages} firmware messages"
              f"{', truth samples ' + str(truth.sent) if truth is not None else ''}", flush=True)
        if truth is not None:
            truth.close()
        if origin is not None:
            origin.stop()
    return code


__all__ = ["run_firmware", "parse_firmware_url", "DEFAULT_TRUTH_URL", "DEFAULT_FIRMWARE_URL"]
