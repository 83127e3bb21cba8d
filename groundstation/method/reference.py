"""The round-trip reference: take off, A -> B along the route, hold at B, B -> A along the
reversed route, land. Position, velocity and acceleration are smooth functions of time.

Every motion is a rest-to-rest straight move whose acceleration is a raised cosine
(``a(t) = a_peak (1 - cos(2 pi t / T_a)) / 2`` while speeding up, the mirror image while
slowing down, zero while cruising): position, velocity and acceleration are continuous, the
jerk is bounded (``pi a_peak / T_a``) and the speed is exactly the requested one in the middle
of a leg. A polyline route stops at each corner by default (the return then retraces the
outbound path exactly, where the map was recorded); ``corner_blend=True`` overlaps the
slowing-down of one segment with the speeding-up of the next instead, which cuts the corner
(docs/control.md, "Reference"). Pure math: no clock, the caller passes the time.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = [
    "PHASES",
    "TrajectoryError",
    "DEFAULT_MAX_ACCEL_M_S2",
    "DEFAULT_CLIMB_SPEED_M_S",
    "DEFAULT_TRANSFER_SPEED_M_S",
    "DEFAULT_LAND_SPEED_M_S",
    "DEFAULT_SETTLE_S",
    "ReferenceSample",
    "RestToRestMove",
    "RoundTripReference",
]

#: Phases in flight order; the names are those of flight.csv's ``phase`` column.
PHASES = ("takeoff", "outbound", "hold", "return", "land")

#: Peak acceleration of every move, m/s^2. 2 m/s^2 = 0.2 g asks for an 11.5 deg tilt, a third of
#: the 35 deg tilt limit, so two thirds stay for the wind (a 6 m/s jet pushes a vehicle of this
#: size with a few tenths of a newton, ~2-3 m/s^2); a 1 m/s return then spends 1 s and 0.5 m
#: speeding up (docs/control.md).
DEFAULT_MAX_ACCEL_M_S2 = 2.0

#: Vertical speed of the take-off climb, m/s.
DEFAULT_CLIMB_SPEED_M_S = 0.5

#: Speed of the transfer from above the start to A, m/s.
DEFAULT_TRANSFER_SPEED_M_S = 0.5

#: Descent speed of the landing, m/s (as the vehicle's own failsafe landing).
DEFAULT_LAND_SPEED_M_S = 0.5

#: Hover at A after the take-off before the outbound leg starts, s: the 2 % settling time of
#: the critically damped horizontal position loop, 5.8 / omega_n = 2.9 s for 2 rad/s, so the
#: outbound starts settled.
DEFAULT_SETTLE_S = 3.0

_MIN_LENGTH_M = 1e-9


class TrajectoryError(ValueError):
    """A reference parameter is invalid; the message names the parameter and the value."""


@dataclass(frozen=True)
class ReferenceSample:
    """The reference at one instant. Positions NED, m; velocity m/s; acceleration m/s^2."""

    t_s: float
    phase: str
    pos_ned_m: tuple[float, float, float]
    vel_ned_m_s: tuple[float, float, float]
    acc_ned_m_s2: tuple[float, float, float]
    yaw_rad: float


class RestToRestMove:
    """A straight move from rest to rest with a raised-cosine acceleration profile.

    Speeds up for ``T_a = 2 v / a_peak`` (covering ``v T_a / 2``), cruises at ``v``, slows
    down symmetrically. If the move is too short to reach ``v``, the cruise speed drops to
    ``sqrt(a_peak L / 2)`` (no cruise). Time is relative to the move's start.
    """

    __slots__ = ("p0", "p1", "length_m", "unit", "speed_m_s", "accel_m_s2", "t_acc_s", "t_cruise_s",
                 "duration_s", "_accel_distance_m")

    def __init__(self, p0_ned_m: Sequence[float], p1_ned_m: Sequence[float], speed_m_s: float,
                 accel_m_s2: float):
        self.p0 = np.asarray(p0_ned_m, dtype=float)
        self.p1 = np.asarray(p1_ned_m, dtype=float)
        d = self.p1 - self.p0
        self.length_m = float(np.linalg.norm(d))
        self.unit = d / self.length_m if self.length_m > _MIN_LENGTH_M else np.zeros(3)
        self.accel_m_s2 = float(accel_m_s2)
        if self.length_m <= _MIN_LENGTH_M:
            self.length_m = 0.0
            self.speed_m_s = 0.0
            self.t_acc_s = self.t_cruise_s = self.duration_s = self._accel_distance_m = 0.0
            return
        v = float(speed_m_s)
        if v * v * 2.0 / self.accel_m_s2 > self.length_m:  # accel + decel distance v T_a > L
            v = math.sqrt(self.accel_m_s2 * self.length_m / 2.0)
        self.speed_m_s = v
        self.t_acc_s = 2.0 * v / self.accel_m_s2
        self._accel_distance_m = 0.5 * v * self.t_acc_s
        self.t_cruise_s = max(0.0, (self.length_m - 2.0 * self._accel_distance_m) / v)
        self.duration_s = 2.0 * self.t_acc_s + self.t_cruise_s

    @property
    def max_jerk_m_s3(self) -> float:
        return 0.0 if self.t_acc_s == 0.0 else math.pi * self.accel_m_s2 / self.t_acc_s

    def _accel_phase(self, tau: float) -> tuple[float, float, float]:
        ta, ap = self.t_acc_s, self.accel_m_s2
        w = 2.0 * math.pi / ta
        c, s = math.cos(w * tau), math.sin(w * tau)
        dist = 0.5 * ap * (0.5 * tau * tau + (c - 1.0) / (w * w))
        vel = 0.5 * ap * (tau - s / w)
        acc = 0.5 * ap * (1.0 - c)
        return dist, vel, acc

    def profile(self, tau_s: float) -> tuple[float, float, float]:
        """Distance along the move (m), speed (m/s), acceleration along it (m/s^2) at ``tau_s``."""
        if self.duration_s == 0.0 or tau_s <= 0.0:
            return 0.0, 0.0, 0.0
        if tau_s >= self.duration_s:
            return self.length_m, 0.0, 0.0
        if tau_s < self.t_acc_s:
            return self._accel_phase(tau_s)
        if tau_s <= self.t_acc_s + self.t_cruise_s:
            return self._accel_distance_m + self.speed_m_s * (tau_s - self.t_acc_s), self.speed_m_s, 0.0
        dist, vel, acc = self._accel_phase(self.duration_s - tau_s)
        return self.length_m - dist, vel, -acc


class RoundTripReference:
    """Take-off, outbound A -> B, hold at B, return B -> A, landing; sampled at any time.

    Parameters
    ----------
    start_ned_m : 3 floats
        Where the vehicle stands at t = 0 (on the ground); the landing comes down to its
        altitude (``start_ned_m[2]``, 0 on a flat floor).
    takeoff_altitude_m : float
        Climb height above the start, m (> 0). The climb is vertical; then, if A is elsewhere,
        a straight transfer to A; then ``settle_s`` of hover at A. All phase ``takeoff``.
    route_points_ned_m : sequence of >= 2 points
        The route A ... B (a straight line or a polyline), NED, m. The return flies it reversed.
    outbound_speed_m_s, return_speed_m_s : float
        Cruise speeds of the two legs, m/s (> 0).
    hold_at_b_s : float
        Hover at B between the legs, s (>= 0).
    yaw_rad : float
        Heading held throughout, rad (ZYX yaw; the vehicle's initial yaw, normally).
    max_accel_m_s2 : float
        Peak acceleration of every move (> 0).
    climb_speed_m_s, transfer_speed_m_s, land_speed_m_s, settle_s
        Speeds of the take-off climb, the transfer to A and the landing; hover before the
        outbound.
    land_depth_m : float
        How far below the start altitude the landing aims (>= 0, default 0): a few
        centimetres make the vehicle press on the ground so its landing detector triggers.
    corner_blend : bool
        Polylines only: False (default) stops at each corner; True overlaps adjacent segments'
        slowing-down and speeding-up phases (the corner is cut; peak acceleration of the
        route's moves halved so the sum of two overlapping moves stays within
        ``max_accel_m_s2``).

    Attributes
    ----------
    outbound_reached_speed_m_s, return_reached_speed_m_s : float
        The fastest cruise each leg reaches, m/s: its speed, or less where a segment is too short
        to reach it (``sqrt(a L / 2)``, :class:`RestToRestMove`).
    """

    def __init__(self, start_ned_m: Sequence[float], takeoff_altitude_m: float,
                 route_points_ned_m: Sequence[Sequence[float]], outbound_speed_m_s: float,
                 return_speed_m_s: float, hold_at_b_s: float, *, yaw_rad: float = 0.0,
                 max_accel_m_s2: float = DEFAULT_MAX_ACCEL_M_S2,
                 climb_speed_m_s: float = DEFAULT_CLIMB_SPEED_M_S,
                 transfer_speed_m_s: float = DEFAULT_TRANSFER_SPEED_M_S,
                 land_speed_m_s: float = DEFAULT_LAND_SPEED_M_S,
                 settle_s: float = DEFAULT_SETTLE_S, land_depth_m: float = 0.0,
                 corner_blend: bool = False):
        start = _point(start_ned_m, "start_ned_m")
        route = [_point(p, f"route_points_ned_m[{i}]") for i, p in enumerate(route_points_ned_m)]
        if len(route) < 2:
            raise TrajectoryError(f"route_points_ned_m: need at least A and B, got {len(route)} point(s)")
        _positive(takeoff_altitude_m, "takeoff_altitude_m")
        for name, value in (("outbound_speed_m_s", outbound_speed_m_s), ("return_speed_m_s", return_speed_m_s),
                            ("max_accel_m_s2", max_accel_m_s2), ("climb_speed_m_s", climb_speed_m_s),
                            ("transfer_speed_m_s", transfer_speed_m_s), ("land_speed_m_s", land_speed_m_s)):
            _positive(value, name)
        for name, value in (("hold_at_b_s", hold_at_b_s), ("settle_s", settle_s), ("land_depth_m", land_depth_m)):
            if not (math.isfinite(value) and value >= 0.0):
                raise TrajectoryError(f"{name} must be >= 0, got {value}")
        if not math.isfinite(yaw_rad):
            raise TrajectoryError(f"yaw_rad must be finite, got {yaw_rad}")

        self.start_ned_m = start
        self.yaw_rad = float(yaw_rad)
        self.max_accel_m_s2 = float(max_accel_m_s2)
        self.outbound_speed_m_s = float(outbound_speed_m_s)
        self.return_speed_m_s = float(return_speed_m_s)
        self.corner_blend = bool(corner_blend)
        self.route_points_ned_m = _simplify(route)
        if len(self.route_points_ned_m) < 2:
            raise TrajectoryError("route_points_ned_m: A and B are the same point")
        self.a_ned_m = self.route_points_ned_m[0]
        self.b_ned_m = self.route_points_ned_m[-1]
        self.route_length_m = float(sum(np.linalg.norm(q - p) for p, q in
                                        zip(self.route_points_ned_m[:-1], self.route_points_ned_m[1:])))

        self._moves: list[RestToRestMove] = []
        self._starts: list[float] = []
        self._phase_times: dict[str, tuple[float, float]] = {}
        t = 0.0

        # take-off: climb, transfer, settle
        above = start.copy()
        above[2] -= float(takeoff_altitude_m)
        t = self._add(RestToRestMove(start, above, climb_speed_m_s, max_accel_m_s2), t)
        t = self._add(RestToRestMove(above, self.a_ned_m, transfer_speed_m_s, max_accel_m_s2), t)
        t += float(settle_s)
        self._phase_times["takeoff"] = (0.0, t)

        t_end, self.outbound_reached_speed_m_s = self._add_route(self.route_points_ned_m, outbound_speed_m_s, t)
        self._phase_times["outbound"] = (t, t_end)
        t = t_end
        self._phase_times["hold"] = (t, t + float(hold_at_b_s))
        t += float(hold_at_b_s)
        # a leg too short for its speed cruises slower (RestToRestMove): the speed each leg reaches
        t_end, self.return_reached_speed_m_s = self._add_route(self.route_points_ned_m[::-1], return_speed_m_s, t)
        self._phase_times["return"] = (t, t_end)
        t = t_end

        ground = self.a_ned_m.copy()
        ground[2] = start[2] + float(land_depth_m)
        t_end = self._add(RestToRestMove(self.a_ned_m, ground, land_speed_m_s, max_accel_m_s2), t)
        self._phase_times["land"] = (t, t_end)
        self.land_ned_m = ground
        self.duration_s = t_end

        self._ends = [s + m.duration_s for s, m in zip(self._starts, self._moves)]
        self._cum = [np.zeros(3)]
        for m in self._moves:
            self._cum.append(self._cum[-1] + m.unit * m.length_m)
        self._phase_starts = [self._phase_times[p][0] for p in PHASES]

    # --- construction -----------------------------------------------------------------

    def _add(self, move: RestToRestMove, t_s: float, overlap_s: float = 0.0) -> float:
        """Append a move starting ``overlap_s`` before ``t_s``; returns its end time."""
        if move.duration_s == 0.0:
            return t_s
        start = t_s - overlap_s
        self._moves.append(move)
        self._starts.append(start)
        return start + move.duration_s

    def _add_route(self, points: list[np.ndarray], speed_m_s: float, t_s: float) -> tuple[float, float]:
        """Append the moves along ``points``; returns their end time and the fastest cruise they reach."""
        segments = len(points) - 1
        accel = self.max_accel_m_s2 / 2.0 if (self.corner_blend and segments > 1) else self.max_accel_m_s2
        prev: RestToRestMove | None = None
        fastest = 0.0
        for p, q in zip(points[:-1], points[1:]):
            move = RestToRestMove(p, q, speed_m_s, accel)
            overlap = min(prev.t_acc_s, move.t_acc_s) if (self.corner_blend and prev is not None) else 0.0
            t_s = self._add(move, t_s, overlap)
            fastest = max(fastest, move.speed_m_s)
            prev = move
        return t_s, fastest

    # --- queries ----------------------------------------------------------------------

    @property
    def phase_times(self) -> dict[str, tuple[float, float]]:
        """``{phase: (start_s, end_s)}`` in flight order; 'land' ends when the descent ends
        (the reference then stays on the ground)."""
        return dict(self._phase_times)

    def phase_at(self, t_s: float) -> str:
        """Phase at ``t_s``: 'takeoff' before 0, 'land' after the end."""
        i = bisect.bisect_right(self._phase_starts, t_s) - 1
        if i < 0:
            return PHASES[0]
        # a zero-length phase (hold_at_b_s = 0) never owns an instant
        while i + 1 < len(PHASES) and self._phase_starts[i + 1] <= t_s:
            i += 1
        return PHASES[i]

    def kinematics(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(pos_ned_m, vel_ned_m_s, acc_ned_m_s2)`` as arrays at ``t_s`` (clamped to the
        trajectory: at rest on the start before 0, on the landing point after the end)."""
        done = bisect.bisect_right(self._ends, t_s)
        pos = self.start_ned_m + self._cum[done]
        vel = np.zeros(3)
        acc = np.zeros(3)
        last = bisect.bisect_right(self._starts, t_s)
        for i in range(done, last):
            m = self._moves[i]
            s, v, a = m.profile(t_s - self._starts[i])
            pos = pos + s * m.unit
            vel = vel + v * m.unit
            acc = acc + a * m.unit
        return pos, vel, acc

    def position(self, t_s: float) -> np.ndarray:
        return self.kinematics(t_s)[0]

    def sample(self, t_s: float, acc_lead_s: float = 0.0,
               vertical_acc_lead_s: float | None = None) -> ReferenceSample:
        """The reference at ``t_s`` (s since the reference started).

        ``acc_lead_s`` > 0 takes the acceleration (the controller's feed-forward) from
        ``t_s + acc_lead_s`` instead: the vehicle realises a commanded acceleration only after
        its inner-loop lag, so the feed-forward is sent that much early (to first order this
        is ``a_ref + tau j_ref``, the inverse of a first-order lag ``tau``). The horizontal
        components use ``acc_lead_s``, the vertical one ``vertical_acc_lead_s`` (``None``: the
        same). Position and velocity are always those at ``t_s``.
        """
        pos, vel, acc = self.kinematics(t_s)
        if acc_lead_s or vertical_acc_lead_s:
            lead_v = acc_lead_s if vertical_acc_lead_s is None else vertical_acc_lead_s
            acc_h = self.kinematics(t_s + acc_lead_s)[2] if acc_lead_s else acc
            acc_v = acc_h if lead_v == acc_lead_s else (self.kinematics(t_s + lead_v)[2] if lead_v else acc)
            acc = np.array([acc_h[0], acc_h[1], acc_v[2]])
        return ReferenceSample(
            t_s=float(t_s), phase=self.phase_at(t_s),
            pos_ned_m=(float(pos[0]), float(pos[1]), float(pos[2])),
            vel_ned_m_s=(float(vel[0]), float(vel[1]), float(vel[2])),
            acc_ned_m_s2=(float(acc[0]), float(acc[1]), float(acc[2])),
            yaw_rad=self.yaw_rad)

    def predict_offset(self, t_s: float, lookahead_s: float) -> np.ndarray:
        """``pos(t + lookahead) - pos(t)``, NED, m: where the reference will be relative to
        now; added to the vehicle's position it gives the map query point ahead."""
        return self.kinematics(t_s + lookahead_s)[0] - self.kinematics(t_s)[0]

    def progress(self, t_s: float) -> tuple[str, float]:
        """``(phase, fraction 0..1 of it done)``: for 'outbound' and 'return' the fraction of
        the route's length flown by the reference, else the fraction of the phase's time."""
        phase = self.phase_at(t_s)
        start, end = self._phase_times[phase]
        if phase in ("outbound", "return"):
            return phase, self.leg_progress(t_s, phase)
        if end <= start:
            return phase, 1.0
        return phase, min(1.0, max(0.0, (t_s - start) / (end - start)))

    def leg_progress(self, t_s: float, leg: str | None = None) -> float:
        """Fraction 0..1 of the route covered on ``leg`` ('outbound' or 'return'; default: the
        leg in progress, 0.0 if none): 0 before the leg starts, 1 after it ends. Measured as
        the reference's distance from the leg's start along the route (for a corner-cutting
        blend, along the blended path's chord sum)."""
        if leg is None:
            leg = self.phase_at(t_s)
            if leg not in ("outbound", "return"):
                return 0.0
        if leg not in ("outbound", "return"):
            raise TrajectoryError(f"leg_progress(): leg must be 'outbound' or 'return', got {leg!r}")
        start, end = self._phase_times[leg]
        if t_s <= start:
            return 0.0
        if t_s >= end:
            return 1.0
        # sum of the distances covered by this leg's moves
        covered = 0.0
        for s0, m in zip(self._starts, self._moves):
            if s0 >= start - 1e-12 and s0 + m.duration_s <= end + 1e-12:
                covered += m.profile(t_s - s0)[0]
        return min(1.0, covered / self.route_length_m)


def _point(value: Sequence[float], name: str) -> np.ndarray:
    p = np.asarray(value, dtype=float)
    if p.shape != (3,) or not np.isfinite(p).all():
        raise TrajectoryError(f"{name} must be 3 finite numbers (north, east, down m), got {value!r}")
    return p


def _positive(value: float, name: str) -> None:
    if not (math.isfinite(value) and value > 0.0):
        raise TrajectoryError(f"{name} must be > 0, got {value}")


def _simplify(points: list[np.ndarray]) -> list[np.ndarray]:
    """Drop repeated points and interior points on a straight continuation (a pause there
    would serve nothing); keep reversals and real corners."""
    out = [points[0]]
    for p in points[1:]:
        if np.linalg.norm(p - out[-1]) > _MIN_LENGTH_M:
            out.append(p)
    i = 1
    while i < len(out) - 1:
        d0 = out[i] - out[i - 1]
        d1 = out[i + 1] - out[i]
        cross = np.linalg.norm(np.cross(d0, d1))
        if cross <= 1e-9 * np.linalg.norm(d0) * np.linalg.norm(d1) and np.dot(d0, d1) > 0.0:
            del out[i]
        else:
            i += 1
    return out
