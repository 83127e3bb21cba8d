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

Flights run one after the other (a SITL and a ground station per flight take the machine's two
cores), each SITL on its own free ports (``flight.fly`` chooses them).
"""

from __future__ import annotations

import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from groundstation.app import runlog
from groundstation.app.atomic import write_json_atomic
from groundstation.app.exitcodes import EXIT_ABORTED, EXIT_OK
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
class _NullDisplay:
    def start(self) -> None: ...
    def update(self, status) -> None: ...
    def stop(self, final=None) -> None: ...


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
    """Fly one planned flight and read back its flight.csv."""
    from groundstation.app.flight import FlyOptions, fly

    fly_fn = options.fly or fly
    fo = FlyOptions(sitl=options.sitl, lockstep=options.lockstep, out_dir=plan.run_dir, dashboard=False,
                    write_plots=options.flight_plots, console=console, display=_NullDisplay(), quiet=True,
                    sitl_command=options.sitl_command)
    result = fly_fn(plan.mission, fo)
    table = None
    legs: dict = {}
    csv_path = Path(result.run_dir) / "flight.csv"
    try:
        table = runlog.read_flight_csv(csv_path)
        speeds = {"outbound": plan.mission.outbound.speed_m_s, "return": plan.mission.return_leg.speed_m_s}
        legs = {leg: m.rmse_m for leg, m in runlog.leg_metrics(table, speeds).items()}
    except runlog.RunFileError:
        table = None
    report = result.report if isinstance(getattr(result, "report", None), dict) else {}
    drag = (report.get("vehicle") or {}).get("rotor_drag_1_s")
    return FlightOutcome(plan, bool(result.aborted), result.abort_reason, legs, float(result.vehicle_time_s),
                         float(result.wall_time_s), table, drag)


def run_experiment(mission: Mission, options: ExperimentOptions = ExperimentOptions(),
                   argv: Sequence[str] | None = None) -> ExperimentResult:
    """Fly every planned flight, write experiment.json and the plots; returns the result.

    Raises ExperimentError (a twin whose ticks do not line up), and whatever ``flight.fly``
    raises for a flight that cannot start (NoLinkError, LinkError, SitlError).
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
    out_dir = make_out_dir(mission, options)
    if options.slow_comparison:
        write_slow_mission_file(mission, out_dir / "slow" / f"{slow_mission(mission).name}.yaml")
    plans = plan_flights(mission, options, out_dir)
    if not options.lockstep:
        say("warning: without --lockstep a flight and its still-air twin may not tick in step; the wind-induced "
            "figures then stop the experiment with an error")
    n_variants, n_repeats = len(options.variants), options.repeats
    say(f"experiment {mission.name}: {len(plans)} flights ({n_variants} variant{'s' if n_variants > 1 else ''} x "
        f"{n_repeats} repeat{'s' if n_repeats > 1 else ''}, each with its still-air twin{', plus the slow comparison' if options.slow_comparison else ''}) "
        f"in {out_dir}")
    outcomes: list[FlightOutcome] = []
    wall0 = time.monotonic()
    stopped: str | None = None
    try:
        for i, plan in enumerate(plans, 1):
            t0 = time.monotonic()
            outcome = fly_one(plan, options, console)
            outcomes.append(outcome)
            ret = outcome.legs_rmse_m.get("return")
            status = f"ABORTED: {outcome.abort_reason}" if outcome.aborted else (
                f"return {ret * 1000:.1f} mm" if ret is not None else "no return leg")
            say(f"[{i}/{len(plans)}] {plan.group:4s} {plan.world:8s} {plan.variant:8s} seed {plan.seed}: {status} "
                f"({time.monotonic() - t0:.1f} s)")
            if outcome.aborted and (outcome.abort_reason or "").startswith(INTERRUPTED_PREFIX):
                stopped = outcome.abort_reason  # Ctrl-C or a stop signal; the flight landed; fly no more
                break
    except KeyboardInterrupt as exc:
        stopped = interrupt_reason(exc)
    except BaseException as exc:
        _write_partial(mission, options, outcomes, out_dir, time.monotonic() - wall0, argv,
                       f"{type(exc).__name__}: {exc}")
        raise
    if stopped is not None:
        _write_partial(mission, options, outcomes, out_dir, time.monotonic() - wall0, argv, stopped)
        raise ExperimentInterrupted(f"{stopped} after {len(outcomes)} of {len(plans)} flights; what was flown is in "
                                    f"{out_dir / 'experiment.json'}")
    try:
        data = build_experiment_json(mission, options, outcomes, out_dir, time.monotonic() - wall0, argv)
    except ExperimentError as exc:  # e.g. a twin whose ticks do not line up: say so in the file too
        _write_partial(mission, options, outcomes, out_dir, time.monotonic() - wall0, argv, str(exc))
        raise
    write_json_atomic(out_dir / EXPERIMENT_FILE, data)
    plots: list[Path] = []
    if options.draw_plots is not None:
        try:
            plots = list(options.draw_plots(out_dir, data, outcomes))
        except Exception as exc:  # a picture must never cost the figures
            say(f"warning: plots not drawn: {type(exc).__name__}: {exc}")
    return ExperimentResult(out_dir, data, outcomes, plots)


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
           "world_dir_name", "write_slow_mission_file", "make_out_dir", "fly_one", "STILL_WORLD", "SLOW_VARIANTS",
           "TIME_MATCH_S", "DEFAULT_VARIANTS", "DEFAULT_REPEATS", "DEFAULT_FIRST_SEED", "INTERRUPTED_PREFIX"]
