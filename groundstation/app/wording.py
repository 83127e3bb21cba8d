"""Counts in words for messages and plot titles: ``1 trip``, ``3 trips``, ``2-4 trips``."""

from __future__ import annotations


def counted(low: float, noun: str, high: float | None = None) -> str:
    """``low`` (to ``high``, where that differs) followed by ``noun``, plural unless the count is
    exactly one; counts are printed as whole numbers."""
    lo = int(round(low))
    hi = lo if high is None else int(round(high))
    number = f"{lo}" if hi == lo else f"{lo}-{hi}"
    return f"{number} {noun}{'' if (lo == hi == 1) else 's'}"


__all__ = ["counted"]
