"""Wind worlds: air density plus a sum of wind components (uniform, round jet, Dryden), from YAML.

A world file holds ``air_density_kg_m3``, a list ``wind:`` of components whose velocities add,
and an optional ``description``. Every component takes an optional ``time_profile`` that scales
its whole velocity (mean and turbulence) over time. Turbulence is coloured noise driven by
pre-generated, seeded normal samples and advanced only by ``advance(t_s, dt_s)``, so a run is
reproducible for a given seed. All velocities are world NED, m/s. The models and their sources
are in docs/physics.md ("Wind worlds").

Hot path: ``velocities_ned_m_s(t_s, points)`` evaluates several points at once (the vehicle
asks for its four rotors and its centre every 2 ms); plain floats and the math module only.
"""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass, field
from typing import Any, Mapping, Protocol, Sequence, runtime_checkable

import numpy as np

from sitl_vehicle.params import YamlLoader
from sitl_vehicle.physics.noise import NormalRows
from windback_schema import (FILE_KEY, Checker, Choice, Number, Record, Rule, SchemaError, Text, Triple, kind,
                             read_yaml)

Vec3 = tuple[float, float, float]

WORLDS_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "worlds")

# ---- round turbulent jet constants (docs/physics.md "Round jet") ---------------------------------
JET_DECAY_CONSTANT_B = 5.8          # u_c/U0 = B D/(x - x0); Hussein, Capp & George 1994 (LDA), Pope 2000 Table 5.1
JET_SPREAD_RATE = 0.094             # S (no unit): r_half = S (x - x0); Hussein, Capp & George 1994 (LDA)
JET_POTENTIAL_CORE_DIAMETERS = 6.0  # centreline keeps the exit speed to x = 6 D (REFERENCES; Pope 2000 ch. 5)
LN2 = math.log(2.0)
_NEG_LN2 = -LN2
_TWO_PI = 2.0 * math.pi

# ---- Dryden constants (docs/physics.md "Dryden turbulence") -------------------------------------
FT_PER_M = 1.0 / 0.3048
DRYDEN_MIN_REFERENCE_SPEED_M_S = 1.0   # floor of the Taylor advection speed V when no mean wind
DRYDEN_SPECS = ("mil_f_8785c", "mil_hdbk_1797")


class WorldError(SchemaError):
    """A world file is invalid. ``str()`` reads ``FILE: KEY: problem``
    (``WorldError(file, key, problem)``; key ``<file>`` when the file cannot be read)."""

    @property
    def file(self) -> str:
        """The world file, as the message names it."""
        return self.path


@runtime_checkable
class WindField(Protocol):
    """Anything that gives the wind velocity at a time and a place."""

    def velocity_ned_m_s(self, t_s: float, pos_ned_m: Sequence[float]) -> Vec3:
        """Wind (air) velocity, world NED, m/s, at time t_s and position pos_ned_m (NED, m)."""
        ...

    def advance(self, t_s: float, dt_s: float) -> None:
        """Step the internal turbulence state from t_s to t_s + dt_s (seeded); no-op if none.

        Calling it again for the interval just advanced is a no-op, so two owners of one
        world cannot step it twice (the Simulator advances it once per step)."""
        ...


# ---- time profiles -------------------------------------------------------------------------------

@dataclass(frozen=True)
class TimeProfile:
    """Scale factor s(t) applied to a whole component.

    kinds: ``constant`` s = 1; ``step`` s = 1 for t < at_s, scale_after from at_s on;
    ``ramp`` s = 1 until from_s, linear to scale_after at to_s, then scale_after;
    ``sine`` s = 1 + amplitude sin(2 pi t / period_s).
    """

    kind: str = "constant"
    at_s: float = 0.0
    from_s: float = 0.0
    to_s: float = 0.0
    scale_after: float = 1.0
    period_s: float = 1.0
    amplitude: float = 0.0

    def scale(self, t_s: float) -> float:
        k = self.kind
        if k == "constant":
            return 1.0
        if k == "step":
            return self.scale_after if t_s >= self.at_s else 1.0
        if k == "ramp":
            if t_s <= self.from_s:
                return 1.0
            if t_s >= self.to_s:
                return self.scale_after
            return 1.0 + (self.scale_after - 1.0) * (t_s - self.from_s) / (self.to_s - self.from_s)
        # sine
        return 1.0 + self.amplitude * math.sin(2.0 * math.pi * t_s / self.period_s)


CONSTANT_PROFILE = TimeProfile()


class _Advancing:
    """Guards advance(): a second call for the interval just advanced is a no-op.

    Any other interval advances the state, including a clock that restarts (a world reused by
    a new simulation keeps its turbulence state and goes on from there)."""

    _t_state_s: float = -math.inf

    def _claim(self, t_s: float, dt_s: float) -> bool:
        t_end = t_s + dt_s
        if dt_s <= 0.0 or abs(t_end - self._t_state_s) < 1e-9:
            return False
        self._t_state_s = t_end
        return True


# ---- components -----------------------------------------------------------------------------

def _add_uniform(v0: float, v1: float, v2: float, size: int, acc: list[float] | None) -> list[float]:
    """acc (None: zeros) plus (v0, v1, v2) at each of size / 3 points (add_velocities_flat)."""
    if acc is None:
        return [0.0 + v0, 0.0 + v1, 0.0 + v2] * (size // 3)
    for i in range(0, size, 3):
        acc[i] += v0
        acc[i + 1] += v1
        acc[i + 2] += v2
    return acc


class UniformWind:
    """The same velocity everywhere: velocity_ned_m_s * s(t)."""

    def __init__(self, velocity_ned_m_s: Sequence[float], time_profile: TimeProfile = CONSTANT_PROFILE) -> None:
        self.velocity = tuple(float(v) for v in velocity_ned_m_s)
        self.time_profile = time_profile

    def velocity_ned_m_s(self, t_s: float, pos_ned_m: Sequence[float]) -> Vec3:
        s = self.time_profile.scale(t_s)
        u = self.velocity
        return (s * u[0], s * u[1], s * u[2])

    def velocities_ned_m_s(self, t_s: float, points: Sequence[Sequence[float]]) -> list[list[float]]:
        s = self.time_profile.scale(t_s)
        u0, u1, u2 = self.velocity
        v = [s * u0, s * u1, s * u2]
        return [list(v) for _ in points]

    def add_velocities_flat(self, t_s: float, flat: Sequence[float],
                            acc: list[float] | None) -> list[float]:
        """Add the velocity at the points ``flat`` (x0, y0, z0, x1, ...) to ``acc`` (same layout;
        None: a sum that starts at 0.0) and return it."""
        s = self.time_profile.scale(t_s)
        u0, u1, u2 = self.velocity
        return _add_uniform(s * u0, s * u1, s * u2, len(flat), acc)

    def advance(self, t_s: float, dt_s: float) -> None:
        return None


class RoundJet(_Advancing):
    """Round turbulent free jet from a circular exit, optionally with a sector of the exit blocked.

    Coordinates: x = (p - c).d along the axis from the exit plane, r = distance from the axis.
    Mean speed (along d only; entrainment inflow neglected), D = exit diameter, U0 = exit speed,
    x_p = 6 D the potential-core length, x0 = x_p - B D the virtual origin:

    * x <= 0 (behind the exit plane): 0.
    * 0 < x < x_p (near field): a top-hat core of radius R (1 - x/x_p) at U0, wrapped in a
      shear layer u = U0 exp(-ln2 ((r - r_core)/b)^2) whose half-width b = (x/x_p) S B D grows
      from 0 at the exit to the far-field half-width at x_p.
    * x >= x_p (far field, self-similar): u_c = U0 B D/(x - x0), u = u_c exp(-ln2 (r/r_half)^2),
      r_half = S (x - x0). Continuous with the near field at x_p.

    Blocked sector [from, to] deg: angle about the jet axis by the right-hand rule, 0 deg = the
    direction of world "down" (NED +z) projected normal to the axis (north if the jet is
    vertical). The blocked part of the exit carries no flow: the speed is multiplied by the open
    fraction of the arc of half-width w/r around the point (w = local shear-layer width, so the
    edge is smeared by the shear layer), blending over x_p..2 x_p into an axisymmetric jet of
    the reduced momentum flux, factor sqrt(1 - blocked fraction).

    Turbulence: u' = TI * |u_mean| * n(t), n three independent unit-variance first-order
    Gauss-Markov (Ornstein-Uhlenbeck) processes with time scale T (default D/U0), shared by all
    points (the vehicle is smaller than the energy-containing eddies).
    """

    def __init__(
        self,
        exit_center_ned_m: Sequence[float],
        direction_ned: Sequence[float],
        exit_diameter_m: float,
        exit_speed_m_s: float,
        turbulence_intensity: float = 0.0,
        blocked_sector_deg: Sequence[float] | None = None,
        turbulence_time_scale_s: float | None = None,
        time_profile: TimeProfile = CONSTANT_PROFILE,
        seed_seq: np.random.SeedSequence | None = None,
    ) -> None:
        self.exit_center = tuple(float(v) for v in exit_center_ned_m)
        n = math.sqrt(sum(float(v) ** 2 for v in direction_ned))
        self.direction = tuple(float(v) / n for v in direction_ned)
        self.exit_diameter_m = float(exit_diameter_m)
        self.exit_speed_m_s = float(exit_speed_m_s)
        self.turbulence_intensity = float(turbulence_intensity)
        self.time_profile = time_profile
        D = self.exit_diameter_m
        self.core_length_m = JET_POTENTIAL_CORE_DIAMETERS * D
        self.virtual_origin_m = self.core_length_m - JET_DECAY_CONSTANT_B * D
        self.core_end_half_width_m = JET_SPREAD_RATE * JET_DECAY_CONSTANT_B * D
        self.turbulence_time_scale_s = (
            float(turbulence_time_scale_s) if turbulence_time_scale_s is not None else D / self.exit_speed_m_s
        )
        # Angle reference e1 (0 deg) and e2 (90 deg) = d x e1, right-handed about d.
        dx, dy, dz = self.direction
        ex, ey, ez = (-dz * dx, -dz * dy, 1.0 - dz * dz)       # down minus its axial part
        ne = math.sqrt(ex * ex + ey * ey + ez * ez)
        if ne < 1e-6:                                           # vertical jet: use north
            ex, ey, ez = (1.0 - dx * dx, -dx * dy, -dx * dz)
            ne = math.sqrt(ex * ex + ey * ey + ez * ez)
        self.angle_ref_e1 = (ex / ne, ey / ne, ez / ne)
        e1 = self.angle_ref_e1
        self.angle_ref_e2 = (dy * e1[2] - dz * e1[1], dz * e1[0] - dx * e1[2], dx * e1[1] - dy * e1[0])
        if blocked_sector_deg is not None:
            a0, a1 = float(blocked_sector_deg[0]), float(blocked_sector_deg[1])
            length = (a1 - a0) % 360.0
            self.blocked_sector_deg: tuple[float, float] | None = (a0, a1)
            self._block_start_rad = math.radians(a0 % 360.0)
            self._block_len_rad = math.radians(length)
            self.blocked_fraction = length / 360.0
        else:
            self.blocked_sector_deg = None
            self._block_start_rad = 0.0
            self._block_len_rad = 0.0
            self.blocked_fraction = 0.0
        self._open_fraction = 1.0 - self.blocked_fraction
        # Hot path: a jet along a world axis (direction exactly +-1 on one axis, +0.0 on the
        # others) gives x and r with fewer operations and the same bits (add_velocities_flat).
        self._axis = -1
        for i in (0, 1, 2):
            others = [self.direction[j] for j in (0, 1, 2) if j != i]
            if abs(self.direction[i]) == 1.0 and all(v == 0.0 and math.copysign(1.0, v) > 0.0 for v in others):
                self._axis = i
                self._axis_positive = self.direction[i] > 0.0
                self._axis_centre = tuple(self.exit_center[j] for j in (i, *(k for k in (0, 1, 2) if k != i)))
        self._exit_radius_m = 0.5 * self.exit_diameter_m
        self._far_k = self.exit_speed_m_s * JET_DECAY_CONSTANT_B * self.exit_diameter_m
        self._far_open = math.sqrt(1.0 - self.blocked_fraction)
        # Turbulence state (unit variance OU per world axis).
        self._noise = NormalRows(seed_seq or np.random.SeedSequence(0), 3)
        self._rows = self._noise.rows     # next(self._rows): a draw without a Python frame
        r0 = self._noise.row()
        self._n = [r0[0], r0[1], r0[2]]   # start in the stationary distribution
        self._ou_cache: tuple[float, float, float] = (-1.0, 0.0, 0.0)

    # -- mean field ----------------------------------------------------------------------------
    def mean_speed_m_s(self, x_m: float, r_m: float, angle_rad: float = 0.0) -> float:
        """Mean speed along the axis (m/s) at axial distance x_m, radius r_m and angle angle_rad
        (about the axis from the documented reference), before the time profile."""
        u = self._profile(x_m, r_m)
        if self._block_len_rad > 0.0 and u > 0.0:
            u *= self._open_factor(x_m, r_m, angle_rad)
        return u

    def half_width_m(self, x_m: float) -> float:
        """Radius (m) where the unblocked mean speed falls to half the centreline value."""
        xp = self.core_length_m
        if x_m >= xp:
            return JET_SPREAD_RATE * (x_m - self.virtual_origin_m)
        s = max(x_m, 0.0) / xp
        return 0.5 * self.exit_diameter_m * (1.0 - s) + s * self.core_end_half_width_m

    def centreline_speed_m_s(self, x_m: float) -> float:
        """Unblocked centreline mean speed (m/s) at axial distance x_m."""
        return self._profile(x_m, 0.0)

    def _profile(self, x: float, r: float) -> float:
        if x <= 0.0:
            return 0.0
        xp = self.core_length_m
        U0 = self.exit_speed_m_s
        if x < xp:
            s = x / xp
            r_core = 0.5 * self.exit_diameter_m * (1.0 - s)
            if r <= r_core:
                return U0
            b = s * self.core_end_half_width_m
            q = (r - r_core) / b
            return U0 * math.exp(-LN2 * q * q)
        xv = x - self.virtual_origin_m
        rh = JET_SPREAD_RATE * xv
        q = r / rh
        return U0 * JET_DECAY_CONSTANT_B * self.exit_diameter_m / xv * math.exp(-LN2 * q * q)

    def _open_factor(self, x: float, r: float, angle: float) -> float:
        """Open fraction of the exit seen by a point, smoothed by the shear layer (see class doc)."""
        xp = self.core_length_m
        if x < xp:
            w = (x / xp) * self.core_end_half_width_m
            lam = 0.0
        else:
            w = JET_SPREAD_RATE * (x - self.virtual_origin_m)
            lam = (x - xp) / xp
            if lam >= 1.0:
                return self._far_open
        L = self._block_len_rad
        if r * math.pi <= w:
            open_near = self._open_fraction
        else:
            phi = (angle - self._block_start_rad) % _TWO_PI
            half = w / r
            if half < 1e-9:
                open_near = 0.0 if 0.0 < phi < L else 1.0
            else:
                lo = phi - half
                hi = phi + half
                # Overlap of [lo, hi] with the sector [0, L] and its images at +-2 pi.
                blocked = 0.0
                a = hi if hi < L else L
                b = lo if lo > 0.0 else 0.0
                if a > b:
                    blocked += a - b
                if hi > _TWO_PI:
                    a = hi if hi < _TWO_PI + L else _TWO_PI + L
                    if a > _TWO_PI:
                        blocked += a - (lo if lo > _TWO_PI else _TWO_PI)
                if lo < L - _TWO_PI:
                    b = lo if lo > -_TWO_PI else -_TWO_PI
                    blocked += (hi if hi < L - _TWO_PI else L - _TWO_PI) - b
                open_near = 1.0 - blocked / (2.0 * half)
        if lam <= 0.0:
            return open_near
        return (1.0 - lam) * open_near + lam * self._far_open

    # -- WindField -----------------------------------------------------------------------------
    def velocity_ned_m_s(self, t_s: float, pos_ned_m: Sequence[float]) -> Vec3:
        v = self.velocities_ned_m_s(t_s, (pos_ned_m,))[0]
        return (v[0], v[1], v[2])

    def velocities_ned_m_s(self, t_s: float, points: Sequence[Sequence[float]]) -> list[list[float]]:
        s = self.time_profile.scale(t_s)
        cx, cy, cz = self.exit_center
        dx, dy, dz = self.direction
        ti = self.turbulence_intensity
        n = self._n
        # velocity = s * u * (d + TI n): mean along the axis plus isotropic fluctuation.
        gx, gy, gz = dx + ti * n[0], dy + ti * n[1], dz + ti * n[2]
        blocked = self._block_len_rad > 0.0
        e1 = self.angle_ref_e1
        e2 = self.angle_ref_e2
        xp = self.core_length_m
        U0 = self.exit_speed_m_s
        R = 0.5 * self.exit_diameter_m
        bp = self.core_end_half_width_m
        x0 = self.virtual_origin_m
        far_k = U0 * JET_DECAY_CONSTANT_B * self.exit_diameter_m
        exp = math.exp
        sqrt = math.sqrt
        out = []
        for p in points:
            px, py, pz = p[0] - cx, p[1] - cy, p[2] - cz
            x = px * dx + py * dy + pz * dz
            if x <= 0.0:
                out.append([0.0, 0.0, 0.0])
                continue
            rx, ry, rz = px - x * dx, py - x * dy, pz - x * dz
            r = sqrt(rx * rx + ry * ry + rz * rz)
            # Same as _profile(x, r), inlined for the hot path.
            if x < xp:
                sx = x / xp
                r_core = R * (1.0 - sx)
                if r <= r_core:
                    u = U0
                else:
                    q = (r - r_core) / (sx * bp)
                    u = U0 * exp(-LN2 * q * q)
            else:
                xv = x - x0
                q = r / (JET_SPREAD_RATE * xv)
                u = far_k / xv * exp(-LN2 * q * q)
            if blocked and u > 1e-12:
                ang = math.atan2(rx * e2[0] + ry * e2[1] + rz * e2[2], rx * e1[0] + ry * e1[1] + rz * e1[2])
                u *= self._open_factor(x, r, ang)
            u *= s
            out.append([u * gx, u * gy, u * gz])
        return out

    def add_velocities_flat(self, t_s: float, flat: Sequence[float],
                            acc: list[float] | None) -> list[float]:
        """Hot path of the vehicle step: add this jet's velocity at the points
        ``flat = (x0, y0, z0, x1, y1, z1, ...)`` (NED, m) to ``acc`` (same layout, m/s; None:
        a sum that starts at 0.0) and return it.

        The same arithmetic as ``velocities_ned_m_s``, hence the same bits in the sum (see
        ``_speed``); a constant time profile (s = 1) is not multiplied in. The vehicle's five
        points are unrolled (a loop costs more than the arithmetic it repeats).
        """
        tp = self.time_profile
        s = 1.0 if tp.kind == "constant" else tp.scale(t_s)
        dx, dy, dz = self.direction
        ti = self.turbulence_intensity
        n0, n1, n2 = self._n
        gx, gy, gz = dx + ti * n0, dy + ti * n1, dz + ti * n2
        speed = self._speed
        if len(flat) == 15:
            x1, y1, z1, x2, y2, z2, x3, y3, z3, x4, y4, z4, x5, y5, z5 = flat
            u1 = speed(x1, y1, z1)
            u2 = speed(x2, y2, z2)
            u3 = speed(x3, y3, z3)
            u4 = speed(x4, y4, z4)
            u5 = speed(x5, y5, z5)
            if s != 1.0:
                u1 *= s
                u2 *= s
                u3 *= s
                u4 *= s
                u5 *= s
            if acc is None:
                return [0.0 + u1 * gx, 0.0 + u1 * gy, 0.0 + u1 * gz, 0.0 + u2 * gx, 0.0 + u2 * gy, 0.0 + u2 * gz,
                        0.0 + u3 * gx, 0.0 + u3 * gy, 0.0 + u3 * gz, 0.0 + u4 * gx, 0.0 + u4 * gy, 0.0 + u4 * gz,
                        0.0 + u5 * gx, 0.0 + u5 * gy, 0.0 + u5 * gz]
            us = [u1, u2, u3, u4, u5]
        else:
            us = []
            for i in range(0, len(flat), 3):
                u = speed(flat[i], flat[i + 1], flat[i + 2])
                us.append(u * s if s != 1.0 else u)
        if acc is None:
            acc = [0.0] * len(flat)
        i = 0
        for u in us:
            acc[i] += u * gx
            acc[i + 1] += u * gy
            acc[i + 2] += u * gz
            i += 3
        return acc

    def _speed(self, fx: float, fy: float, fz: float) -> float:
        """Mean speed (m/s, before the time profile, blocked sector included) at the world point
        (fx, fy, fz), 0.0 behind the exit: the arithmetic of ``velocities_ned_m_s``.

        A point behind the exit gets 0.0, where velocities_ned_m_s gives the zero vector: in a
        sum from 0.0 both leave the sum as it is (0.0 + 0.0 * g is 0.0; a sum that starts at
        +0.0 is never -0.0). For a jet along a world axis (``_axis``) x is +-(p - c) on that axis
        and r the root of the squares of the two others: the terms left out are exact zeros
        (p * 0.0 added to a non-zero x, x * 0.0 subtracted, 0.0 * 0.0 added to a square).
        """
        axis = self._axis
        if axis == 0:
            ca, cb, cc = self._axis_centre
            x = fx - ca if self._axis_positive else ca - fx
            if x <= 0.0:
                return 0.0
            rx, ry, rz = 0.0, fy - cb, fz - cc
            r = math.sqrt(ry * ry + rz * rz)
        elif axis == 2:
            ca, cb, cc = self._axis_centre
            x = fz - ca if self._axis_positive else ca - fz
            if x <= 0.0:
                return 0.0
            rx, ry, rz = fx - cb, fy - cc, 0.0
            r = math.sqrt(rx * rx + ry * ry)
        elif axis == 1:
            ca, cb, cc = self._axis_centre
            x = fy - ca if self._axis_positive else ca - fy
            if x <= 0.0:
                return 0.0
            rx, ry, rz = fx - cb, 0.0, fz - cc
            r = math.sqrt(rx * rx + rz * rz)
        else:
            cx, cy, cz = self.exit_center
            dx, dy, dz = self.direction
            px, py, pz = fx - cx, fy - cy, fz - cz
            x = px * dx + py * dy + pz * dz
            if x <= 0.0:
                return 0.0
            rx, ry, rz = px - x * dx, py - x * dy, pz - x * dz
            r = math.sqrt(rx * rx + ry * ry + rz * rz)
        xp = self.core_length_m
        if x < xp:
            sx = x / xp
            r_core = self._exit_radius_m * (1.0 - sx)
            if r <= r_core:
                u = self.exit_speed_m_s
            else:
                q = (r - r_core) / (sx * self.core_end_half_width_m)
                u = self.exit_speed_m_s * math.exp(_NEG_LN2 * q * q)
        else:
            xv = x - self.virtual_origin_m
            q = r / (JET_SPREAD_RATE * xv)
            u = self._far_k / xv * math.exp(_NEG_LN2 * q * q)
        if self._block_len_rad > 0.0 and u > 1e-12:
            u *= self._open_factor(x, r, self._angle(rx, ry, rz))
        return u

    def _angle(self, rx: float, ry: float, rz: float) -> float:
        """Angle (rad) about the axis of the offset (rx, ry, rz) from it, from the reference e1."""
        e1 = self.angle_ref_e1
        e2 = self.angle_ref_e2
        return math.atan2(rx * e2[0] + ry * e2[1] + rz * e2[2], rx * e1[0] + ry * e1[1] + rz * e1[2])

    def advance(self, t_s: float, dt_s: float) -> None:
        # _claim inlined (the hot path): a second call for the interval just advanced is a no-op
        t_end = t_s + dt_s
        if dt_s <= 0.0 or abs(t_end - self._t_state_s) < 1e-9:
            return
        self._t_state_s = t_end
        dt_c, a, b = self._ou_cache
        if dt_c != dt_s:
            a = math.exp(-dt_s / self.turbulence_time_scale_s)
            b = math.sqrt(1.0 - a * a)
            self._ou_cache = (dt_s, a, b)
        w0, w1, w2 = next(self._rows)
        n = self._n
        n[0] = a * n[0] + b * w0
        n[1] = a * n[1] + b * w1
        n[2] = a * n[2] + b * w2


class DrydenWind(_Advancing):
    """Dryden turbulence (MIL-F-8785C / MIL-HDBK-1797 low-altitude form) on a mean wind.

    Inputs: ``intensity_m_s`` = sigma_w (vertical rms, the spec's 0.1 W20) and
    ``scale_length_m`` = L_w (the vertical scale length: L_w = h in MIL-F-8785C, h/2 in
    MIL-HDBK-1797, which fixes the altitude h). Horizontal axes follow the low-altitude rules
    (h in ft): sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4,
    L_u = h / (0.177 + 0.000823 h)^1.2, L_v = L_u (8785C) or L_u/2 (1797). Below 10 ft the same
    formulas are used (they are smooth and tend to the constant ratios 2.0 and 8.0 h as h -> 0).

    Forming filters with V the Taylor advection speed (|mean wind|, at least 1 m/s, or
    ``reference_speed_m_s``): u first order with time constant L_u/V; v and w second order
    (1 + sqrt(3) T s)/(1 + T s)^2, T = L/V (8785C; 1797 uses 2 L_v for v). Each channel is
    discretised exactly (matrix exponential, Van Loan noise covariance) and scaled so its
    stationary variance is sigma^2 exactly. u is along the mean wind's horizontal direction
    (north when calm), v to its right, w down. The field is spatially uniform (frozen over the
    vehicle's 0.16 m).
    """

    def __init__(
        self,
        mean_wind_ned_m_s: Sequence[float],
        intensity_m_s: float,
        scale_length_m: float,
        spec: str = "mil_f_8785c",
        reference_speed_m_s: float | None = None,
        time_profile: TimeProfile = CONSTANT_PROFILE,
        seed_seq: np.random.SeedSequence | None = None,
    ) -> None:
        self.mean = tuple(float(v) for v in mean_wind_ned_m_s)
        self.spec = spec
        self.time_profile = time_profile
        sigma_w = float(intensity_m_s)
        L_w = float(scale_length_m)
        h_m = L_w if spec == "mil_f_8785c" else 2.0 * L_w
        h_ft = h_m * FT_PER_M
        k = 0.177 + 0.000823 * h_ft
        sigma_uv = sigma_w / k ** 0.4
        L_u = h_m / k ** 1.2
        L_v = L_u if spec == "mil_f_8785c" else 0.5 * L_u
        self.altitude_m = h_m
        self.sigma_m_s = (sigma_uv, sigma_uv, sigma_w)
        self.scale_lengths_m = (L_u, L_v, L_w)
        speed = math.hypot(math.hypot(self.mean[0], self.mean[1]), self.mean[2])
        self.reference_speed_m_s = (
            float(reference_speed_m_s) if reference_speed_m_s is not None
            else max(speed, DRYDEN_MIN_REFERENCE_SPEED_M_S)
        )
        V = self.reference_speed_m_s
        self.time_constants_s = (
            L_u / V,
            (2.0 * L_v if spec == "mil_hdbk_1797" else L_v) / V,
            L_w / V,
        )
        heading = math.atan2(self.mean[1], self.mean[0]) if math.hypot(self.mean[0], self.mean[1]) > 1e-9 else 0.0
        self._cos_h, self._sin_h = math.cos(heading), math.sin(heading)
        self._noise = NormalRows(seed_seq or np.random.SeedSequence(0), 5)
        self._coeffs_dt = -1.0
        self._coeffs: tuple = ()
        # States: u (1), v (2), w (2), started from the stationary distribution.
        self._state = [0.0] * 5
        self._init_stationary()
        self._gust = [0.0, 0.0, 0.0]
        self._update_gust()

    # Continuous second-order channel (1 + sqrt3 T s)/(1 + T s)^2 in controllable form:
    #   x' = A x + B w, y = C x, A = [[0, 1], [-1/T^2, -2/T]], B = [0, 1], C = [1/T^2, sqrt3/T].
    @staticmethod
    def _second_order(T: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        A = np.array([[0.0, 1.0], [-1.0 / T ** 2, -2.0 / T]])
        B = np.array([[0.0], [1.0]])
        C = np.array([[1.0 / T ** 2, math.sqrt(3.0) / T]])
        return A, B, C

    def _discretise(self, dt_s: float) -> tuple:
        """Exact discretisation for step dt_s; outputs scaled to stationary variance sigma^2."""
        from scipy.linalg import cholesky, expm, solve_discrete_lyapunov

        Tu, Tv, Tw = self.time_constants_s
        su, sv, sw = self.sigma_m_s
        a_u = math.exp(-dt_s / Tu)
        b_u = su * math.sqrt(1.0 - a_u * a_u)
        chans = []
        for T, sigma in ((Tv, sv), (Tw, sw)):
            A, B, C = self._second_order(T)
            n = 2
            # Van Loan: expm([[-A, B B^T], [0, A^T]] dt) -> Ad and Qd for unit white noise.
            M = np.zeros((2 * n, 2 * n))
            M[:n, :n] = -A
            M[:n, n:] = B @ B.T
            M[n:, n:] = A.T
            E = expm(M * dt_s)
            Ad = E[n:, n:].T
            Qd = Ad @ E[:n, n:]
            Qd = 0.5 * (Qd + Qd.T)
            P = solve_discrete_lyapunov(Ad, Qd)
            var = float((C @ P @ C.T)[0, 0])
            g = sigma / math.sqrt(var) if var > 0.0 else 0.0
            Lq = cholesky(Qd + 1e-300 * np.eye(2), lower=True)
            chans.append((Ad, Lq, (C * g).ravel(), P))
        return (a_u, b_u, chans)

    def _ensure(self, dt_s: float) -> None:
        if dt_s != self._coeffs_dt:
            a_u, b_u, chans = self._discretise(dt_s)
            flat = [a_u, b_u]
            for Ad, Lq, Cg, _P in chans:
                flat += [Ad[0, 0], Ad[0, 1], Ad[1, 0], Ad[1, 1], Lq[0, 0], Lq[1, 0], Lq[1, 1], Cg[0], Cg[1]]
            self._coeffs = tuple(float(v) for v in flat)
            self._coeffs_dt = dt_s

    def _init_stationary(self) -> None:
        """Draw the initial state from the stationary distribution (unit-noise state covariance)."""
        from scipy.linalg import cholesky

        _a_u, _b_u, chans = self._discretise(0.002)
        w = self._noise.row()
        self._state[0] = self.sigma_m_s[0] * w[0]
        for i, (_Ad, _Lq, _Cg, P) in enumerate(chans):
            Lp = cholesky(P + 1e-300 * np.eye(2), lower=True)
            z0, z1 = w[1 + 2 * i], w[2 + 2 * i]
            self._state[1 + 2 * i] = float(Lp[0, 0] * z0)
            self._state[2 + 2 * i] = float(Lp[1, 0] * z0 + Lp[1, 1] * z1)
        self._ensure(0.002)

    def _update_gust(self) -> None:
        c = self._coeffs
        x = self._state
        u = x[0]
        v = c[9] * x[1] + c[10] * x[2]
        w = c[18] * x[3] + c[19] * x[4]
        ch, sh = self._cos_h, self._sin_h
        g = self._gust
        g[0] = ch * u - sh * v
        g[1] = sh * u + ch * v
        g[2] = w

    def gust_ned_m_s(self) -> Vec3:
        """Current turbulent part (without mean and time profile), NED, m/s."""
        return (self._gust[0], self._gust[1], self._gust[2])

    def velocity_ned_m_s(self, t_s: float, pos_ned_m: Sequence[float]) -> Vec3:
        s = self.time_profile.scale(t_s)
        m, g = self.mean, self._gust
        return (s * (m[0] + g[0]), s * (m[1] + g[1]), s * (m[2] + g[2]))

    def velocities_ned_m_s(self, t_s: float, points: Sequence[Sequence[float]]) -> list[list[float]]:
        v = self.velocity_ned_m_s(t_s, (0.0, 0.0, 0.0))
        return [[v[0], v[1], v[2]] for _ in points]

    def add_velocities_flat(self, t_s: float, flat: Sequence[float],
                            acc: list[float] | None) -> list[float]:
        """Add the (uniform) velocity at the points ``flat`` (x0, y0, z0, x1, ...) to ``acc``
        (None: a sum that starts at 0.0) and return it."""
        v0, v1, v2 = self.velocity_ned_m_s(t_s, (0.0, 0.0, 0.0))
        return _add_uniform(v0, v1, v2, len(flat), acc)

    def advance(self, t_s: float, dt_s: float) -> None:
        if not self._claim(t_s, dt_s):
            return
        self._ensure(dt_s)
        c = self._coeffs
        x = self._state
        w = next(self._noise.rows)
        x[0] = c[0] * x[0] + c[1] * w[0]
        x1, x2 = x[1], x[2]
        x[1] = c[2] * x1 + c[3] * x2 + c[6] * w[1]
        x[2] = c[4] * x1 + c[5] * x2 + c[7] * w[1] + c[8] * w[2]
        x3, x4 = x[3], x[4]
        x[3] = c[11] * x3 + c[12] * x4 + c[15] * w[3]
        x[4] = c[13] * x3 + c[14] * x4 + c[16] * w[3] + c[17] * w[4]
        self._update_gust()


def _add_component(c: Any, t_s: float, flat: Sequence[float], acc: list[float] | None) -> list[float]:
    """WindSum.velocities_flat for a component without add_velocities_flat: its batch call
    (else one point at a time), added point by point to acc (None: zeros)."""
    if acc is None:
        acc = [0.0] * len(flat)
    batch = getattr(c, "velocities_ned_m_s", None)
    pts = [tuple(flat[i:i + 3]) for i in range(0, len(flat), 3)]
    vs = batch(t_s, pts) if batch is not None else [c.velocity_ned_m_s(t_s, p) for p in pts]
    for j, v in enumerate(vs):
        acc[3 * j] += v[0]
        acc[3 * j + 1] += v[1]
        acc[3 * j + 2] += v[2]
    return acc


class WindSum:
    """Sum of components; itself a WindField. An empty sum is still air."""

    def __init__(self, components: Sequence[Any] = ()) -> None:
        self.components = tuple(components)
        self._adders_of: tuple | None = None
        self._adders: tuple = ()

    def velocity_ned_m_s(self, t_s: float, pos_ned_m: Sequence[float]) -> Vec3:
        x = y = z = 0.0
        for c in self.components:
            v = c.velocity_ned_m_s(t_s, pos_ned_m)
            x += v[0]
            y += v[1]
            z += v[2]
        return (x, y, z)

    def velocities_ned_m_s(self, t_s: float, points: Sequence[Sequence[float]]) -> list[list[float]]:
        out = [[0.0, 0.0, 0.0] for _ in points]
        for c in self.components:
            batch = getattr(c, "velocities_ned_m_s", None)
            vs = batch(t_s, points) if batch is not None else [c.velocity_ned_m_s(t_s, p) for p in points]
            for acc, v in zip(out, vs):
                acc[0] += v[0]
                acc[1] += v[1]
                acc[2] += v[2]
        return out

    def velocities_flat(self, t_s: float, flat: Sequence[float]) -> list[float]:
        """The summed wind at the points ``flat = (x0, y0, z0, x1, y1, z1, ...)``, NED, m, as one
        flat list (vx0, vy0, vz0, vx1, ...), m/s: the same numbers as velocities_ned_m_s (each
        component added in turn to a sum that starts at 0.0), without a list per point (the
        vehicle step's hot path)."""
        comps = self.components
        if self._adders_of is not comps:      # bound once per components tuple
            self._adders = tuple(getattr(c, "add_velocities_flat", None) or functools.partial(_add_component, c)
                                 for c in comps)
            self._adders_of = comps
        acc = None
        for add in self._adders:
            acc = add(t_s, flat, acc)
        return [0.0] * len(flat) if acc is None else acc

    def advance(self, t_s: float, dt_s: float) -> None:
        for c in self.components:
            c.advance(t_s, dt_s)


@dataclass
class World:
    """A loaded world: name (file stem), air density (kg/m^3), the summed wind, its file."""

    name: str
    air_density_kg_m3: float
    wind: WindSum
    path: str
    description: str = ""
    components_spec: list[dict] = field(default_factory=list)   # the validated YAML entries


# ---- loading and validation ------------------------------------------------------------------

MAX_TURBULENCE_INTENSITY = 0.5
MAX_AIR_DENSITY_KG_M3 = 2.0   # well above any atmospheric value
#: How far from 1 the norm of a jet's ``direction_ned`` may be (a unit vector written to 3-4 digits).
UNIT_VECTOR_TOLERANCE = 1e-3


def _keys(cls: type, tag: str, required: Mapping[str, Rule], optional: Mapping[str, Rule] | None = None) -> Record:
    """A component or profile entry: ``tag`` (already read) and the ``required`` keys must be
    present, the ``optional`` ones may be; a key left out takes ``cls``'s own default."""
    rules = {**required, **(optional or {})}
    return Record(cls, rules, required=tuple(required), allowed=(tag, *rules))


_PROFILES = {
    "constant": _keys(TimeProfile, "kind", {}),
    "step": _keys(TimeProfile, "kind", {"at_s": Number(ge=0.0), "scale_after": Number(ge=0.0)}),
    "ramp": _keys(TimeProfile, "kind", {"from_s": Number(ge=0.0), "to_s": Number(), "scale_after": Number(ge=0.0)}),
    "sine": _keys(TimeProfile, "kind", {"period_s": Number(gt=0.0), "amplitude": Number(ge=0.0, le=1.0)}),
}


def _time_profile(ck: Checker, d: Any, key: str) -> TimeProfile:
    if not isinstance(d, Mapping):
        raise ck.fail(key, f"must be a mapping with 'kind', got {kind(d)}")
    name = Choice(tuple(_PROFILES))(ck, d.get("kind"), f"{key}.kind")
    profile = _PROFILES[name](ck, d, key, kind=name)
    if name == "ramp" and not profile.to_s > profile.from_s:
        raise ck.fail(f"{key}.to_s", f"must be > {profile.from_s:g}, got {d['to_s']}")
    return profile


def _direction(ck: Checker, value: Any, key: str) -> Vec3:
    v = Triple()(ck, value, key)
    norm = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if abs(norm - 1.0) > UNIT_VECTOR_TOLERANCE:
        raise ck.fail(key, f"must be a unit vector (norm {norm:.4f})")
    return v


#: The ground plane of the dynamics (NED z = 0, ``physics.dynamics``): a jet's exit may sit on it
#: (a fan outlet in the floor, ``complex.yaml``), not below it.
GROUND_DOWN_M = 0.0


def _exit_center(ck: Checker, value: Any, key: str) -> Vec3:
    v = Triple()(ck, value, key)
    if v[2] > GROUND_DOWN_M:
        raise ck.fail(key, f"down = {v[2]:g} m is inside the ground (the ground is at down = {GROUND_DOWN_M:g} m; "
                           "an exit must be at or above it)")
    return v


def _blocked_sector(ck: Checker, value: Any, key: str) -> tuple[float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise ck.fail(key, f"must be [from_deg, to_deg], got {value!r}")
    a0, a1 = (Number()(ck, v, f"{key}[{i}]") for i, v in enumerate(value))
    length = (a1 - a0) % 360.0
    if not 0.0 < length < 360.0:
        raise ck.fail(key, f"must span more than 0 and less than 360 deg, got {list(value)!r}")
    return (a0, a1)


_COMPONENTS = {
    "uniform": _keys(UniformWind, "type", {"velocity_ned_m_s": Triple()}, {"time_profile": _time_profile}),
    "jet": _keys(RoundJet, "type", {
        "exit_center_ned_m": _exit_center,
        "direction_ned": _direction,
        "exit_diameter_m": Number(gt=0.0),
        "exit_speed_m_s": Number(gt=0.0),
        "turbulence_intensity": Number(ge=0.0, le=MAX_TURBULENCE_INTENSITY),
    }, {"blocked_sector_deg": _blocked_sector, "turbulence_time_scale_s": Number(gt=0.0), "time_profile": _time_profile}),
    "dryden": _keys(DrydenWind, "type", {
        "mean_wind_ned_m_s": Triple(),
        "intensity_m_s": Number(ge=0.0),
        "scale_length_m": Number(gt=0.0),
    }, {"spec": Choice(DRYDEN_SPECS), "reference_speed_m_s": Number(gt=0.0), "time_profile": _time_profile}),
}
_TURBULENT = ("jet", "dryden")   # take a seeded random stream


def _component(ck: Checker, d: Any, key: str, seed_seq: np.random.SeedSequence) -> Any:
    if not isinstance(d, Mapping):
        raise ck.fail(key, f"must be a mapping with 'type', got {kind(d)}")
    typ = Choice(tuple(_COMPONENTS))(ck, d.get("type"), f"{key}.type")
    return _COMPONENTS[typ](ck, d, key, **({"seed_seq": seed_seq} if typ in _TURBULENT else {}))


_WORLD_KEYS = ("air_density_kg_m3", "wind", "description")
_WORLD = {"air_density_kg_m3": Number(gt=0.0, le=MAX_AIR_DENSITY_KG_M3), "description": Text(empty=True)}


def world_names() -> list[str]:
    """Names of the packaged worlds (files in sitl_vehicle/worlds)."""
    try:
        return sorted(f[:-5] for f in os.listdir(WORLDS_DIR) if f.endswith(".yaml"))
    except OSError:
        return []


def resolve_world_path(name_or_path: str) -> str:
    """A packaged world name ('jet') or a path to a YAML file -> the file path."""
    looks_like_path = (os.sep in name_or_path or "/" in name_or_path
                       or name_or_path.endswith((".yaml", ".yml")) or os.path.isfile(name_or_path))
    if looks_like_path:
        return name_or_path
    return os.path.join(WORLDS_DIR, name_or_path + ".yaml")


def parse_world(data: Any, file: str, name: str, seed: int = 0) -> World:
    """Validate a world mapping (already read from YAML) and build it; errors name file and key."""
    ck = Checker(file, WorldError)
    if data is None:
        raise ck.fail(FILE_KEY, "is empty, expected a mapping with air_density_kg_m3 and wind")
    if not isinstance(data, Mapping):
        raise ck.fail("<top level>", "must be a mapping with air_density_kg_m3 and wind")
    top = ck.fields(data, None, _WORLD, required=("air_density_kg_m3", "wind"), allowed=_WORLD_KEYS)
    comps_raw = data["wind"]
    if comps_raw is None:
        comps_raw = []
    if not isinstance(comps_raw, list):
        raise ck.fail("wind", f"must be a list of components, got {kind(comps_raw)}")
    children = np.random.SeedSequence(int(seed)).spawn(len(comps_raw))
    comps = [_component(ck, c, f"wind[{i}]", children[i]) for i, c in enumerate(comps_raw)]
    return World(name=name, wind=WindSum(comps), path=file, components_spec=[dict(c) for c in comps_raw], **top)


def load_world(name_or_path: str, seed: int = 0) -> World:
    """Load a packaged world by name ('still', 'jet', 'complex', 'unsteady_jet', ...) or a YAML path.

    ``seed`` seeds every turbulence component (each gets its own stream spawned from it), so
    the same seed reproduces the same turbulence. Raises WorldError(file, key, problem).
    """
    path = resolve_world_path(name_or_path)
    if os.path.isdir(path):
        raise WorldError(path, FILE_KEY, "is a directory, expected a world YAML file")
    if not os.path.isfile(path):
        if path != name_or_path:  # a bare name that is no packaged world: name it, not the file it would be
            raise WorldError(name_or_path, FILE_KEY, "no such packaged world (packaged worlds: "
                             + ", ".join(world_names()) + "; or give a world file's path)")
        raise WorldError(path, FILE_KEY, "no such world file (packaged worlds: " + ", ".join(world_names()) + ")")
    data = read_yaml(path, WorldError, key=FILE_KEY, what="world YAML file", loader=YamlLoader)
    name = os.path.splitext(os.path.basename(path))[0]
    return parse_world(data, path, name, seed)
