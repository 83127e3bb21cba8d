"""``gcs experiment``: the paper's comparison of return modes, flown as repeated whole round trips.

For every variant (return mode) and every repeat ``i`` (seed ``first_seed + i``), one whole
flight: take-off, its own outbound leg flown with ``baseline`` and recorded, hold, the return in
that variant, landing. Every variant sees seed ``s`` in repeat ``s``, so all of them meet the
same turbulence and the same sensor noise. Each flight also gets its still-air twin: the same
mission, seed and variant in the ``still`` world. The wind-induced error of a leg is

    wind RMSE = sqrt( mean_k |e_k - e_k^still|^2 ),   e_k = p_k - p_ref,k  (3-D, NED, m)

over the leg's ticks k (DESIGN "What a flight writes"): the part of the error that the wind
causes, without the vehicle's own lag and drag at speed and the sensor noise, which the twin
shares. Lockstep makes the ticks of the two flights line up exactly; :func:`wind_rmse_m` checks
that they do (same tick times, same phases) and raises :class:`TickMismatchError` otherwise.

The paper's first comparison (section IV.C.1: the estimate in feedback lowers the error at the
slow speed) is flown as an extra set, ``slow_comparison``: the same mission with the return leg
at the outbound's speed (0.1 m/s on the shipped missions), returned in ``pd`` and in ``baseline``,
with their twins. The return then is a slow leg through the jet flown without and with the live
estimate, as the paper's Fig. 7, while every outbound stays ``baseline`` as DESIGN requires.

Output, under ``--out DIR`` (default ``runs/<UTC time>-<mission>-experiment/``)::

    DIR/experiment.json                       figures (DESIGN's fields plus extras)
    DIR/plots/return_rmse.png                 return RMSE per variant, mean +- std
    DIR/plots/error_vs_time.png               |p - p_ref| of one repeat of every variant
    DIR/<world>/<variant>/seed<s>/            one run directory per flight (gcs fly's files)
    DIR/still/<variant>/seed<s>/              its still-air twin
    DIR/slow/<world>/<variant>/seed<s>/       the slow-return comparison (and slow/still/...)
    DIR/slow/<mission>_slow.yaml              the mission those flights flew

This module flies the experiment: ``experiment_plan`` lays out its flights (options, plans,
outcomes, errors), ``experiment_figures`` turns the outcomes into experiment.json and the summary
tables, and ``experiment_plots`` draws the pictures; it imports from those two, never from this
module, and ``gcs experiment`` hands its ``write_plots`` in as ``ExperimentOptions.draw_plots``.
The public names of all three are importable from here.

Flights run one after the other in this process (``jobs`` 1), or up to ``jobs`` at once in
worker processes (``experiment_pool``), each with its own SITL on its own free ports
(``flight.fly`` chooses them). In lockstep a flight is a function of its mission and seed, so the
flights, and with them experiment.json's figures, are the same either way; the outcomes are
kept in the plan's order, whatever order the flights finish in.
"""

from __future__ import annotations

import os
import shutil
import signal
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from groundstation.app import runlog
from groundstation.app.atomic import write_json_atomic
from groundstation.app.exitcodes import EXIT_ABORTED, EXIT_OK
from groundstation.app.experiment_pool import FlightJob, FlightNotFlown, FlightSummary, fly_job, make_pool, signal_number
from groundstation.app.experiment_figures import (TIME_MATCH_S, build_experiment_json, print_summary, reduction_pct,
                                                  reduction_words, summary_stats, wind_rmse_m)
from groundstation.app.experiment_plan import (DEFAULT_FIRST_SEED, DEFAULT_REPEATS, DEFAULT_VARIANTS, SLOW_VARIANTS,
                                               STILL_WORLD, ExperimentError, ExperimentInterrupted, ExperimentOptions,
                                               FlightOutcome, FlightPlan, TickMismatchError, plan_flights,
                                               slow_mission, world_dir_name, write_slow_mission_file)
from groundstation.app.mission import RETURN_MODES, Mission
from groundstation.app.stop_signals import interrupt_reason

INTERRUPTED_PREFIX = "interrupted"
"""flight.fly's abort reason after Ctrl-C, SIGTERM or SIGHUP starts with this (the vehicle was
landed; ``stop_signals.interrupt_reason``)."""


@dataclass
class ExperimentResult:
    out_dir: Path
    data: dict  # experiment.json
    outcomes: list[FlightOutcome]
    plots: list[Path]

    @property
    def exit_code(self) -> int:
        return EXIT_ABORTED if self.data.get("aborted_flights") else EXIT_OK


# -- running -----------------------------------------------------------------------------------
EXPERIMENT_FILE = "experiment.json"


def make_out_dir(mission: Mission, options: ExperimentOptions) -> Path:
    """``--out DIR`` (created if needed) or a new ``runs/<UTC time>-<mission>-experiment/``.

    A DIR that is not empty is refused (RunDirError), so no flight of an earlier experiment is
    mixed into this one's; with ``options.overwrite`` an earlier experiment's directory (it holds
    experiment.json) is emptied first. Anything else is never removed."""
    from groundstation.app.rundir import RunDirError, new_run_dir, refuse_used_dir

    if options.out_dir is not None:
        out = Path(options.out_dir)
        if options.overwrite and out.is_dir() and any(out.iterdir()):
            if not (out / EXPERIMENT_FILE).is_file():
                raise RunDirError(f"{out}: --overwrite replaces an experiment, but it holds no {EXPERIMENT_FILE}: "
                                  "nothing removed")
            for p in out.iterdir():
                shutil.rmtree(p) if p.is_dir() and not p.is_symlink() else p.unlink()
        refuse_used_dir(out, "experiment")
        out.mkdir(parents=True, exist_ok=True)
        return out
    return new_run_dir(options.runs_root, f"{mission.name}-experiment")


def fly_one(plan: FlightPlan, options: ExperimentOptions, console) -> FlightOutcome:
    """Fly one planned flight in this process and read back its flight.csv."""
    return read_outcome(plan, fly_job(_job(plan, options), console))


def _job(plan: FlightPlan, options: ExperimentOptions) -> FlightJob:
    return FlightJob(plan, sitl=options.sitl, lockstep=options.lockstep, flight_plots=options.flight_plots,
                     sitl_command=options.sitl_command, fly=options.fly)


def read_outcome(plan: FlightPlan, summary: FlightSummary) -> FlightOutcome:
    """A flown flight's outcome: its summary and the leg RMSEs from its flight.csv (read here,
    whichever process flew it, so the figures are computed one way)."""
    table = None
    legs: dict = {}
    csv_path = Path(summary.run_dir) / "flight.csv"
    try:
        table = runlog.read_flight_csv(csv_path)
        speeds = {"outbound": plan.mission.outbound.speed_m_s, "return": plan.mission.return_leg.speed_m_s}
        legs = {leg: m.rmse_m for leg, m in runlog.leg_metrics(table, speeds).items()}
    except runlog.RunFileError:
        table = None
    return FlightOutcome(plan, summary.aborted, summary.abort_reason, legs, summary.vehicle_time_s,
                         summary.wall_time_s, table, summary.rotor_drag_1_s)


def run_experiment(mission: Mission, options: ExperimentOptions = ExperimentOptions(),
                   argv: Sequence[str] | None = None) -> ExperimentResult:
    """Fly every planned flight, write experiment.json and the plots; returns the result.

    With ``options.jobs`` > 1 (or a given ``options.pool``) up to that many flights are in the
    air at once, each in a worker process with its own SITL; the outcomes are put back in the
    plan's order, so experiment.json is what a serial run writes (module docstring).

    Raises ExperimentError (a twin whose ticks do not line up), ExperimentInterrupted (Ctrl-C,
    SIGTERM, SIGHUP: the flights in the air landed, experiment.json holds what was flown), and
    whatever ``flight.fly`` raises for a flight that cannot start (NoLinkError, LinkError,
    SitlError; the other flights in the air land first).
    """
    from rich.console import Console

    console = options.console if options.console is not None else Console()

    def say(text: str) -> None:
        if not options.quiet:
            console.print(text, markup=False, highlight=False, soft_wrap=True)

    if not options.sitl:
        raise ExperimentError("--sitl is required: an experiment sets the world and the seed of every flight and "
                              "flies still-air twins, which only the simulated vehicle can do")
    bad = [v for v in options.variants if v not in RETURN_MODES]
    if bad or not options.variants:
        raise ExperimentError(f"--variants: each must be one of {', '.join(RETURN_MODES)}, got "
                              f"{','.join(options.variants) or 'nothing'}")
    if options.repeats < 1:
        raise ExperimentError(f"--repeats: must be >= 1, got {options.repeats}")
    if isinstance(options.jobs, bool) or not isinstance(options.jobs, int) or options.jobs < 1:
        raise ExperimentError(f"--jobs: must be an integer >= 1, got {options.jobs!r}")
    out_dir = make_out_dir(mission, options)
    if options.slow_comparison:
        write_slow_mission_file(mission, out_dir / "slow" / f"{slow_mission(mission).name}.yaml")
    plans = plan_flights(mission, options, out_dir)
    if not options.lockstep:
        say("note: without --lockstep a flight and its still-air twin do not tick in step; the wind-induced "
            "figures pair them on the time since each leg began, interpolated (experiment.json twins_aligned)")
    if mission.sitl.firmware is not None and options.jobs > 1:
        raise ExperimentError(f"jobs {options.jobs}: a {mission.sitl.firmware} firmware flight uses the firmware's "
                              "fixed ports; fly them one at a time (jobs 1)")
    n_variants, n_repeats = len(options.variants), options.repeats
    pool = options.pool if options.pool is not None else make_pool(options.jobs, console)
    in_parallel = f", {pool.jobs} at a time" if pool.jobs > 1 else ""
    say(f"experiment {mission.name}: {len(plans)} flights ({n_variants} variant{'s' if n_variants > 1 else ''} x "
        f"{n_repeats} repeat{'s' if n_repeats > 1 else ''}, each with its still-air twin{', plus the slow comparison' if options.slow_comparison else ''}) "
        f"in {out_dir}{in_parallel}")
    wall0 = time.monotonic()
    flown: dict[int, FlightOutcome] = {}

    def outcomes() -> list[FlightOutcome]:  # in the plan's order, whatever order they finished in
        return [flown[i] for i in sorted(flown)]

    try:
        stopped, error = _fly_all(plans, options, pool, flown, say)
    except BaseException as exc:
        _write_partial(mission, options, outcomes(), out_dir, time.monotonic() - wall0, argv,
                       f"{type(exc).__name__}: {exc}")
        raise
    finally:
        if options.pool is None:
            pool.close()
    if error is not None:
        _write_partial(mission, options, outcomes(), out_dir, time.monotonic() - wall0, argv,
                       f"{type(error).__name__}: {error}")
        raise error
    if stopped is not None:
        _write_partial(mission, options, outcomes(), out_dir, time.monotonic() - wall0, argv, stopped)
        raise ExperimentInterrupted(f"{stopped} after {len(flown)} of {len(plans)} flights; what was flown is in "
                                    f"{out_dir / 'experiment.json'}")
    try:
        data = build_experiment_json(mission, options, outcomes(), out_dir, time.monotonic() - wall0, argv)
    except ExperimentError as exc:  # e.g. a twin whose ticks do not line up: say so in the file too
        _write_partial(mission, options, outcomes(), out_dir, time.monotonic() - wall0, argv, str(exc))
        raise
    write_json_atomic(out_dir / EXPERIMENT_FILE, data)
    plots: list[Path] = []
    if options.draw_plots is not None:
        try:
            plots = list(options.draw_plots(out_dir, data, outcomes()))
        except Exception as exc:  # a picture must never cost the figures
            say(f"warning: plots not drawn: {type(exc).__name__}: {exc}")
    return ExperimentResult(out_dir, data, outcomes(), plots)


def _fly_all(plans: Sequence[FlightPlan], options: ExperimentOptions, pool, flown: dict, say
             ) -> tuple[str | None, BaseException | None]:
    """Fly ``plans`` in ``pool``, at most ``pool.jobs`` at once, filling ``flown`` (plan index ->
    outcome); returns (why it stopped early or None, the error that stopped it or None).

    A stop (Ctrl-C, SIGTERM, SIGHUP here, or a flight that reports one) or an error ends the
    submitting; the flights in the air are interrupted (they land) and waited for, and each
    further stop is passed on to them (it interrupts their landing, as a second Ctrl-C does)."""
    pending = list(enumerate(plans))
    running: dict = {}  # handle -> (plan index, plan, wall start)
    stopped: str | None = None
    error: BaseException | None = None

    def halt(signum: int) -> None:
        pending.clear()
        pool.interrupt(signum)

    while pending or running:
        try:
            while pending and len(running) < pool.jobs:
                i, plan = pending.pop(0)
                running[pool.submit(_job(plan, options))] = (i, plan, time.monotonic())
            for handle in pool.wait(list(running)):
                i, plan, t0 = running.pop(handle)
                try:
                    summary = pool.result(handle)
                except Exception as exc:  # noqa: BLE001 - a flight that could not start: land the others, then raise
                    if error is None:
                        error = exc
                        halt(signal.SIGTERM)
                    continue
                if isinstance(summary, FlightNotFlown):
                    if stopped is None and error is None:
                        stopped = summary.reason
                        halt(signal.SIGINT)
                    continue
                outcome = read_outcome(plan, summary)
                flown[i] = outcome
                ret = outcome.legs_rmse_m.get("return")
                status = f"ABORTED: {outcome.abort_reason}" if outcome.aborted else (
                    f"return {ret * 1000:.1f} mm" if ret is not None else "no return leg")
                say(f"[{len(flown)}/{len(plans)}] {plan.group:4s} {plan.world + (' again' if plan.floor else ''):8s} "
                    f"{plan.variant:8s} seed {plan.seed}: "
                    f"{status} ({time.monotonic() - t0:.1f} s)")
                if options.on_flight is not None:
                    options.on_flight(len(flown), len(plans), outcome)
                if outcome.aborted and (outcome.abort_reason or "").startswith(INTERRUPTED_PREFIX) and stopped is None:
                    stopped = outcome.abort_reason  # Ctrl-C or a stop signal; the flight landed; fly no more
                    halt(signal.SIGINT)
        except KeyboardInterrupt as exc:
            stopped = stopped or interrupt_reason(exc)
            halt(signal_number(exc))
    return stopped, error


def _write_partial(mission: Mission, options: ExperimentOptions, outcomes: Sequence[FlightOutcome], out_dir: Path,
                   wall_time_s: float, argv, reason: str) -> None:
    """experiment.json of an experiment that stopped early, marked ``incomplete`` (best effort)."""
    try:
        data = build_experiment_json(mission, options, outcomes, out_dir, wall_time_s, argv)
    except Exception as exc:  # e.g. a twin that does not line up: keep the flights' list at least
        data = {"mission": mission.name, "world": options.world or mission.sitl.world, "repeats": options.repeats,
                "flights": [{"run_dir": os.path.relpath(o.plan.run_dir, out_dir), "aborted": o.aborted}
                            for o in outcomes], "figures_error": str(exc)}
    data["incomplete"] = reason
    try:
        write_json_atomic(out_dir / EXPERIMENT_FILE, data)
    except OSError:
        pass


# The experiment's public names, wherever they are defined: callers import them from here.
__all__ = ["ExperimentOptions", "ExperimentResult", "ExperimentError", "ExperimentInterrupted", "TickMismatchError",
           "FlightPlan", "FlightOutcome", "run_experiment", "plan_flights", "wind_rmse_m", "summary_stats",
           "reduction_pct", "reduction_words", "build_experiment_json", "print_summary", "slow_mission",
           "world_dir_name", "write_slow_mission_file", "make_out_dir", "fly_one", "read_outcome", "STILL_WORLD", "SLOW_VARIANTS",
           "TIME_MATCH_S", "DEFAULT_VARIANTS", "DEFAULT_REPEATS", "DEFAULT_FIRST_SEED", "INTERRUPTED_PREFIX"]
