"""The vehicle's thrust scale, measured in the hover before the outbound.

The controller turns an acceleration into a thrust with the mission's mass and sends it as a
fraction of the mission's maximum thrust. When either is off (a battery heavier than written down,
motors weaker than their datasheet, a thrust curve that is not linear), every commanded
acceleration is scaled by the same factor: the disturbance estimate sees the hover's part of it as
a steady vertical force and cancels it, but the rest (the reference's accelerations, the position
loop's corrections) comes out too strong or too weak, in both legs alike (docs/results.md "With a
wrong vehicle model"). PX4 estimates the same factor in flight for the same reason
(``mc_hover_thrust_estimator``: the hover thrust from the vertical acceleration).

:class:`HoverThrustScale` takes it from the hover that ends the take-off (the reference holds the
vehicle at A for ``settle_s``): the collective thrust that held the vehicle there, against the
model's ``m g``,

    kappa = integral(T cos(tilt) dt) / (m (g t_w - dv_down))

over the hover's last :data:`WINDOW_S` (``t_w`` the time its ticks span, ``dv_down`` the change of
the vehicle's downward velocity between its first and last tick): the vertical momentum balance
of the window, the thrust held from one tick to the next. It holds whatever the vehicle does in
the window, so a hover that has not settled, or ticks lost on the link, bias nothing; averaging
only the slow ticks did (over 50 ± 20 ms with 20 % loss, a take-off still swinging by ±5 cm kept
42 of its 71 ticks and measured 1.062 for a vehicle the balance puts at 0.993). ``kappa`` below 1: the vehicle needs less thrust than the
model says (it is lighter, or its motors stronger). The flight then sends ``kappa T`` for every
thrust ``T`` the controller asks, so the vehicle accelerates as the model expects; the estimate
and the map stay in the model's units.

A vertical flow at A would read as a thrust error. The scale is therefore adopted only where it
differs from 1 by more than :data:`ADOPT_MARGIN` (a force of that share of the weight), and a
mission turns it off with ``vehicle.thrust_scale: false``.

Pure: no I/O, no clock.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

__all__ = ["HoverThrustScale", "WINDOW_S", "ADOPT_MARGIN", "MIN_TICKS", "SCALE_RANGE"]

WINDOW_S = 2.0
"""The hover's last seconds the scale is measured over, s: the settle at A is 3 s (reference
DEFAULT_SETTLE_S, the position loop's 2 % settling time), its first second still settles."""

ADOPT_MARGIN = 0.03
"""The scale replaces 1 only when it differs from it by more than this: a vertical force of 3 % of
the weight at the take-off point (4.5 mN on the paper's 154 g vehicle, about a quarter of the jet's
peak) is not taken for a wrong vehicle. windback's SITL with its own vehicle measures 0.998-1.002."""

MIN_TICKS = 10
"""Fewer ticks than this in the window measure nothing (0.2 s at 50 Hz)."""

SCALE_RANGE = (0.5, 2.0)
"""A scale outside this range is no hover of the vehicle the mission describes (its mass or thrust
off by a factor of two): it is reported and not applied."""


class HoverThrustScale:
    """Collects the hover's ticks and gives the thrust scale (module docstring)."""

    def __init__(self, mass_kg: float, gravity_m_s2: float):
        if not (math.isfinite(mass_kg) and mass_kg > 0.0):
            raise ValueError(f"HoverThrustScale(): mass_kg must be > 0, got {mass_kg}")
        self.mass_kg = float(mass_kg)
        self.gravity_m_s2 = float(gravity_m_s2)
        self.ticks = 0
        self._impulse_n_s = 0.0   # integral of T cos(tilt) dt over the ticks so far
        self._span_s = 0.0
        self._first_v_down: float | None = None
        self._prev: tuple[float, float, float] | None = None  # (t_s, T cos(tilt), v_down) of the last tick
        self.measured: float | None = None
        self.adopted = False
        self.reason = "not measured"

    def add(self, t_s: float, thrust_n: float, q_wxyz: Sequence[float], vel_ned_m_s: Sequence[float]) -> None:
        """One tick of the hover window: the collective thrust acting on the vehicle (the motor
        model's), its attitude and its velocity."""
        w, x, y, z = (float(c) for c in q_wxyz)
        cos_tilt = 1.0 - 2.0 * (x * x + y * y)  # R_ned_frd[2][2]: body z against the vertical
        t, lift, v_down = float(t_s), float(thrust_n) * cos_tilt, float(vel_ned_m_s[2])
        if self._prev is None:
            self._first_v_down = v_down
        elif t > self._prev[0]:
            dt = t - self._prev[0]
            self._impulse_n_s += self._prev[1] * dt   # the thrust sent at a tick acts until the next
            self._span_s += dt
        self._prev = (t, lift, v_down)
        self.ticks += 1

    def finish(self) -> float:
        """Compute the scale from the ticks collected; returns the scale to apply (1 unless adopted)."""
        if self.ticks < MIN_TICKS or self._span_s <= 0.0:
            self.reason = f"not measured: {self.ticks} hover ticks"
            return 1.0
        dv_down = self._prev[2] - self._first_v_down
        kappa = self._impulse_n_s / (self.mass_kg * (self.gravity_m_s2 * self._span_s - dv_down))
        self.measured = kappa
        if not SCALE_RANGE[0] <= kappa <= SCALE_RANGE[1]:
            self.reason = (f"measured {kappa:.3f}, outside {SCALE_RANGE[0]:g}..{SCALE_RANGE[1]:g}: not the vehicle "
                           "the mission describes; not applied")
        elif abs(kappa - 1.0) <= ADOPT_MARGIN:
            self.reason = f"measured {kappa:.3f}, within {ADOPT_MARGIN:g} of the model: not applied"
        else:
            self.adopted = True
            self.reason = f"measured {kappa:.3f} of the model's m g in the hover at A: thrust commands scaled by it"
        return kappa if self.adopted else 1.0

    @property
    def scale(self) -> float:
        return self.measured if self.adopted and self.measured is not None else 1.0

    def as_dict(self) -> dict:
        return {"measured": self.measured, "applied": self.scale, "adopted": self.adopted,
                "hover_ticks": self.ticks, "reason": self.reason}
