"""A record that learns across trips: this trip's outbound merged with the map of the trips before.

A delivery drone flies the same round trip again and again. Each outbound records the flow with
the estimate's noise and the moment's turbulence; the mean over trips keeps what repeats (the
flow's structure) and averages the rest down, as iterative learning control does for a repeated
trajectory. :func:`merge_trips` puts this trip's samples and a prior map (``gcs fly --map FILE``,
itself possibly merged) together, at this trip's sample positions:

- the prior at each new sample's position: the mean of its samples within ``max_distance_m`` (the
  ``k`` nearest), moved to the new sample's velocity with the speed correction, their trip count
  and their spread over trips;
- the new sample against it: a flow that changed shows as a difference larger than the records'
  errors and the spread over trips allow, ``|f_new - f_prior|^2 > CHANGE_CHI2 sigma^2`` with
  ``sigma^2 = s_trip^2 + s_rec^2 / n_prior + s_prior^2`` (per axis, averaged over the three;
  99 % of a chi-square of three degrees of freedom), where ``s_trip`` and ``s_rec`` are the
  records' own errors: the disturbance observer's posterior standard deviation over their
  outbound (map meta ``estimate_std_n``; measured between two trips of the steady jet, the
  records differ by 0.010 N rms per axis, and the observer says 0.007-0.015 N for each). The
  record itself then says the prior is stale there: it is forgotten (its weight set to 0) and
  the location starts again from this trip;
- otherwise the running mean over ``min(n_prior, MAX_TRIPS) + 1`` trips, and the spread over
  trips updated with it (Welford's update, the prior's spread standing for its trips).

The merged map has this trip's positions, times and velocities, the merged force (torque: this
trip's), and per sample the trip count and the force's spread over trips (``extra`` arrays
``trips``, ``force_std_ned_n``; map.npz carries them).

Pure: no I/O, no clock.
"""

from __future__ import annotations

import numpy as np

from groundstation.method.dmap import DisturbanceMap, kdtree

__all__ = ["merge_trips", "trip_noise_n", "record_error_n", "CHANGE_CHI2", "MAX_TRIPS", "TRIP_ARRAYS"]

CHANGE_CHI2 = 11.34
"""The chi-square quantile of three degrees of freedom at 99 %: a difference beyond it is a changed flow."""

MAX_TRIPS = 10
"""The prior counts for at most this many trips: a flow that drifts slowly is followed with a
memory of ten trips, not averaged away over the whole history."""

TRIP_ARRAYS = {"trips": 0, "force_std_ned_n": 3}
"""The arrays a merged map carries besides dmap.MAP_ARRAYS (name: width, 0 for a vector)."""


def trip_noise_n(force_ned_n: np.ndarray) -> float:
    """The per-sample noise of a record, N (rms over the axes): its tick-to-tick differences over
    sqrt(2), a slowly changing flow contributing almost nothing at 20 ms."""
    f = np.asarray(force_ned_n, dtype=float)
    if len(f) < 3:
        return 0.0
    d = np.diff(f, axis=0)
    return float(np.sqrt(np.mean(np.sum(d * d, axis=1)) / 2.0))


def record_error_n(dmap: DisturbanceMap) -> np.ndarray:
    """A record's per-sample error, N per axis: its meta's ``estimate_std_n`` (the observer's own),
    else three times the tick-to-tick noise (the record's errors are correlated over about 25
    ticks, so its tick-to-tick differences see a third of them; measured on the jet)."""
    std = dmap.meta.get("estimate_std_n")
    if isinstance(std, list) and len(std) == 3 and all(isinstance(x, (int, float)) and x >= 0 for x in std):
        return np.asarray(std, dtype=float)
    return np.full(3, 3.0 * trip_noise_n(dmap.force_ned_n) / np.sqrt(3.0))


def _extra(dmap: DisturbanceMap, name: str, default: np.ndarray) -> np.ndarray:
    return np.asarray(dmap.extra[name], dtype=float) if name in dmap.extra else default


def merge_trips(prior: DisturbanceMap, trip: DisturbanceMap, *, k: int, max_distance_m: float,
                rotor_drag_1_s: float, mass_kg: float) -> tuple[DisturbanceMap, dict]:
    """``(merged map, figures)`` (module docstring). ``prior`` may carry ``extra`` trips and spread
    (a map merged before); a plain record counts as one trip with no spread."""
    n = len(trip)
    a = trip.arrays()
    figures = {"prior_samples": int(len(prior)), "matched": 0, "forgotten": 0, "mean_trips": 1.0, "max_trips": 1.0,
               "trip_noise_n": trip_noise_n(a["force_ned_n"])}
    if n == 0 or len(prior) == 0:
        merged = trip.copy()
        merged.extra = {"trips": np.ones(n), "force_std_ned_n": np.zeros((n, 3))}
        return merged, figures
    p = prior.arrays()
    prior_trips = _extra(prior, "trips", np.ones(len(prior)))
    prior_std = _extra(prior, "force_std_ned_n", np.zeros((len(prior), 3)))
    kk = max(1, min(int(k), len(prior)))
    dist, idx = kdtree(p["pos_ned_m"]).query(a["pos_ned_m"], k=kk, distance_upper_bound=max_distance_m)
    dist = dist.reshape(n, kk)
    idx = idx.reshape(n, kk)
    valid = np.isfinite(dist)
    count = valid.sum(axis=1)
    safe = np.where(valid, idx, 0)
    w = valid / np.maximum(count, 1)[:, None]  # the mean over the valid neighbours
    # the prior's forces moved to this trip's velocities (the speed correction, horizontal)
    f_nb = p["force_ned_n"][safe].copy()  # (n, k, 3)
    if rotor_drag_1_s:
        dv = a["vel_ned_m_s"][:, None, :] - p["vel_ned_m_s"][safe]
        f_nb[..., :2] -= mass_kg * rotor_drag_1_s * dv[..., :2]
    f_p = np.einsum("nk,nkc->nc", w, f_nb)
    n_p = np.einsum("nk,nk->n", w, prior_trips[safe])
    s_p = np.einsum("nk,nkc->nc", w, prior_std[safe])
    f_i = a["force_ned_n"]
    s_trip = record_error_n(trip)
    s_rec = record_error_n(prior)
    expected = (s_trip ** 2 + s_rec ** 2 / np.maximum(n_p, 1.0)[:, None] + s_p * s_p).mean(axis=1)
    diff = f_i - f_p
    changed = np.sum(diff * diff, axis=1) > CHANGE_CHI2 * expected
    use = (count > 0) & ~changed
    wt = np.where(use, np.minimum(n_p, MAX_TRIPS), 0.0)[:, None]
    mean = (wt * f_p + f_i) / (wt + 1.0)
    var = (wt * (s_p * s_p + (f_p - mean) ** 2) + (f_i - mean) ** 2) / (wt + 1.0)
    merged = DisturbanceMap.from_arrays(meta=dict(trip.meta), t_s=a["t_s"], pos_ned_m=a["pos_ned_m"],
                                        vel_ned_m_s=a["vel_ned_m_s"], force_ned_n=mean,
                                        torque_frd_nm=a["torque_frd_nm"])
    trips = wt[:, 0] + 1.0
    merged.extra = {"trips": trips, "force_std_ned_n": np.sqrt(var)}
    figures.update(matched=int((count > 0).sum()), forgotten=int(((count > 0) & changed).sum()),
                   mean_trips=float(trips.mean()), max_trips=float(trips.max()))
    return merged, figures
