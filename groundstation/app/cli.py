"""The ``gcs`` command: ``fly``, ``report``, ``map show``, ``experiment`` and ``sweep``.

Every error is caught here once and printed as one line naming its origin; the exit code says
what kind it was (DESIGN "Command line"):

- 0 done
- 2 bad input: the mission file, an option, a world the SITL rejects (the message names the
  file, the key and the problem)
- 3 no link: no vehicle heartbeat in time, a connection that cannot be opened, a SITL that
  would not start
- 4 the flight was aborted (safety, a refused command, Ctrl-C, SIGTERM or SIGHUP); the run
  directory is written
- 128 + the signal's number (130 Ctrl-C, 143 SIGTERM, 129 SIGHUP) when stopped before the
  flight began; the run directory says so

SIGTERM and SIGHUP are handled as Ctrl-C is (``stop_signals``). ``gcs experiment`` exits the
same way (4: a flight aborted, its figures leave it out), with 130 when interrupted (the flight
in progress lands, no more are flown) and 1 when a flight and its still-air twin do not tick in
step; ``gcs sweep`` as ``gcs experiment``. ``--ray`` without Ray installed is bad input (2, saying
``pip install -e '.[ray]'``), a Ray cluster that cannot be reached is no link (3).
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Sequence

from groundstation.app.exitcodes import EXIT_BAD_INPUT, EXIT_INTERNAL, EXIT_INTERRUPTED, EXIT_NO_LINK
from groundstation.app.experiment import DEFAULT_FIRST_SEED, DEFAULT_REPEATS, DEFAULT_VARIANTS
from groundstation.app.mission import RETURN_MODES, MissionError, load_mission
from groundstation.app.stop_signals import interrupt_exit_code, interrupt_reason, stop_signals_interrupt
from groundstation.app.terminal import make_console
from windback_schema import add_version_option


def _error(command: str, message: str, code: int) -> int:
    print(f"{command}: {message}", file=sys.stderr)
    return code


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gcs", description="windback ground station: fly round trips through wind over MAVLink, "
                                "record the disturbance on the way out, feed it forward on the way back.")
    add_version_option(parser)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    fly = sub.add_parser("fly", help="fly a mission's round trip",
                         description="Fly MISSION.yaml once: connect, take off, outbound (record the map), hold, "
                                     "return (the chosen mode), land. Writes a run directory.")
    fly.add_argument("mission", metavar="MISSION.yaml")
    fly.add_argument("--sitl", action="store_true", help="start the simulated vehicle (the mission's sitl block)")
    fly.add_argument("--lockstep", action="store_true", help="with --sitl: run the simulation in lockstep "
                                                             "(as fast as possible, deterministic)")
    fly.add_argument("--connect", metavar="URL", help="vehicle connection, overrides the mission's "
                                                      "(udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, /dev/tty...); "
                                                      "not with --sitl")
    fly.add_argument("--return-mode", choices=RETURN_MODES, help="overrides the mission's return.mode")
    fly.add_argument("--out", metavar="DIR", help="run directory (default runs/<UTC time>-<mission>/); "
                                                  "refused if it is not empty, unless --overwrite")
    fly.add_argument("--overwrite", action="store_true", help="with --out: replace the run in DIR (its files are "
                                                              "removed first; anything else in DIR refuses)")
    fly.add_argument("--no-dashboard", action="store_true", help="plain progress lines instead of the live dashboard")
    fly.add_argument("--no-plots", action="store_true", help="no plots/ (matplotlib in two more processes; 0.3-0.7 s after the landing); "
                                                             "`gcs report RUN_DIR` draws them later")
    fly.add_argument("--world", metavar="NAME|PATH", help="with --sitl: overrides the mission's sitl.world")
    fly.add_argument("--seed", type=int, metavar="N", help="with --sitl: overrides the mission's sitl.seed")
    fly.add_argument("--signing-key-file", metavar="F", help="MAVLink 2 signing key file (64 hex digits or 32 raw "
                                                             "bytes), overrides the mission's")
    fly.add_argument("--map", metavar="MAP.npz", dest="prior_map",
                     help="a map of earlier trips of this route (a run's map.npz): this trip's outbound is merged "
                          "with it, the return flies on the merged map, and map.npz holds it")
    _link_arguments(fly)
    fly.add_argument("--heartbeat-timeout", type=float, metavar="S",
                     help="seconds to wait for the vehicle's heartbeat (default 10, 30 with --sitl)")
    fly.add_argument("--ready-timeout", type=float, metavar="S",
                     help="seconds to wait for the vehicle to be ready to fly (a local position, pre-arm checks "
                          "passing); overrides the mission's ready_timeout_s (default 90)")
    fly.set_defaults(func=_fly)

    report = sub.add_parser("report", help="summary and plots of a run directory",
                            description="Read a run directory back: redraw plots/*.png from flight.csv and map.npz "
                                        "and print the summary (each leg's RMSE, the phases, the warnings, the "
                                        "abort reason, the files). Exits 0 (a missing map.npz or true force is "
                                        "only a note), or 2 naming the file when report.json or flight.csv is "
                                        "missing or corrupt, or map.npz is corrupt.")
    report.add_argument("run_dir", metavar="RUN_DIR")
    report.set_defaults(func=_report)

    map_p = sub.add_parser("map", help="disturbance maps")
    map_sub = map_p.add_subparsers(dest="map_command", metavar="ACTION")
    map_sub.required = True
    show = map_sub.add_parser("show", help="what a map.npz holds, and a picture of it",
                              description="Print what MAP.npz holds (samples, time span, extent, force and torque "
                                          "ranges, meta) and draw it to MAP.png beside it. Exits 0, or 2 naming the "
                                          "file when it is missing or not a valid map.")
    show.add_argument("path", metavar="MAP.npz")
    show.set_defaults(func=_map_show)

    exp = sub.add_parser("experiment", help="fly the paper's comparison (several return modes, repeats)",
                         description="Fly MISSION.yaml once per return mode and repeat (repeat i with seed i for "
                                     "every mode), each flight with its still-air twin, plus the paper's slow "
                                     "pd/baseline comparison; write experiment.json, the plots and one run "
                                     "directory per flight.")
    exp.add_argument("mission", metavar="MISSION.yaml")
    exp.add_argument("--sitl", action="store_true", help="fly the simulated vehicle (required: the experiment "
                                                         "sets each flight's world and seed)")
    exp.add_argument("--lockstep", action="store_true", help="with --sitl: lockstep simulation (fast, "
                                                             "deterministic; the twins' ticks line up)")
    exp.add_argument("--variants", type=_variant_list, default=DEFAULT_VARIANTS, metavar="LIST",
                     help=f"comma-separated return modes (default {','.join(DEFAULT_VARIANTS)})")
    exp.add_argument("--repeats", type=_positive_int, default=DEFAULT_REPEATS, metavar="N",
                     help=f"repeats per variant (default {DEFAULT_REPEATS})")
    exp.add_argument("--first-seed", type=_nonnegative_int, default=DEFAULT_FIRST_SEED, metavar="S",
                     help=f"seed of the first repeat (default {DEFAULT_FIRST_SEED}; repeat i flies S + i - 1)")
    exp.add_argument("--world", metavar="NAME|PATH", help="overrides the mission's sitl.world")
    _link_arguments(exp)
    exp.add_argument("--out", metavar="DIR", help="experiment directory (default runs/<UTC time>-<mission>-experiment/); "
                                                  "refused if it is not empty, unless --overwrite")
    exp.add_argument("--overwrite", action="store_true", help="with --out: replace the experiment in DIR (emptied "
                                                              "first; a DIR without experiment.json refuses)")
    exp.add_argument("--no-slow-comparison", action="store_true",
                     help="skip the paper's first comparison (pd vs baseline with the return at the outbound's speed)")
    exp.add_argument("--twins-floor", action="store_true",
                     help="fly every still-air twin twice: experiment.json's twins_floor gives what two still-air "
                          "flights differ by (a firmware does not repeat itself) and the wind-induced figures "
                          "with it taken out")
    exp.add_argument("--jobs", type=_positive_int, default=None, metavar="N",
                     help="flights in the air at once, each in its own process with its own SITL (default: the "
                          f"number of cores, {default_jobs()} here; with --ray the cluster's CPUs); the figures "
                          "are those of --jobs 1")
    exp.add_argument("--ray", metavar="ADDRESS", help="fly the flights as tasks on a Ray cluster (ray.init's "
                                                      "address: auto, HOST:PORT, ray://HOST:PORT, or local for a "
                                                      "new local instance); needs pip install -e '.[ray]'")
    exp.add_argument("--flight-plots", action="store_true", help="also draw every flight's own plots/")
    exp.add_argument("--no-plots", action="store_true", help="no experiment plots")
    exp.set_defaults(func=_experiment)

    sw = sub.add_parser("sweep", help="a grid of experiments over mission and world parameters, one table",
                        description="Fly an experiment (baseline and map, each flight with its still-air twin) at "
                                    "every point of SWEEP.yaml's grid, in lockstep with the simulated vehicle; write "
                                    "sweep.csv (one row per point: the reductions of map against baseline and the "
                                    "wind's share of the return error), the plots and one experiment directory per "
                                    "point. A rerun with the same --out skips the finished points. The file's "
                                    "format: docs/guide.md \"gcs sweep\".")
    sw.add_argument("sweep", metavar="SWEEP.yaml")
    sw.add_argument("--out", metavar="DIR", help="sweep directory (default runs/<UTC time>-<name>-sweep/); an "
                                                 "earlier sweep's directory is resumed")
    sw.add_argument("--jobs", type=_positive_int, default=None, metavar="N",
                    help=f"flights in the air at once (default: the number of cores, {default_jobs()} here; with "
                         "--ray the cluster's CPUs)")
    sw.add_argument("--ray", metavar="ADDRESS", help="fly the flights as tasks on a Ray cluster (as for gcs "
                                                     "experiment --ray); needs pip install -e '.[ray]'")
    sw.add_argument("--no-plots", action="store_true", help="no plots")
    sw.set_defaults(func=_sweep)
    return parser


def default_jobs() -> int:
    """``--jobs`` by default: the machine's cores (``os.cpu_count()``, 1 where it is unknown)."""
    return os.cpu_count() or 1


def _make_pool(cmd: str, args: argparse.Namespace, console, one_at_a_time: bool = False):
    """The flights' pool for ``--jobs``/``--ray``: (pool, None), or (None, exit code) after saying why.
    ``one_at_a_time``: the flights cannot share the machine (a firmware's fixed ports), so the
    default is one job and more is refused."""
    if one_at_a_time and (args.ray is not None or (args.jobs or 1) > 1):
        return None, _error(cmd, "a mission whose sitl block names a firmware flies one flight at a time (the "
                                 "firmware's ports are fixed): drop --jobs/--ray", EXIT_BAD_INPUT)
    if args.ray is None:
        from groundstation.app.experiment_pool import make_pool
        return make_pool(args.jobs or (1 if one_at_a_time else default_jobs()), console), None
    from groundstation.app.experiment_ray import RayUnavailable, make_ray_pool
    try:
        return make_ray_pool(args.ray, args.jobs), None
    except RayUnavailable as exc:
        return None, _error(cmd, str(exc), EXIT_BAD_INPUT if exc.missing else EXIT_NO_LINK)


def _variant_list(text: str) -> tuple[str, ...]:
    items = tuple(v.strip() for v in text.split(",") if v.strip())
    bad = [v for v in items if v not in RETURN_MODES]
    if not items:
        raise argparse.ArgumentTypeError(f"each variant must be one of {', '.join(RETURN_MODES)}, got {text!r}")
    if bad:
        raise argparse.ArgumentTypeError(f"unknown variant{'s' if len(bad) > 1 else ''} {', '.join(map(repr, bad))} "
                                         f"in {text!r}: each must be one of {', '.join(RETURN_MODES)}")
    if len(set(items)) != len(items):
        raise argparse.ArgumentTypeError(f"a variant is repeated in {text!r}")
    return items


def _positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {n}")
    return n


def _nonnegative_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
    if n < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {n}")
    return n


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``gcs`` console script; returns the exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2), message already printed
        return int(exc.code) if isinstance(exc.code, int) else EXIT_BAD_INPUT
    try:
        with stop_signals_interrupt():
            return int(args.func(args))
    except KeyboardInterrupt as exc:
        return _error("gcs", interrupt_reason(exc), interrupt_exit_code(exc))


def _link_arguments(p: argparse.ArgumentParser) -> None:
    """The SITL's radio and vibration (``sitl --link-*``, ``--[no-]vibration``), over the mission's sitl block."""
    p.add_argument("--link-loss", type=float, metavar="P", help="with --sitl: each datagram lost with probability P "
                                                                  "(both ways); overrides sitl.link_loss")
    p.add_argument("--link-delay-ms", type=float, metavar="D", help="with --sitl: each datagram delayed D ms "
                                                                      "(both ways); overrides sitl.link_delay_ms")
    p.add_argument("--link-jitter-ms", type=float, metavar="J", help="with --sitl: +- J ms uniform on the delay; "
                                                                       "overrides sitl.link_jitter_ms")
    p.add_argument("--vibration", action=argparse.BooleanOptionalAction, default=None,
                   help="with --sitl: rotor vibration in the accelerometer on or off; overrides sitl.vibration")


def _with_link(args: argparse.Namespace, mission):
    """The mission with the command line's radio and vibration; MissionError names the option."""
    given = {k: getattr(args, k) for k in ("link_loss", "link_delay_ms", "link_jitter_ms", "vibration")}
    if all(v is None for v in given.values()):
        return mission
    return mission.with_link(given["link_loss"], given["link_delay_ms"], given["link_jitter_ms"], given["vibration"],
                             origin="--link-loss/--link-delay-ms/--link-jitter-ms")


def _run_exit_code(exc: BaseException) -> int | None:
    """DESIGN's exit code for an error that flying a mission raises (a flight, an experiment's, a
    sweep's): 2 bad input (mission, signing key, run directory, a SITL that refused its options),
    3 no link (no vehicle, a link that failed, a SITL that did not start); None for any other."""
    from groundstation.app.rundir import RunDirError
    from groundstation.app.sitl_process import SitlError
    from groundstation.link.connection import LinkError, SigningKeyError
    from groundstation.link.session import NoLinkError

    if isinstance(exc, (MissionError, SigningKeyError, RunDirError)):
        return EXIT_BAD_INPUT
    if isinstance(exc, (NoLinkError, LinkError)):
        return EXIT_NO_LINK
    if isinstance(exc, SitlError):
        return EXIT_BAD_INPUT if exc.returncode == 2 else EXIT_NO_LINK
    return None


def _fly(args: argparse.Namespace) -> int:
    from groundstation.app.flight import FlyOptions, fly
    from groundstation.app import plot_workers
    from groundstation.app.preflight import NotReadyError
    from groundstation.link.connection import SigningKeyError, load_signing_key

    cmd = "gcs fly"
    try:
        mission = load_mission(args.mission)
        if args.return_mode:
            mission = mission.with_return_mode(args.return_mode)
        if args.connect:
            mission = mission.with_connection(args.connect)
        mission = _with_link(args, mission)
    except MissionError as exc:
        return _error(cmd, str(exc), EXIT_BAD_INPUT)
    if not args.sitl and any(getattr(args, k) is not None for k in ("link_loss", "link_delay_ms", "link_jitter_ms",
                                                                    "vibration")):
        return _error(cmd, "--link-*/--vibration: only with --sitl (they configure the simulated vehicle)",
                      EXIT_BAD_INPUT)
    if args.lockstep and not args.sitl:
        return _error(cmd, "--lockstep: only with --sitl (an external `sitl --lockstep` needs no option here)",
                      EXIT_BAD_INPUT)
    if args.connect and args.sitl:
        return _error(cmd, "--connect: not with --sitl (the child SITL is reached on a free port of its own)",
                      EXIT_BAD_INPUT)
    for opt, value in (("--world", args.world), ("--seed", args.seed)):
        if value is not None and not args.sitl:
            return _error(cmd, f"{opt}: only with --sitl", EXIT_BAD_INPUT)
    if args.seed is not None and args.seed < 0:
        return _error(cmd, f"--seed: must be >= 0, got {args.seed}", EXIT_BAD_INPUT)
    for opt, value in (("--heartbeat-timeout", args.heartbeat_timeout), ("--ready-timeout", args.ready_timeout)):
        if value is not None and not value > 0:
            return _error(cmd, f"{opt}: must be > 0, got {value}", EXIT_BAD_INPUT)
    if args.signing_key_file is not None:  # the mission's own key file is checked with the mission
        try:
            load_signing_key(args.signing_key_file)
        except SigningKeyError as exc:
            return _error(cmd, f"--signing-key-file: {exc}", EXIT_BAD_INPUT)
    if args.overwrite and not args.out:
        return _error(cmd, "--overwrite: only with --out (a default run directory is always new)", EXIT_BAD_INPUT)
    prior_map = None
    if args.prior_map is not None:
        from groundstation.app.mapfile import MapFileError, load_map
        try:
            prior_map = load_map(args.prior_map)
        except MapFileError as exc:
            return _error(cmd, f"--map: {exc}", EXIT_BAD_INPUT)
    console = make_console()
    options = FlyOptions(sitl=args.sitl, lockstep=args.lockstep, out_dir=args.out, overwrite=args.overwrite,
                         dashboard=not args.no_dashboard, sitl_world=args.world, sitl_seed=args.seed, signing_key_file=args.signing_key_file,
                         heartbeat_timeout_s=args.heartbeat_timeout, ready_timeout_s=args.ready_timeout,
                         console=console, prior_map=prior_map, write_plots=not args.no_plots,
                         plot_workers=plot_workers.default_count())
    try:
        result = fly(mission, options)
    except NotReadyError as exc:
        return _error(cmd, str(exc), EXIT_NO_LINK)
    except KeyboardInterrupt as exc:
        return _error(cmd, interrupt_reason(exc), interrupt_exit_code(exc))
    except Exception as exc:
        code = _run_exit_code(exc)
        if code is None:  # a bug: still one line, with the type
            return _error(cmd, f"internal error: {type(exc).__name__}: {exc}", EXIT_INTERNAL)
        return _error(cmd, str(exc), code)
    try:
        from groundstation.app import report
        report.print_summary(result.run_dir, console, show_warnings=False)  # the display showed each once
    except Exception as exc:
        console.print(f"(summary unavailable: {exc})", markup=False, highlight=False)
    if result.aborted:
        print(f"{cmd}: aborted: {result.abort_reason}", file=sys.stderr)
    console.print(f"run directory: {result.run_dir}", markup=False, highlight=False, soft_wrap=True)
    return result.exit_code


def _experiment(args: argparse.Namespace) -> int:
    """``gcs experiment``: returns the exit code (0 done, 2 bad input, 3 no link, 4 a flight aborted)."""
    from groundstation.app import experiment, experiment_plots

    cmd = "gcs experiment"
    if not args.sitl:
        return _error(cmd, "--sitl is required: an experiment sets the world and the seed of every flight and flies "
                           "still-air twins, which only the simulated vehicle can do", EXIT_BAD_INPUT)
    try:
        mission = _with_link(args, load_mission(args.mission))
    except MissionError as exc:
        return _error(cmd, str(exc), EXIT_BAD_INPUT)
    if args.overwrite and not args.out:
        return _error(cmd, "--overwrite: only with --out (a default experiment directory is always new)",
                      EXIT_BAD_INPUT)
    console = make_console()
    pool, code = _make_pool(cmd, args, console, one_at_a_time=mission.sitl.firmware is not None)
    if pool is None:
        return code
    options = experiment.ExperimentOptions(
        sitl=True, lockstep=args.lockstep, variants=tuple(args.variants), repeats=args.repeats,
        first_seed=args.first_seed, out_dir=args.out, overwrite=args.overwrite, world=args.world, slow_comparison=not args.no_slow_comparison,
        twins_floor=args.twins_floor,
        flight_plots=args.flight_plots, draw_plots=None if args.no_plots else experiment_plots.write_plots,
        console=console, jobs=pool.jobs, pool=pool)
    try:
        result = experiment.run_experiment(mission, options)
    except experiment.ExperimentInterrupted as exc:
        return _error(cmd, str(exc), EXIT_INTERRUPTED)
    except experiment.TickMismatchError as exc:
        return _error(cmd, str(exc), EXIT_INTERNAL)
    except experiment.ExperimentError as exc:
        return _error(cmd, str(exc), EXIT_BAD_INPUT)
    except Exception as exc:
        code = _run_exit_code(exc)
        if code is None:
            raise
        return _error(cmd, str(exc), code)
    finally:
        pool.close()
    experiment.print_summary(result.data, console)
    for p in result.plots:
        console.print(f"plot: {p}", markup=False, highlight=False, soft_wrap=True)
    console.print(f"experiment directory: {result.out_dir}", markup=False, highlight=False, soft_wrap=True)
    return result.exit_code


def _sweep(args: argparse.Namespace) -> int:
    """``gcs sweep``: 0 done, 2 bad input, 3 no link, 4 a flight aborted, 130/143 interrupted."""
    from groundstation.app import sweep, sweep_plots
    from groundstation.app.experiment import ExperimentError, TickMismatchError
    from groundstation.app.exitcodes import EXIT_ABORTED, EXIT_OK

    cmd = "gcs sweep"
    try:
        spec = sweep.load_sweep(args.sweep)
    except (sweep.SweepError, MissionError) as exc:
        return _error(cmd, str(exc), EXIT_BAD_INPUT)
    console = make_console()
    pool, code = _make_pool(cmd, args, console)
    if pool is None:
        return code
    options = sweep.SweepOptions(out_dir=args.out, jobs=pool.jobs, pool=pool, console=console,
                                 draw_plots=None if args.no_plots else sweep_plots.write_plots)
    try:
        result = sweep.run_sweep(spec, options)
    except sweep.SweepInterrupted as exc:
        return _error(cmd, str(exc), EXIT_INTERRUPTED)
    except TickMismatchError as exc:
        return _error(cmd, str(exc), EXIT_INTERNAL)
    except (sweep.SweepError, ExperimentError) as exc:
        return _error(cmd, str(exc), EXIT_BAD_INPUT)
    except Exception as exc:
        code = _run_exit_code(exc)
        if code is None:
            raise
        return _error(cmd, str(exc), code)
    finally:
        pool.close()
    for f in result.files:
        console.print(f"wrote {f}", markup=False, highlight=False, soft_wrap=True)
    console.print(f"sweep directory: {result.out_dir}", markup=False, highlight=False, soft_wrap=True)
    aborted = sum(int(r.get("aborted_flights") or 0) for r in result.rows)
    if aborted:
        print(f"{cmd}: {aborted} flight(s) aborted (left out of their point's figures)", file=sys.stderr)
    return EXIT_ABORTED if aborted else EXIT_OK


def _report(args: argparse.Namespace) -> int:
    from groundstation.app import report
    return report.report_command(args.run_dir, make_console())


def _map_show(args: argparse.Namespace) -> int:
    from groundstation.app import report
    return report.map_show_command(args.path, make_console())


def console_main() -> None:
    """The ``gcs`` console script: :func:`main`, then the process ends at once.

    Every file a command writes is complete, fsynced and closed when ``main`` returns (``atomic``),
    so the interpreter's own shutdown (0.3-0.5 s with numpy, scipy and pymavlink loaded) only
    delays the exit code: after a lost link the user must learn within link_timeout_s + 1 s that
    the vehicle is on its own (docs/reliability.md). Tests call ``main``, which returns."""
    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":  # pragma: no cover
    console_main()
