"""A stand-in for ``flight.fly`` that writes flight logs whose experiment figures are known in
closed form, for the experiment and experiment-plot tests.

Every flight of variant ``mode`` has the return error (STILL_X_M[mode], wind, 0) m with
wind = WIND_E_M[mode] (1 + seed / 10) in wind (halved on the slow mission, whose return flies at
the outbound's speed) and 0 in still air; the outbound error is (0, OUTBOUND_E_M + 0.002, 0) m in
wind and (0, OUTBOUND_E_M, 0) m in still air.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from groundstation.app import runlog
from groundstation.app.experiment_plan import TWINS_FLOOR_DIR

DT = 0.02
"""Control period of the hand-made logs, s."""


def write_log(path: Path, legs: list[tuple[str, list[tuple[float, float, float]]]], t0: float = 0.0) -> Path:
    """flight.csv with the given phases, each a list of per-tick error vectors (p - p_ref, m)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    t = t0
    with runlog.FlightCsvWriter(path) as w:
        for phase, errors in legs:
            for k, e in enumerate(errors):
                ref = (0.0, -1.0 + 0.01 * k, -1.0)
                pos = tuple(r + d for r, d in zip(ref, e))
                w.write(runlog.FlightRow(round(t, 6), phase, ref, pos, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), 1.5,
                                         (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), None))
                t += DT
    return path


def table(tmp_path: Path, name: str, legs, t0: float = 0.0) -> runlog.FlightTable:
    return runlog.read_flight_csv(write_log(tmp_path / name / "flight.csv", legs, t0))


STILL_X_M = {"pd": 0.010, "baseline": 0.008, "map": 0.006, "oracle": 0.007}
"""Return error along north that every flight of a variant has, wind or not (its own dynamics)."""
WIND_E_M = {"pd": 0.030, "baseline": 0.020, "map": 0.004, "oracle": 0.010}
"""Extra return error along east in wind, times (1 + seed / 10)."""
OUTBOUND_E_M = 0.003
OUT_TICKS, RET_TICKS = 12, 7


@dataclass
class _FakeResult:
    run_dir: Path
    report: dict
    aborted: bool
    abort_reason: str | None
    vehicle_time_s: float
    wall_time_s: float
    ticks: int


class FakeFly:
    """Writes a flight.csv whose return error is (STILL_X, WIND_E (1 + seed/10), 0) in wind and
    (STILL_X, 0, 0) in still air; the slow mission (return speed 0.1) halves the wind part."""

    def __init__(self, abort=None, shift_twin_ticks=False, abort_reason="tracking error"):
        self.calls = []
        self.abort = abort  # (world, variant, seed) to abort
        self.shift_twin_ticks = shift_twin_ticks
        self.abort_reason = abort_reason

    def __call__(self, mission, options):
        world, seed, mode = mission.sitl.world, mission.sitl.seed, mission.return_leg.mode
        self.calls.append((mission.name, world, mode, seed, Path(options.out_dir), options.lockstep, options.display,
                           options.quiet, options.write_plots))
        run_dir = Path(options.out_dir)
        slow = mission.return_leg.speed_m_s == mission.outbound.speed_m_s
        wind = 0.0 if world == "still" else WIND_E_M[mode] * (1 + seed / 10) * (0.5 if slow else 1.0)
        out_wind = 0.0 if world == "still" else 0.002
        ret_ticks = RET_TICKS + (1 if (self.shift_twin_ticks and world == "still") else 0)
        write_log(run_dir / "flight.csv", [
            ("takeoff", [(0, 0, 0.2)] * 5), ("outbound", [(0, OUTBOUND_E_M + out_wind, 0)] * OUT_TICKS),
            ("hold", [(0, 0, 0)] * 3), ("return", [(STILL_X_M[mode], wind, 0)] * ret_ticks), ("land", [(0, 0, 0)] * 4)])
        aborted = self.abort == (world, mode, seed)
        return _FakeResult(run_dir, {}, aborted, self.abort_reason if aborted else None, 1.0, 0.1, 31)


class NonRepeatingFly(FakeFly):
    """FakeFly for a vehicle that does not repeat itself: a still-air twin's second flight
    (``--twins-floor``, under ``still_again/``) has ``FLOOR_RETURN_D_M`` more error down on the
    return and ``FLOOR_OUTBOUND_D_M`` on the outbound, so the twins' floor is those exactly."""

    FLOOR_RETURN_D_M = 0.003
    FLOOR_OUTBOUND_D_M = 0.001

    def __call__(self, mission, options):
        result = super().__call__(mission, options)
        run_dir = Path(options.out_dir)
        if TWINS_FLOOR_DIR in run_dir.parts:
            mode = mission.return_leg.mode
            write_log(run_dir / "flight.csv", [
                ("takeoff", [(0, 0, 0.2)] * 5),
                ("outbound", [(0, OUTBOUND_E_M, self.FLOOR_OUTBOUND_D_M)] * OUT_TICKS),
                ("hold", [(0, 0, 0)] * 3), ("return", [(STILL_X_M[mode], 0, self.FLOOR_RETURN_D_M)] * RET_TICKS),
                ("land", [(0, 0, 0)] * 4)])
        return result


def expected_return_rmse(mode: str, seed: int, slow: bool = False) -> float:
    w = WIND_E_M[mode] * (1 + seed / 10) * (0.5 if slow else 1.0)
    return math.hypot(STILL_X_M[mode], w)


class FailingFly(FakeFly):
    """FakeFly, but the flight ``fail`` = (world, variant, seed) raises NoLinkError as ``flight.fly``
    does when no vehicle answers (an exception that does not unpickle by its args alone)."""

    def __init__(self, fail, **kwargs):
        super().__init__(**kwargs)
        self.fail = fail

    def __call__(self, mission, options):
        from groundstation.link.session import NoLinkError

        if (mission.sitl.world, mission.return_leg.mode, mission.sitl.seed) == self.fail:
            raise NoLinkError("udpin:127.0.0.1:1", 0.5, "no such vehicle")
        return super().__call__(mission, options)


class BlockingFly(FakeFly):
    """FakeFly, but each flight in ``block`` (a set of (world, variant, seed)) writes a file
    ``<marker_dir>/<world>-<variant>-<seed>`` once it is in the air and then flies until it is
    interrupted (KeyboardInterrupt, as ``stop_signals`` raises it), when it "lands" as
    ``runner.FlightRunner`` does: its log is written and it returns aborted with the interrupt's
    reason. A flight that no signal reaches gives up after ``BLOCK_LIMIT_S`` and returns
    aborted with "never interrupted" (so a test that fails does not hang)."""

    BLOCK_LIMIT_S = 60.0

    def __init__(self, block, marker_dir, **kwargs):
        super().__init__(**kwargs)
        self.block = set(block)
        self.marker_dir = Path(marker_dir)

    def __call__(self, mission, options):
        import time

        from groundstation.app.stop_signals import interrupt_reason

        key = (mission.sitl.world, mission.return_leg.mode, mission.sitl.seed)
        if key not in self.block:
            return super().__call__(mission, options)
        reason = "never interrupted"
        try:
            # the marker inside the try: the test signals as soon as the file exists, and a
            # signal that lands while it is still being written must land the flight too
            (self.marker_dir / "-".join(map(str, key))).write_text("in the air")
            deadline = time.monotonic() + self.BLOCK_LIMIT_S
            while time.monotonic() < deadline:
                time.sleep(0.01)
        except KeyboardInterrupt as exc:
            reason = interrupt_reason(exc)
        result = super().__call__(mission, options)
        return _FakeResult(result.run_dir, {}, True, reason, 1.0, 0.1, 31)
