"""One round-trip flight as a function: ``fly(mission, options) -> FlightResult`` is the whole of ``gcs fly``.

``gcs experiment`` calls it once per flight. It opens the link (starting the SITL child with
``--sitl``), runs ``preflight`` (heartbeat, streams, parameters), flies ``runner.FlightRunner``'s
state machine, and writes the run directory (``rundir``). It validates nothing itself (the
mission is already a checked ``Mission``) and raises only for "cannot fly at all":
``NoLinkError`` (no heartbeat, exit 3), ``LinkError``/``SitlError`` (no transport, no SITL).
Everything that goes wrong once the vehicle is there ends as an aborted flight
(``FlightResult.aborted``, exit 4) with the run directory written; a flight that cannot start
(or is interrupted before it flies) still leaves report.json saying why.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from groundstation.app import plot_workers, preflight, rundir
from groundstation.app.exitcodes import EXIT_ABORTED, EXIT_OK
from groundstation.app.mission import Mission
from groundstation.app.runner import FlightRunner
from groundstation.app.safety import Abort
from groundstation.app.sitl_process import SitlConfig, SitlError, SitlProcess, reserve_udp_port
from groundstation.app.stop_signals import interrupt_reason
from groundstation.link.connection import Connection, LinkError, PymavlinkTransport, load_signing_key
from groundstation.link.profiles import get_profile
from groundstation.link.session import NoLinkError, Session
from groundstation.link.telemetry import Telemetry
from groundstation.method import dmap

HEARTBEAT_TIMEOUT_S = 10.0
"""Wall seconds to wait for the vehicle's first HEARTBEAT before giving up (exit 3)."""
SITL_HEARTBEAT_TIMEOUT_S = 30.0
"""The same with ``--sitl``: the child needs a few seconds to import numpy/scipy and start."""


@dataclass(frozen=True)
class FlyOptions:
    """How to fly a mission (the command line's options, for ``fly``)."""

    sitl: bool = False  # start the SITL as a child process with the mission's sitl block
    lockstep: bool = False  # with sitl: ``sitl --lockstep``
    connect: str | None = None  # override the mission's connection URL
    return_mode: str | None = None  # override return.mode
    out_dir: str | os.PathLike | None = None  # default runs/<UTC time>-<mission>/
    overwrite: bool = False  # an out_dir that holds a run: replace it (else rundir.RunDirError)
    runs_root: str | os.PathLike = "runs"
    dashboard: bool = True  # live dashboard when stdout is a TTY
    heartbeat_timeout_s: float | None = None  # default HEARTBEAT_TIMEOUT_S (SITL_HEARTBEAT_TIMEOUT_S with sitl)
    ready_timeout_s: float | None = None  # override the mission's ready_timeout_s (wall s for the vehicle to be ready)
    sitl_world: str | None = None  # override sitl.world
    sitl_seed: int | None = None  # override sitl.seed
    sitl_command: tuple[str, ...] | None = None  # how to run sitl (default: the installed script)
    signing_key_file: str | None = None  # override the mission's signing_key_file
    write_plots: bool = True
    console: Any = None  # a rich Console for messages and the display
    display: Any = None  # a Display (dashboard.Display protocol); default dashboard.make_display
    quiet: bool = False  # no messages (the display still runs unless display is given)
    transport: Any = None  # an open connection.Transport to use instead of the URL (tests, embedding)
    prior_map: Any = None  # a DisturbanceMap of earlier trips (``--map``): merged with this trip's record (method.trips)
    plot_workers: int = 0  # with write_plots: processes that import matplotlib while the vehicle flies (plot_workers)


@dataclass(frozen=True)
class FlightResult:
    """What a flight produced."""

    run_dir: Path
    report: dict
    aborted: bool
    abort_reason: str | None
    vehicle_time_s: float  # vehicle seconds from the first tick to the last
    wall_time_s: float  # wall seconds over the same ticks
    ticks: int

    @property
    def exit_code(self) -> int:
        return EXIT_ABORTED if self.aborted else EXIT_OK


class _NullDisplay:
    """Shows nothing (until the real display starts, and for embedding)."""

    def start(self) -> None: ...
    def update(self, status) -> None: ...
    def stop(self, final=None) -> None: ...


def _make_display(options: FlyOptions, console):
    if options.display is not None:
        return options.display
    from groundstation.app import dashboard  # rich.live: only when a display is shown

    return dashboard.make_display(options.dashboard, console)


FIRMWARE_CONNECT_TIMEOUT_S = 30.0
"""Wall seconds for a firmware started with ``--sitl`` to open its MAVLink port (ArduPilot's TCP
5760 opens within a second of launch; PX4's UDP link needs no connection)."""


def _open_firmware(mission: Mission, options: FlyOptions, say):
    """``--sitl`` with ``sitl.firmware``: the physics and the firmware (firmware_rig), and the
    mission's connection to the firmware. The truth link's transport rides on the rig."""
    from groundstation.app.firmware_rig import FirmwareConfig, FirmwareRig, free_px4_instance, px4_connection

    if options.lockstep:
        raise SitlError("--lockstep flies windback's own autopilot; a firmware and the physics run in lockstep "
                        "with each other at real time (drop --lockstep)")
    truth = PymavlinkTransport("udpin:127.0.0.1:0")
    a = mission.route.a_ned_m
    s = mission.sitl
    instance = free_px4_instance() if s.firmware == "px4" else 0
    connection = px4_connection(mission.connection, instance) if s.firmware == "px4" else mission.connection
    cfg = FirmwareConfig(firmware=s.firmware, world=s.world, seed=s.seed, spawn_ned_m=(a[0], a[1]),
                         truth_url=f"udpout:127.0.0.1:{truth.local_port}", airframe=s.airframe or "iris",
                         vibration=s.vibration, instance=instance)
    try:
        rig = FirmwareRig(cfg, list(options.sitl_command) if options.sitl_command else None, truth_transport=truth)
    except BaseException:
        truth.close()
        raise
    say(f"starting {s.firmware} firmware on windback's physics: world {cfg.world}, airframe {cfg.airframe}, "
        f"seed {cfg.seed}" + (f", PX4 instance {instance} (another PX4 holds instance 0)" if instance else ""))
    try:
        rig.start()
        deadline = time.monotonic() + FIRMWARE_CONNECT_TIMEOUT_S
        while True:
            try:
                transport = PymavlinkTransport(connection)
                break
            except LinkError:
                rig.check()
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
    except BaseException:
        rig.stop()
        rig.cleanup_log()
        raise
    return transport, connection, rig


def _open_link(mission: Mission, options: FlyOptions, key_file: str | None, say):
    """The transport, its URL and the SITL child (``--sitl``; None otherwise), started."""
    if options.sitl and mission.sitl.firmware is not None:
        return _open_firmware(mission, options, say)
    if options.sitl:
        transport = PymavlinkTransport("udpin:127.0.0.1:0")
        port = transport.local_port
        a = mission.route.a_ned_m
        gcs_sink = reserve_udp_port()  # held while the child runs: no other flight can bind it
        cfg = SitlConfig(world=mission.sitl.world, seed=mission.sitl.seed, api_url=f"udpout:127.0.0.1:{port}",
                         gcs_url=f"udpout:127.0.0.1:{gcs_sink.getsockname()[1]}", spawn_ned_m=(a[0], a[1]),
                         lockstep=options.lockstep, signing_key_file=key_file, link_loss=mission.sitl.link_loss,
                         link_delay_ms=mission.sitl.link_delay_ms, link_jitter_ms=mission.sitl.link_jitter_ms,
                         vibration=mission.sitl.vibration, params=mission.sitl.airframe)
        sitl = SitlProcess(cfg, list(options.sitl_command) if options.sitl_command else None)
        sitl.reserved.append(gcs_sink)
        radio = (f", radio {cfg.link_delay_ms:g} +- {cfg.link_jitter_ms:g} ms each way, {100 * cfg.link_loss:g} % loss"
                 if cfg.link_loss or cfg.link_delay_ms or cfg.link_jitter_ms else "")
        say(f"starting sitl: world {cfg.world}, seed {cfg.seed}{', lockstep' if cfg.lockstep else ''}{radio}"
            f"{', airframe ' + cfg.params if cfg.params else ''}")
        try:
            sitl.start()
        except BaseException:  # a stop signal may arrive just after the child started: stop it too
            sitl.stop()
            sitl.cleanup_log()
            transport.close()
            raise
        return transport, f"udpin:127.0.0.1:{port}", sitl
    if options.transport is not None:
        return options.transport, "the given transport", None
    return PymavlinkTransport(mission.connection), mission.connection, None


def fly(mission: Mission, options: FlyOptions = FlyOptions()) -> FlightResult:
    """Fly ``mission`` once and write its run directory (module docstring).

    Raises RunDirError (``out_dir`` holds something, before anything starts), NoLinkError (no
    heartbeat in time), LinkError (the connection cannot be opened), SitlError (the SITL child
    failed); the last three with report.json written, saying why.
    """
    workers = (plot_workers.PlotWorkers(options.plot_workers)
               if options.write_plots and options.plot_workers > 0 else None)
    try:
        return _fly(mission, options, workers)
    finally:
        if workers is not None:
            workers.close()


def _fly(mission: Mission, options: FlyOptions, workers: plot_workers.PlotWorkers | None) -> FlightResult:
    from rich.console import Console

    console = options.console if options.console is not None else Console()

    def say(text: str) -> None:
        if not options.quiet:
            console.print(text, markup=False, highlight=False)

    if options.return_mode is not None:
        mission = mission.with_return_mode(options.return_mode)
    if options.connect is not None:
        mission = mission.with_connection(options.connect)
    if options.sitl_world is not None or options.sitl_seed is not None:
        mission = mission.with_sitl(options.sitl_world, options.sitl_seed)
    profile = get_profile(mission.autopilot)
    key_file = options.signing_key_file or mission.signing_key_file
    signing_key = load_signing_key(key_file) if key_file else None

    run_dir = rundir.make_run_dir(mission.name, options.out_dir, options.runs_root, options.overwrite)
    say(f"run directory: {run_dir}")
    sitl: SitlProcess | None = None
    connection: Connection | None = None
    runner: FlightRunner | None = None
    display = None
    drag_source = None
    wall_start = time.monotonic()

    def report(aborted: bool, reason: str | None) -> dict:
        facts = runner.facts() if runner is not None else rundir.FlightFacts(wall_time_s=time.monotonic() - wall_start)
        return rundir.write_report(run_dir, mission, aborted, reason, facts, sitl_flown=options.sitl,
                                   lockstep=options.lockstep, connection=connection, sitl=sitl,
                                   rotor_drag_source=drag_source)

    try:
        transport, url, sitl = _open_link(mission, options, key_file, say)
        kdtree_import = dmap.prefetch_kdtree()  # while the vehicle answers (a SITL child starts)
        connection = Connection(transport, tlog_path=run_dir / rundir.TLOG_FILE, signing_key=signing_key)
        session = Session(connection)
        truth = getattr(sitl, "truth_transport", None)
        if truth is not None:  # a firmware's physics sends TRUE_FD on a link of its own
            session.add_source(Connection(truth))
        telemetry = Telemetry(session)
        session.decode_only_handled()
        timeout_s = options.heartbeat_timeout_s or (SITL_HEARTBEAT_TIMEOUT_S if options.sitl else HEARTBEAT_TIMEOUT_S)
        say(f"waiting for a vehicle on {url} ...")
        ready = preflight.prepare(session, telemetry, mission, profile, url, timeout_s, say,
                                  check=sitl.check if sitl is not None else None)
        mission, drag_source = ready.mission, ready.rotor_drag_source
        runner = FlightRunner(mission, session, telemetry, profile, run_dir, _NullDisplay(), say,
                              world=mission.sitl.world if options.sitl else None,
                              ready_timeout_s=options.ready_timeout_s,
                              spin_up_s=(profile.arming_delay_s, ready.spin_up_s), prior_map=options.prior_map)
        runner.warnings.extend(ready.warnings)  # the display shows each once
        display = _make_display(options, console)
        runner.display = display
        if workers is not None:
            _start_workers(workers, say)
        display.start()
        kdtree_import.join()
        runner.run()
    except preflight.NotReadyError as exc:  # exit 3 at the command line; the run directory says why
        if display is not None:
            display.stop(runner.final_status() if runner is not None else None)
        _finish(connection, sitl)
        report(True, str(exc))
        raise
    except preflight.SetupRefused as exc:
        result = report(True, str(exc))
        _finish(connection, sitl)
        return FlightResult(run_dir, result, True, str(exc), 0.0, 0.0, 0)
    except BaseException as exc:
        if display is not None:
            display.stop(runner.final_status() if runner is not None else None)
            display = None
        _finish(connection, sitl)
        # the run directory says why there is no flight (no heartbeat, a SITL that would not
        # start, an interrupt while connecting) or why it ended (a bug mid-flight: keep what was flown)
        try:
            report(True, failure_reason(exc))
        except Exception as write_exc:  # noqa: BLE001 - the original error is the one raised
            say(f"warning: report.json not written: {write_exc}")
        raise
    if display is not None:
        display.stop(runner.final_status())
    _finish(connection, sitl)
    result = report(runner.aborted, runner.abort_reason)
    if options.write_plots and not runner.link_lost:
        rundir.write_plots(run_dir, say, workers)
    return FlightResult(run_dir, result, runner.aborted, runner.abort_reason, runner.times.vehicle_time_s,
                        runner.times.wall_time_s, runner.times.ticks)


def _start_workers(workers: plot_workers.PlotWorkers, say) -> None:
    """Start the plot workers as the flight starts: after the SITL's own start-up, which they
    would slow (started with the command, their imports made the whole command 0.15 s slower
    than started here; docs/benchmarks.md). One that cannot start leaves the plots to be drawn
    inline."""
    try:
        workers.start()
    except OSError as exc:
        say(f"plot workers not started ({exc}); the plots are drawn after the landing")
        workers.close()


def failure_reason(exc: BaseException) -> str:
    """report.json's ``abort_reason`` for an exception that ended ``fly``: the error's own
    message where it is an expected one (it names the link, the SITL or the signal), else
    ``internal error: TYPE: MESSAGE``."""
    if isinstance(exc, KeyboardInterrupt):
        return interrupt_reason(exc)
    if isinstance(exc, (NoLinkError, LinkError, SitlError)):
        return f"did not start: {exc}"
    return f"internal error: {type(exc).__name__}: {exc}"


def _finish(connection: Connection | None, sitl: SitlProcess | None) -> None:
    if connection is not None:
        connection.close()
    if sitl is not None:
        sitl.stop()
        sitl.cleanup_log()


__all__ = ["FlyOptions", "FlightResult", "FlightRunner", "fly", "Abort", "NoLinkError", "LinkError", "SitlError",
           "HEARTBEAT_TIMEOUT_S"]
