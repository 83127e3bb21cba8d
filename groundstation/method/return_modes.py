"""Return-leg modes: each turns one control tick into the disturbance force the controller cancels.

A mode is one small class with one method, :meth:`ReturnMode.force`, chosen once at the start
of the return (DESIGN's table of return modes; the outbound always flies ``baseline``):

========== ================================================================================
``pd``       nothing: the cascaded PD alone
``baseline`` the live eq. (7) estimate (the paper's baseline)
``map``      the record fed forward, moved to the return's speed, combined with the live
             estimate through eq. (10)'s residual filter (the paper's method)
``oracle``   the simulator's true disturbance force at this instant (SITL only)
========== ================================================================================

Pure: state in, state out (no I/O, no clock). A new mode is one new class in :data:`MODES`.
Forces are NED, N; positions NED, m; velocities NED, m/s; times s since the flight's first
reference sample.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Protocol, Sequence

import numpy as np

from groundstation.method.dmap import DisturbanceMap, MapFeedForward
from groundstation.method.estimation import ReturnForceEstimator
from groundstation.method.observer import DisturbanceObserver, ObserverInput, ReturnObserver


class ReturnModeError(RuntimeError):
    """A return mode cannot produce a force (e.g. ``oracle`` without the simulator's truth)."""


@dataclass(frozen=True)
class ReturnTick:
    """What a return mode may use at one control tick."""

    t_s: float  # reference time, s
    pos_ned_m: Sequence[float]
    vel_ned_m_s: Sequence[float]
    fd_est_ned_n: np.ndarray  # live eq. (7) estimate, low-passed
    fd_raw_ned_n: np.ndarray  # live eq. (7) estimate, unfiltered
    fd_true_ned_n: Sequence[float] | None  # TRUE_FD from the simulator, None on a real vehicle
    observer_input: ObserverInput | None = None  # the tick's measurements, when the flight runs an observer


@dataclass(frozen=True)
class ReturnForce:
    """A mode's answer: the force to subtract (``None``: none) and the record fed forward
    (``None`` when the mode feeds nothing forward or the map has nothing within range)."""

    subtract_ned_n: np.ndarray | Sequence[float] | None
    fed_forward_ned_n: np.ndarray | None = None


@dataclass(frozen=True)
class MapOptions:
    """How the record is looked up on the return (DESIGN's ``map:`` block, dmap's defaults)."""

    lookup: str
    k: int
    max_distance_m: float
    lookahead_s: float
    vertical_lookahead_s: float
    lag_compensation: str = "shift"  # dmap.MapFeedForward


@dataclass(frozen=True)
class ReturnContext:
    """Everything a mode may be built from at the start of the return."""

    dmap: DisturbanceMap  # the outbound's record
    reference: object  # RoundTripReference (kinematics(t) and predict_offset(t, L))
    map: MapOptions
    residual_cutoff_hz: float  # eq. (10)'s residual low-pass, Hz
    tick_s: float  # control period, s
    mass_kg: float
    rotor_drag_1_s: float  # rotor momentum-drag coefficient mu, 1/s (0: no speed correction)
    fd_est_ned_n: np.ndarray  # the live estimate just before the return (the map's residual starts from it)
    observer: DisturbanceObserver | None = None  # the live observer (None: the paper's low-pass filters)


class ReturnMode(Protocol):
    """One return-leg strategy."""

    name: ClassVar[str]
    needs_truth: ClassVar[bool]  # needs TRUE_FD from the vehicle (checked before take-off)

    def force(self, tick: ReturnTick) -> ReturnForce:
        """The force the controller cancels at this tick."""


class PdReturn:
    """Cascaded PD, no disturbance estimate."""

    name: ClassVar[str] = "pd"
    needs_truth: ClassVar[bool] = False

    @classmethod
    def start(cls, ctx: ReturnContext) -> "PdReturn":
        return cls()

    def force(self, tick: ReturnTick) -> ReturnForce:
        return ReturnForce(None)


class BaselineReturn:
    """The paper's baseline: the live low-passed eq. (7) estimate in feedback."""

    name: ClassVar[str] = "baseline"
    needs_truth: ClassVar[bool] = False

    @classmethod
    def start(cls, ctx: ReturnContext) -> "BaselineReturn":
        return cls()

    def force(self, tick: ReturnTick) -> ReturnForce:
        return ReturnForce(tick.fd_est_ned_n)


class MapReturn:
    """The paper's method: the record ahead of the vehicle, moved to the velocity it will have
    there, plus the low-passed residual of the live raw estimate against the record where the
    vehicle is (``ReturnForceEstimator``, eq. 10; docs/control.md)."""

    name: ClassVar[str] = "map"
    needs_truth: ClassVar[bool] = False

    def __init__(self, feed_forward: MapFeedForward, estimator: ReturnForceEstimator | ReturnObserver, reference):
        self.feed_forward = feed_forward
        self.estimator = estimator
        self.reference = reference

    @classmethod
    def start(cls, ctx: ReturnContext) -> "MapReturn":
        m = ctx.map
        if ctx.observer is not None:
            estimator = ReturnObserver(ctx.observer, ctx.mass_kg, ctx.fd_est_ned_n)
        else:
            estimator = ReturnForceEstimator(ctx.residual_cutoff_hz, ctx.tick_s, initial_estimate_ned_n=ctx.fd_est_ned_n)
        feed_forward = MapFeedForward(ctx.dmap, m.lookup, m.k, m.max_distance_m, m.lookahead_s,
                                      m.vertical_lookahead_s, rotor_drag_1_s=ctx.rotor_drag_1_s, mass_kg=ctx.mass_kg,
                                      lag_compensation=m.lag_compensation)
        return cls(feed_forward, estimator, ctx.reference)

    def force(self, tick: ReturnTick) -> ReturnForce:
        ahead = self.feed_forward.lookup_at(tick.t_s, tick.pos_ned_m, self.reference, tick.vel_ned_m_s)
        here = self.feed_forward.lookup_here(tick.pos_ned_m, tick.vel_ned_m_s)  # the residual's reference
        fd_ff = None if ahead is None else ahead.force_ned_n
        fd_here = None if here is None else here.force_ned_n
        if isinstance(self.estimator, ReturnObserver):
            if tick.observer_input is None:
                raise ReturnModeError("return mode map: the observer got no measurements this tick")
            used = self.estimator.update(tick.observer_input, fd_ff, fd_here)
        else:
            used = self.estimator.update(tick.fd_raw_ned_n, fd_ff, fd_here)
        return ReturnForce(used, fd_ff)


class OracleReturn:
    """The simulator's true disturbance force (TRUE_FD) at this instant: the reference for methods
    without preview. SITL only."""

    name: ClassVar[str] = "oracle"
    needs_truth: ClassVar[bool] = True

    @classmethod
    def start(cls, ctx: ReturnContext) -> "OracleReturn":
        return cls()

    def force(self, tick: ReturnTick) -> ReturnForce:
        if tick.fd_true_ned_n is None:
            raise ReturnModeError("return mode oracle: the vehicle stopped sending TRUE_FD")
        return ReturnForce(tick.fd_true_ned_n)


MODES: dict[str, type] = {cls.name: cls for cls in (PdReturn, BaselineReturn, MapReturn, OracleReturn)}
"""Every return mode by name, in DESIGN's order."""


def start_return_mode(name: str, ctx: ReturnContext) -> ReturnMode:
    """The mode ``name`` built for this return; ValueError naming the modes for an unknown name."""
    try:
        cls = MODES[name]
    except KeyError:
        raise ValueError(f"return mode must be one of {', '.join(MODES)}, got {name!r}") from None
    return cls.start(ctx)


__all__ = ["ReturnModeError", "ReturnTick", "ReturnForce", "MapOptions", "ReturnContext", "ReturnMode", "PdReturn",
           "BaselineReturn", "MapReturn", "OracleReturn", "MODES", "start_return_mode"]
