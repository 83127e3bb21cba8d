"""experiment.json from the flights' outcomes (statistics, the wind-induced error against the
still-air twins, reductions against ``baseline``) and its summary tables on the terminal."""

from __future__ import annotations

import os
import platform
import shlex
import time
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from groundstation.app import runlog
from groundstation.app.experiment_plan import (DEFAULT_FIRST_SEED, SLOW_VARIANTS, STILL_WORLD, ExperimentError,
                                               ExperimentOptions, FlightOutcome, TickMismatchError, slow_mission)
from groundstation.app.mission import Mission

TIME_MATCH_S = 1e-6
"""Two ticks line up when their times differ by less than this, s (times are multiples of 1 ms)."""


# -- statistics --------------------------------------------------------------------------------
def summary_stats(values: Sequence[float]) -> dict:
    """``{"mean", "std", "values"}`` of the given figures.

    ``std`` is the sample standard deviation (ddof = 1), 0.0 for a single value; an empty list
    gives ``None`` for both (JSON has no NaN).
    """
    v = [float(x) for x in values]
    if not v:
        return {"mean": None, "std": None, "values": []}
    a = np.asarray(v, dtype=float)
    std = float(a.std(ddof=1)) if len(v) > 1 else 0.0
    return {"mean": float(a.mean()), "std": std, "values": v}


def reduction_pct(variant_mean: float | None, baseline_mean: float | None) -> float | None:
    """``100 (1 - variant / baseline)``: how much lower the variant's mean is, percent
    (``None`` when either is missing or the baseline is zero)."""
    if variant_mean is None or baseline_mean is None or not baseline_mean:
        return None
    return 100.0 * (1.0 - float(variant_mean) / float(baseline_mean))


# -- the wind-induced error --------------------------------------------------------------------
ALIGN_TICKS = "ticks"
ALIGN_TIME = "vehicle time, interpolated"
"""How a flight is paired with its still-air twin (experiment.json ``twins_aligned``): tick by
tick (lockstep: the same ticks at the same times, checked), or where the ticks cannot line up
(real time, a firmware) on the time since the leg began, the twin's error interpolated linearly
at the flight's ticks over the span both flew."""


def wind_rmse_time_aligned_m(wind: runlog.FlightTable, still: runlog.FlightTable, leg: str,
                             names: tuple[str, str] = ("flight", "still-air twin")) -> float:
    """RMSE over ``leg`` of ``|e(t) - e_still(t)|`` (m), e = p - p_ref (3-D), t the time since each
    flight's leg began; the twin's error is interpolated at the flight's ticks, over the span both
    legs cover. Raises ExperimentError for a leg that either did not fly."""
    iw, i0 = runlog.leg_rows(wind, leg), runlog.leg_rows(still, leg)
    if len(iw) < 2 or len(i0) < 2:
        raise ExperimentError(f"{leg} leg: {names[0] if len(iw) < 2 else names[1]} did not fly it")
    tw = wind.columns["t_s"][iw] - wind.columns["t_s"][iw[0]]
    t0 = still.columns["t_s"][i0] - still.columns["t_s"][i0[0]]
    ew = wind.vec("pos", "m")[iw] - wind.vec("ref", "m")[iw]
    e0 = still.vec("pos", "m")[i0] - still.vec("ref", "m")[i0]
    keep = tw <= t0[-1]
    e0_at = np.column_stack([np.interp(tw[keep], t0, e0[:, k]) for k in range(3)])
    d = np.linalg.norm(ew[keep] - e0_at, axis=1)
    return float(np.sqrt(np.mean(d * d)))


def wind_rmse_m(wind: runlog.FlightTable, still: runlog.FlightTable, leg: str,
                names: tuple[str, str] = ("flight", "still-air twin"), align: str = ALIGN_TICKS) -> float:
    """RMSE over ``leg`` of ``|e_k - e_k^still|`` (m), e = p - p_ref (3-D).

    The two flights must have the same ticks on the leg: the same number, at the same times
    (within :data:`TIME_MATCH_S`). Raises :class:`TickMismatchError` naming both (``names``)
    otherwise, and :class:`ExperimentError` for a leg that neither flew. ``align=ALIGN_TIME``
    pairs them on time instead (:func:`wind_rmse_time_aligned_m`).
    """
    if align == ALIGN_TIME:
        return wind_rmse_time_aligned_m(wind, still, leg, names)
    iw, i0 = runlog.leg_rows(wind, leg), runlog.leg_rows(still, leg)
    if len(iw) != len(i0):
        raise TickMismatchError(f"{leg} leg: {names[0]} has {len(iw)} ticks, {names[1]} has {len(i0)}: the ticks "
                                "do not line up (fly with --lockstep)")
    if len(iw) == 0:
        raise ExperimentError(f"{leg} leg: neither {names[0]} nor {names[1]} flew it")
    tw, t0 = wind.columns["t_s"][iw], still.columns["t_s"][i0]
    bad = np.nonzero(np.abs(tw - t0) > TIME_MATCH_S)[0]
    if len(bad):
        j = int(bad[0])
        raise TickMismatchError(f"{leg} leg: tick {j} is at t = {tw[j]:.3f} s in {names[0]} but {t0[j]:.3f} s in "
                                f"{names[1]}: the ticks do not line up (fly with --lockstep)")
    return runlog.twin_rmse_m(wind, still, leg)


# -- experiment.json ---------------------------------------------------------------------------
def _pair_figures(outcomes: Sequence[FlightOutcome], group: str, variants: Sequence[str],
                  seeds: Sequence[int], align: str = ALIGN_TICKS) -> tuple[dict, list[dict]]:
    """Per variant: the four figures over the seeds whose flight and twin both completed."""
    by_key = {(o.plan.variant, o.plan.seed, o.plan.twin): o for o in outcomes
              if o.plan.group == group and not o.plan.floor}
    variants_out: dict = {}
    per_flight: list[dict] = []
    for variant in variants:
        figs: dict[str, list[float]] = {"return_rmse_m": [], "outbound_rmse_m": [], "return_wind_rmse_m": [],
                                        "outbound_wind_rmse_m": []}
        used_seeds = []
        for seed in seeds:
            fl, tw = by_key.get((variant, seed, False)), by_key.get((variant, seed, True))
            if fl is None or tw is None or fl.aborted or tw.aborted or fl.table is None or tw.table is None:
                continue
            names = (str(fl.plan.run_dir), str(tw.plan.run_dir))
            row = {"variant": variant, "seed": seed,
                   "return_rmse_m": fl.legs_rmse_m.get("return"), "outbound_rmse_m": fl.legs_rmse_m.get("outbound"),
                   "return_wind_rmse_m": wind_rmse_m(fl.table, tw.table, "return", names, align),
                   "outbound_wind_rmse_m": wind_rmse_m(fl.table, tw.table, "outbound", names, align),
                   "still_return_rmse_m": tw.legs_rmse_m.get("return"),
                   "still_outbound_rmse_m": tw.legs_rmse_m.get("outbound")}
            for k in figs:
                figs[k].append(row[k])
            used_seeds.append(seed)
            per_flight.append(row)
        variants_out[variant] = {k: summary_stats(v) for k, v in figs.items()}
        variants_out[variant]["seeds"] = used_seeds
    return variants_out, per_flight


def _floor_figures(outcomes: Sequence[FlightOutcome], variants: Sequence[str], seeds: Sequence[int],
                   per_seed: Sequence[dict], align: str) -> dict:
    """experiment.json ``twins_floor``: per variant, the wind-induced figure between a still-air
    twin and its second flight (what the vehicle's own non-repeatability adds to every
    wind-induced figure), and the wind-induced return figure with it taken out.

    If a flight's error is the wind's effect plus the vehicle's non-repeating part, and two
    flights' non-repeating parts are independent draws of one process, the expected square of
    the wind-induced figure is the wind's effect squared plus the floor squared; so per seed
    ``sqrt(max(w^2 - f^2, 0))`` estimates the wind's effect alone (noisy per seed: one draw of
    each). Seeds whose three flights all completed."""
    by_key = {(o.plan.variant, o.plan.seed, o.plan.floor): o for o in outcomes
              if o.plan.group == "main" and o.plan.twin}
    wind = {(r["variant"], r["seed"]): r["return_wind_rmse_m"] for r in per_seed}
    out: dict = {}
    corrected_all: dict = {}
    for variant in variants:
        figs: dict[str, list[float]] = {"return_rmse_m": [], "outbound_rmse_m": []}
        corrected, used = [], []
        for seed in seeds:
            tw, fl = by_key.get((variant, seed, False)), by_key.get((variant, seed, True))
            if (tw is None or fl is None or tw.aborted or fl.aborted or tw.table is None or fl.table is None
                    or (variant, seed) not in wind):
                continue
            names = (str(fl.plan.run_dir), str(tw.plan.run_dir))
            for leg in ("return", "outbound"):
                figs[f"{leg}_rmse_m"].append(wind_rmse_m(fl.table, tw.table, leg, names, align))
            w, f = wind[(variant, seed)], figs["return_rmse_m"][-1]
            corrected.append(float(np.sqrt(max(w * w - f * f, 0.0))))
            used.append(seed)
        out[variant] = dict({k: summary_stats(v) for k, v in figs.items()}, seeds=used)
        corrected_all[variant] = summary_stats(corrected)

    def red(variant: str) -> float | None:
        a, b = corrected_all.get(variant), corrected_all.get("baseline")
        return reduction_pct(a["mean"] if a else None, b["mean"] if b else None)

    return {"what": "each still-air twin flown twice: the wind-induced figure between the two flights of one "
                    "seed is the floor the vehicle's own non-repeatability puts under every wind-induced figure "
                    "(0 in lockstep); return_wind_rmse_floor_corrected_m = sqrt(max(w^2 - f^2, 0)) per seed",
            "variants": out, "return_wind_rmse_floor_corrected_m": corrected_all,
            "reduction_pct": {"wind_map_vs_baseline": red("map")}}


def _mean(variants: dict, variant: str, figure: str) -> float | None:
    v = variants.get(variant)
    return None if v is None else v[figure]["mean"]


def build_experiment_json(mission: Mission, options: ExperimentOptions, outcomes: Sequence[FlightOutcome],
                          out_dir: Path, wall_time_s: float, argv: Sequence[str] | None = None) -> dict:
    """experiment.json (DESIGN's fields first, then the extras)."""
    world = options.world or mission.sitl.world
    seeds = [options.first_seed + i for i in range(options.repeats)]
    align = ALIGN_TICKS if options.lockstep else ALIGN_TIME
    variants, per_flight = _pair_figures(outcomes, "main", options.variants, seeds, align)

    def red(variant: str, figure: str) -> float | None:
        return reduction_pct(_mean(variants, variant, figure), _mean(variants, "baseline", figure))

    data: dict = {
        "mission": mission.name,
        "world": world,
        "repeats": options.repeats,
        "variants": variants,
        "reduction_pct": {"map_vs_baseline": red("map", "return_rmse_m"),
                          "oracle_vs_baseline": red("oracle", "return_rmse_m"),
                          "wind_map_vs_baseline": red("map", "return_wind_rmse_m")},
    }
    # -- extras
    data["reduction_pct_all"] = {
        f"{v}_vs_baseline": {"return_rmse_m": red(v, "return_rmse_m"), "return_wind_rmse_m": red(v, "return_wind_rmse_m")}
        for v in options.variants if v != "baseline"}
    map_wind = _mean(variants, "map", "return_wind_rmse_m")
    out_wind = _mean(variants, "map", "outbound_wind_rmse_m")
    data["checks"] = {
        "map_return_wind_rmse_m": map_wind,
        "outbound_wind_rmse_m": out_wind,
        "map_return_wind_le_outbound_wind": None if map_wind is None or out_wind is None else bool(map_wind <= out_wind),
    }
    if options.slow_comparison:
        slow = slow_mission(mission)
        sv, sflights = _pair_figures(outcomes, "slow", SLOW_VARIANTS, seeds, align)
        pd_ret, bl_ret = _mean(sv, "pd", "return_rmse_m"), _mean(sv, "baseline", "return_rmse_m")
        pd_wind, bl_wind = _mean(sv, "pd", "return_wind_rmse_m"), _mean(sv, "baseline", "return_wind_rmse_m")
        data["slow_comparison"] = {
            "what": "the paper's first comparison (section IV.C.1): pd against baseline on a slow leg through the "
                    "flow; the mission's return is flown at the outbound's speed, in pd and in baseline (every "
                    "outbound stays baseline)",
            "mission": slow.name,
            "mission_file": str(out_dir / "slow" / f"{slow.name}.yaml"),
            "speed_m_s": slow.return_leg.speed_m_s,
            "variants": sv,
            "reduction_pct": {"baseline_vs_pd": reduction_pct(bl_ret, pd_ret),
                              "wind_baseline_vs_pd": reduction_pct(bl_wind, pd_wind)},
            "flights": sflights,
        }
    if options.twins_floor:
        data["twins_floor"] = _floor_figures(outcomes, options.variants, seeds, per_flight, align)
    data["seeds"] = seeds
    data["speeds_m_s"] = {"outbound": mission.outbound.speed_m_s, "return": mission.return_leg.speed_m_s}
    data["lookahead_s"] = mission.map.lookahead_s
    drags = sorted({o.rotor_drag_1_s for o in outcomes if o.rotor_drag_1_s is not None})
    data["rotor_drag_1_s"] = drags[0] if len(drags) == 1 else drags or None
    data["map"] = {"lookup": mission.map.lookup, "k": mission.map.k, "max_distance_m": mission.map.max_distance_m,
                   "lookahead_s": mission.map.lookahead_s, "vertical_lookahead_s": mission.map.vertical_lookahead_s,
                   "lag_compensation": mission.map.lag_compensation}
    data["estimator"] = {"force_cutoff_hz": mission.estimator.force_cutoff_hz,
                         "torque_cutoff_hz": mission.estimator.torque_cutoff_hz,
                         "residual_cutoff_hz": mission.estimator.residual_cutoff_hz,
                         "bias_cutoff_hz": mission.estimator.bias_cutoff_hz}
    data["controller"] = {"kp_1_s2": list(mission.controller.kp_1_s2), "kd_1_s": list(mission.controller.kd_1_s),
                          "max_tilt_deg": mission.controller.max_tilt_deg}
    data["route_ned_m"] = [list(p) for p in mission.route.points_ned_m]
    data["still_world"] = STILL_WORLD
    data["lockstep"] = bool(options.lockstep)
    data["twins_aligned"] = align
    data["mission_file"] = mission.path
    data["command"] = " ".join(shlex.quote(a) for a in (argv if argv is not None else _default_argv(mission, options)))
    data["flights"] = [
        {"group": o.plan.group, "variant": o.plan.variant, "seed": o.plan.seed, "world": o.plan.world,
         "twin": o.plan.twin, "floor": o.plan.floor,
         "run_dir": os.path.relpath(o.plan.run_dir, out_dir), "command": o.plan.command(options.lockstep),
         "aborted": o.aborted, "abort_reason": o.abort_reason,
         "return_rmse_m": o.legs_rmse_m.get("return"), "outbound_rmse_m": o.legs_rmse_m.get("outbound"),
         "vehicle_time_s": o.vehicle_time_s, "wall_time_s": o.wall_time_s}
        for o in outcomes]
    data["per_seed"] = per_flight
    data["aborted_flights"] = [os.path.relpath(o.plan.run_dir, out_dir) for o in outcomes if o.aborted]
    data["machine"] = {"platform": platform.platform(), "python": platform.python_version(),
                       "processor": _processor(), "cpus": os.cpu_count()}
    if options.extra:
        data.update(options.extra)
    data["wall_time_s"] = wall_time_s
    data["vehicle_time_s"] = float(sum(o.vehicle_time_s for o in outcomes))
    data["finished_utc"] = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    return data


def _processor() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _default_argv(mission: Mission, options: ExperimentOptions) -> list[str]:
    argv = ["gcs", "experiment", mission.path, "--sitl"] + (["--lockstep"] if options.lockstep else [])
    argv += ["--variants", ",".join(options.variants), "--repeats", str(options.repeats)]
    if options.first_seed != DEFAULT_FIRST_SEED:
        argv += ["--first-seed", str(options.first_seed)]
    if options.world:
        argv += ["--world", options.world]
    if not options.slow_comparison:
        argv.append("--no-slow-comparison")
    if options.out_dir is not None:
        argv += ["--out", str(options.out_dir)]
    return argv


# -- terminal summary --------------------------------------------------------------------------
def _mm(stats: Mapping | None) -> str:
    if not stats or stats.get("mean") is None:
        return "-"
    return f"{stats['mean'] * 1000:.1f}±{stats['std'] * 1000:.1f}"


def _change(reduction: float | None) -> str:
    """A reduction as the change of the mean: 43.2 -> '-43 %' (lower), -10 -> '+10 %' (higher)."""
    return "-" if reduction is None else f"{-reduction:+.0f} %"


def reduction_words(reduction: float | None) -> str:
    """A reduction as words: 43.2 -> '43 % lower', -10 -> '10 % higher'."""
    if reduction is None:
        return "-"
    return f"{abs(reduction):.0f} % {'lower' if reduction >= 0 else 'higher'}"


def print_summary(data: Mapping, console) -> None:
    """The figures of experiment.json as rich tables (mm, mean ± sample std). The tables' titles
    and notes are lines of their own: a rich table wraps its title to the table's width, which
    would break them mid-phrase in a piped log."""
    from rich.table import Table

    say = lambda text: console.print(text, markup=False, highlight=False, soft_wrap=True)  # noqa: E731
    say(f"{data['mission']} in {data['world']}, {data['repeats']} repeat(s): position error RMSE, mm, mean±std")
    table = Table()
    for col in ("variant", "return", "outbound", "return wind", "outbound wind", "Δ return", "Δ wind"):
        table.add_column(col, justify="left" if col == "variant" else "right")
    all_red = data.get("reduction_pct_all", {})
    for variant, v in data["variants"].items():
        r = all_red.get(f"{variant}_vs_baseline", {})
        base = variant == "baseline"
        table.add_row(variant, _mm(v["return_rmse_m"]), _mm(v["outbound_rmse_m"]), _mm(v["return_wind_rmse_m"]),
                      _mm(v["outbound_wind_rmse_m"]), "" if base else _change(r.get("return_rmse_m")),
                      "" if base else _change(r.get("return_wind_rmse_m")))
    console.print(table)
    say("wind: RMSE of the error's difference to the still-air twin; Δ: change of the mean against baseline")
    red = data["reduction_pct"]
    flown = set(data["variants"])
    if "baseline" not in flown:
        say("no reductions: they are against baseline, which was not flown (add it to --variants)")
    else:
        parts = []
        if "map" in flown:
            parts.append(f"map against baseline: return RMSE {reduction_words(red['map_vs_baseline'])}, its "
                         f"wind-induced part {reduction_words(red['wind_map_vs_baseline'])}")
        if "oracle" in flown:
            parts.append(f"oracle against baseline: {reduction_words(red['oracle_vs_baseline'])}")
        if parts:
            say("; ".join(parts) + (" (the paper: map 43 % lower in the jet, 14 % in the complex flow)"
                                    if "map" in flown else ""))
    chk = data.get("checks", {})
    if chk.get("map_return_wind_le_outbound_wind") is not None:
        say(f"map's wind-induced return error {chk['map_return_wind_rmse_m'] * 1000:.1f} mm at "
            f"{data['speeds_m_s']['return']:g} m/s, the outbound's {chk['outbound_wind_rmse_m'] * 1000:.1f} mm at "
            f"{data['speeds_m_s']['outbound']:g} m/s")
    floor = data.get("twins_floor")
    if floor:
        parts = [f"{v} return {_mm(f['return_rmse_m'])}, outbound {_mm(f['outbound_rmse_m'])}"
                 for v, f in floor["variants"].items()]
        corrected = floor["return_wind_rmse_floor_corrected_m"]
        say("twins' floor (two still-air flights of one seed), mm: " + "; ".join(parts))
        say("return wind-induced with the floor taken out, mm: "
            + ", ".join(f"{v} {_mm(c)}" for v, c in corrected.items())
            + (f"; map against baseline: {reduction_words(floor['reduction_pct']['wind_map_vs_baseline'])}"
               if "map" in corrected and "baseline" in corrected else ""))
    slow = data.get("slow_comparison")
    if slow:
        say(f"the paper's first comparison: return at {slow['speed_m_s']:g} m/s, mm, mean±std")
        st = Table()
        for col in ("variant", "slow return", "slow return wind"):
            st.add_column(col, justify="left" if col == "variant" else "right")
        for variant, v in slow["variants"].items():
            st.add_row(variant, _mm(v["return_rmse_m"]), _mm(v["return_wind_rmse_m"]))
        console.print(st)
        sr = slow["reduction_pct"]
        say(f"baseline against pd on the slow leg: return RMSE {reduction_words(sr['baseline_vs_pd'])}, its wind-induced "
            f"part {reduction_words(sr['wind_baseline_vs_pd'])}")
    if data.get("aborted_flights"):
        say(f"aborted flights (left out of the figures): {', '.join(data['aborted_flights'])}")
