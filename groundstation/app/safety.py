"""What stops a flight: the :class:`Abort` it raises, and the checks that raise it in flight.

An ``Abort`` anywhere in the state machine ends the mission: ``runner.FlightRunner`` records the
reason and lands the vehicle (``landing.abort_landing``) unless the vehicle handles it itself.
"""

from __future__ import annotations

from typing import Sequence


class Abort(Exception):
    """Stop the flight. ``land``: command a landing (False when the vehicle already handles it);
    ``link_lost``: nothing reaches the vehicle any more (its own failsafe lands it)."""

    def __init__(self, reason: str, land: bool = True, link_lost: bool = False):
        super().__init__(reason)
        self.reason = reason
        self.land = land
        self.link_lost = link_lost


def check_in_flight(safety, pos_ned_m: Sequence[float], error_m: float, floor: bool = True) -> None:
    """Abort on a geofence breach or a tracking error beyond the mission's limit (``safety``:
    the mission's ``SafetySpec``; ``error_m`` = |p - p_ref|, m). ``floor`` False leaves the
    fence's floor out: a vehicle that took off from below it (its estimator's ground lies there)
    is held to the floor once it has climbed above it, and a landing goes down to that ground
    again, as ArduPilot's minimum-altitude fence is enabled and dropped."""
    if not safety.inside(pos_ned_m, floor):
        raise Abort(f"geofence breach at {[round(x, 3) for x in pos_ned_m]} "
                    f"(fence {list(safety.geofence_min_ned_m)} .. {list(safety.geofence_max_ned_m)})")
    if error_m > safety.max_tracking_error_m:
        raise Abort(f"tracking error {exceeding(error_m, safety.max_tracking_error_m)} m exceeds max_tracking_error_m "
                    f"{safety.max_tracking_error_m:g} m")


def exceeding(value: float, limit: float, min_decimals: int = 3, max_decimals: int = 9) -> str:
    """``value`` (> ``limit``) with the fewest decimals, at least ``min_decimals``, that still
    read as more than the limit: 0.0201 against 0.02 is "0.0201", not "0.020"."""
    for decimals in range(min_decimals, max_decimals + 1):
        text = f"{value:.{decimals}f}"
        if float(text) > limit:
            return text
    return f"{value:.{max_decimals}f}"
