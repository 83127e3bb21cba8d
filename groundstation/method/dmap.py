"""The disturbance map: force and torque estimates recorded against position on the outbound
leg, looked up by position on the return leg.

Samples arrive at the control rate (50 Hz) with :meth:`DisturbanceMap.append`. Lookup uses a
KD-tree (``scipy.spatial.cKDTree``) built lazily on the first query after the last append, so a
query costs tens of microseconds whatever the map's length (the paper scanned all samples).
Options (mission key ``map``): ``nearest`` sample (the paper) or inverse-distance weighting
over ``k`` neighbours (``idw``), ``max_distance_m`` beyond which there is no feed-forward, and
the look-ahead of :class:`MapFeedForward` (query where the vehicle will be when the command
takes effect). :meth:`DisturbanceMap.lag_compensated` and
:meth:`DisturbanceMap.smoothed_along_path` improve a finished recording before the return.

No I/O: the file map.npz (its arrays are :data:`MAP_ARRAYS`) is written and read by
``groundstation.app.mapfile`` through :meth:`DisturbanceMap.arrays`,
:meth:`DisturbanceMap.from_arrays` and :func:`check_arrays`.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from groundstation.method.control import DEFAULT_INNER_LOOP

__all__ = [
    "kdtree",
    "prefetch_kdtree",
    "MapQueryError",
    "MAP_ARRAYS",
    "check_arrays",
    "LOOKUPS",
    "DEFAULT_LOOKUP",
    "DEFAULT_K",
    "DEFAULT_MAX_DISTANCE_M",
    "DEFAULT_IDW_POWER",
    "DEFAULT_LOOKAHEAD_S",
    "DEFAULT_VERTICAL_LOOKAHEAD_S",
    "MapSample",
    "DisturbanceMap",
    "MapFeedForward",
]

#: Arrays of a map file, in DESIGN's names, with their per-sample width (0: scalar).
MAP_ARRAYS = {"t_s": 0, "pos_ned_m": 3, "vel_ned_m_s": 3, "force_ned_n": 3, "torque_frd_nm": 3}

#: Lookup methods.
LOOKUPS = ("nearest", "idw")

#: The paper's lookup: the record of the nearest outbound sample.
DEFAULT_LOOKUP = "nearest"

#: Neighbours of the inverse-distance lookup: the 4 nearest samples of a 50 Hz line record are
#: the 2 on each side of the query's foot point, enough to interpolate along the path.
DEFAULT_K = 4

#: No feed-forward farther than this from the recorded path, m (DESIGN). 0.2 m is well beyond the
#: outbound tracking error (centimetres) and the return's, and about the jet's width at the route:
#: a record farther away than that describes another part of the flow.
DEFAULT_MAX_DISTANCE_M = 0.2

#: Exponent p of the inverse-distance weights 1/d^p. p = 2 (Shepard's classic choice): between
#: two samples on a line it interpolates monotonically, and nearer samples dominate sharply
#: enough that a sample off the path adds little.
DEFAULT_IDW_POWER = 2.0

#: Look-ahead of the map query, s: the vehicle's lag from a commanded thrust vector to the
#: horizontal force it produces, the 10 ms half period of the 50 Hz setpoint hold plus the
#: thrust-direction loop's time constant (0.1 s; control.DEFAULT_INNER_LOOP.horizontal_lag_s).
#: Querying this far ahead along the reference cancels the force the vehicle will meet when the
#: command has taken effect (docs/control.md "Look-ahead").
DEFAULT_LOOKAHEAD_S = DEFAULT_INNER_LOOP.horizontal_lag_s

#: Look-ahead of the vertical force component, s: the hold plus the motor lag (20 ms).
DEFAULT_VERTICAL_LOOKAHEAD_S = DEFAULT_INNER_LOOP.vertical_lag_s

_EXACT_HIT_M = 1e-12
_INITIAL_CAPACITY = 1024


def response_smoothing_sigma_m(speed_m_s: float, lag_s: float) -> float:
    """The record's smoothing along the path for a return at ``speed_m_s`` by a vehicle whose
    thrust-direction response lags by ``lag_s`` (first order), m: ``sqrt(ln 2) v tau``.

    The vehicle passes a wavelength ``lambda`` of the record in ``lambda / v`` seconds, and its
    response ``1 / (1 + tau s)`` passes that rate at half power where ``2 pi v / lambda = 1 /
    tau``. A Gaussian average over the arc length with this sigma has its half-power point at the
    same wavenumber (``exp(-k^2 sigma^2 / 2) = 1 / sqrt(2)`` at ``k = sqrt(ln 2) / sigma``): the
    record then carries no detail finer than the vehicle can follow on the return, where what
    is finer is mostly the estimate's noise and the turbulence of the moment it was recorded
    (docs/control.md "Smoothing the record to the vehicle's response")."""
    if not (math.isfinite(speed_m_s) and speed_m_s >= 0.0 and math.isfinite(lag_s) and lag_s >= 0.0):
        raise MapQueryError(f"response_smoothing_sigma_m(): speed_m_s and lag_s must be >= 0, got {speed_m_s}, {lag_s}")
    return math.sqrt(math.log(2.0)) * speed_m_s * lag_s


def kdtree(points: np.ndarray):
    """A ``scipy.spatial.cKDTree`` of ``points``. scipy.spatial is imported on the first call, not
    with this module: it is the largest part of the ground station's start-up (0.2-0.4 s), and a
    flight that starts the import early (:func:`prefetch_kdtree`) does it while it waits for the
    vehicle."""
    from scipy.spatial import cKDTree
    return cKDTree(points)


def prefetch_kdtree() -> threading.Thread:
    """Import scipy.spatial in a thread of its own (started, returned: join it before the 50 Hz
    loop, so that the loop never waits for an import)."""
    def load() -> None:
        import scipy.spatial  # noqa: F401 - imported for later use

    thread = threading.Thread(target=load, name="import scipy.spatial", daemon=True)
    thread.start()
    return thread


class MapQueryError(ValueError):
    """An invalid lookup option or query point."""


@dataclass(frozen=True)
class MapSample:
    """A lookup result.

    force_ned_n : recorded disturbance force, NED, N (interpolated for ``idw``).
    torque_frd_nm : recorded onboard disturbance-torque estimate, FRD, N m.
    distance_m : distance from the query point to the nearest recorded sample, m.
    index : index of that nearest sample.
    vel_ned_m_s : the vehicle's velocity when the sample was recorded, NED, m/s (weighted like
        the force for ``idw``; ``None`` when not known).
    """

    force_ned_n: np.ndarray
    torque_frd_nm: np.ndarray
    distance_m: float
    index: int
    vel_ned_m_s: np.ndarray | None = None


class DisturbanceMap:
    """Recorded disturbance samples with a spatial index.

    Parameters
    ----------
    meta : dict, optional
        JSON-serialisable description (mission, world, estimator settings, ...), kept with the
        samples and written into the file's ``meta`` entry.
    """

    def __init__(self, meta: dict | None = None):
        self.meta: dict = dict(meta or {})
        # per-sample arrays beyond MAP_ARRAYS, by file name: a map merged over trips carries its
        # trip count and spread (method.trips.TRIP_ARRAYS); map.npz writes and reads them
        self.extra: dict[str, np.ndarray] = {}
        # a learnt return (method.learning.ReturnLearning) the map file carries beside the record
        self.learning = None
        self._n = 0
        self._cap = _INITIAL_CAPACITY
        self._data = {name: np.empty((self._cap, w) if w else self._cap) for name, w in MAP_ARRAYS.items()}
        self._tree = None  # a scipy.spatial.cKDTree once built
        self._tree_size = -1

    # --- recording --------------------------------------------------------------------

    def append(self, t_s: float, pos_ned_m: Sequence[float], vel_ned_m_s: Sequence[float],
               force_ned_n: Sequence[float], torque_frd_nm: Sequence[float]) -> None:
        """Add one sample (time s, position NED m, velocity NED m/s, force NED N, torque FRD N m).

        Raises
        ------
        MapQueryError
            If a value is not finite or a vector has not 3 components (a NaN would make the
            spatial index useless).
        """
        if self._n == self._cap:
            self._grow()
        i = self._n
        t = float(t_s)
        if not math.isfinite(t):
            raise MapQueryError(f"DisturbanceMap.append(): t_s is not finite ({t_s})")
        self._data["t_s"][i] = t
        for name, value in (("pos_ned_m", pos_ned_m), ("vel_ned_m_s", vel_ned_m_s),
                            ("force_ned_n", force_ned_n), ("torque_frd_nm", torque_frd_nm)):
            if len(value) != 3:
                raise MapQueryError(f"DisturbanceMap.append(): {name} needs 3 components, got {len(value)}")
            row = self._data[name][i]
            row[0], row[1], row[2] = value[0], value[1], value[2]
            if not (math.isfinite(row[0]) and math.isfinite(row[1]) and math.isfinite(row[2])):
                raise MapQueryError(f"DisturbanceMap.append(): {name} is not finite ({list(value)})")
        self._n = i + 1

    def _grow(self) -> None:
        self._cap *= 2
        for name, w in MAP_ARRAYS.items():
            new = np.empty((self._cap, w) if w else self._cap)
            new[: self._n] = self._data[name][: self._n]
            self._data[name] = new

    def __len__(self) -> int:
        return self._n

    def _view(self, name: str) -> np.ndarray:
        v = self._data[name][: self._n]
        v = v.view()
        v.flags.writeable = False
        return v

    @property
    def t_s(self) -> np.ndarray:
        """Sample times, s, (n,) (read-only view)."""
        return self._view("t_s")

    @property
    def pos_ned_m(self) -> np.ndarray:
        """Positions, NED, m, (n, 3) (read-only view)."""
        return self._view("pos_ned_m")

    @property
    def vel_ned_m_s(self) -> np.ndarray:
        """Velocities, NED, m/s, (n, 3) (read-only view)."""
        return self._view("vel_ned_m_s")

    @property
    def force_ned_n(self) -> np.ndarray:
        """Disturbance-force estimates, NED, N, (n, 3) (read-only view)."""
        return self._view("force_ned_n")

    @property
    def torque_frd_nm(self) -> np.ndarray:
        """Disturbance-torque estimates, FRD, N m, (n, 3) (read-only view)."""
        return self._view("torque_frd_nm")

    def arrays(self) -> dict[str, np.ndarray]:
        """Copies of the arrays, keyed by their file names."""
        return {name: self._data[name][: self._n].copy() for name in MAP_ARRAYS}

    def copy(self) -> "DisturbanceMap":
        """An independent copy (e.g. to save from another thread while recording goes on)."""
        m = DisturbanceMap.from_arrays(meta=self.meta, **self.arrays())
        m.extra = {k: np.array(v, dtype=float) for k, v in self.extra.items()}
        m.learning = self.learning
        return m

    @classmethod
    def from_arrays(cls, t_s, pos_ned_m, vel_ned_m_s, force_ned_n, torque_frd_nm,
                    meta: dict | None = None) -> "DisturbanceMap":
        """A map from whole arrays (shapes as in the file); raises MapQueryError on bad shapes."""
        given = {"t_s": t_s, "pos_ned_m": pos_ned_m, "vel_ned_m_s": vel_ned_m_s,
                 "force_ned_n": force_ned_n, "torque_frd_nm": torque_frd_nm}
        problem = check_arrays({k: np.asarray(v, dtype=float) for k, v in given.items()})
        if problem:
            raise MapQueryError(f"DisturbanceMap.from_arrays(): {problem}")
        m = cls(meta)
        n = len(np.asarray(t_s))
        m._cap = max(n, _INITIAL_CAPACITY)
        for name, w in MAP_ARRAYS.items():
            buf = np.empty((m._cap, w) if w else m._cap)
            buf[:n] = np.asarray(given[name], dtype=float)
            m._data[name] = buf
        m._n = n
        return m

    # --- lookup -----------------------------------------------------------------------

    def build_index(self) -> None:
        """(Re)build the KD-tree now (otherwise the first query after an append does)."""
        self._tree = kdtree(self._data["pos_ned_m"][: self._n].copy()) if self._n else None
        self._tree_size = self._n

    def query(self, pos_ned_m: Sequence[float], lookup: str = DEFAULT_LOOKUP, k: int = DEFAULT_K,
              max_distance_m: float | None = DEFAULT_MAX_DISTANCE_M,
              power: float = DEFAULT_IDW_POWER) -> MapSample | None:
        """The recorded disturbance at ``pos_ned_m`` (NED, m).

        Parameters
        ----------
        lookup : 'nearest' | 'idw'
            ``nearest``: the sample nearest to the point. ``idw``: the ``k`` nearest samples
            within ``max_distance_m``, weighted ``1 / d^power``; a sample at the point itself
            (d < 1e-12 m) is returned as is.
        k : int
            Neighbours for ``idw`` (>= 1; fewer if the map is shorter).
        max_distance_m : float or None
            Nothing (``None`` returned) if the nearest sample is farther than this; for
            ``idw`` farther neighbours are left out. ``None``: no limit.
        power : float
            Exponent of the inverse-distance weights (> 0).

        Returns
        -------
        MapSample or None
            ``None`` for an empty map or when nothing lies within ``max_distance_m``.
        """
        if lookup not in LOOKUPS:
            raise MapQueryError(f"DisturbanceMap.query(): lookup must be one of {LOOKUPS}, got {lookup!r}")
        if self._n == 0:
            return None
        if self._tree is None or self._tree_size != self._n:
            self.build_index()
        x = np.asarray(pos_ned_m, dtype=float)
        if x.shape != (3,) or not np.isfinite(x).all():
            raise MapQueryError(f"DisturbanceMap.query(): pos_ned_m must be 3 finite numbers, got {pos_ned_m!r}")
        limit = math.inf if max_distance_m is None else float(max_distance_m)
        force, torque, vel = self._data["force_ned_n"], self._data["torque_frd_nm"], self._data["vel_ned_m_s"]
        if lookup == "nearest" or k == 1:
            d, i = self._tree.query(x)
            if d > limit:
                return None
            return MapSample(force[i].copy(), torque[i].copy(), float(d), int(i), vel[i].copy())
        if int(k) < 1:
            raise MapQueryError(f"DisturbanceMap.query(): k must be >= 1, got {k}")
        if not power > 0.0:
            raise MapQueryError(f"DisturbanceMap.query(): power must be > 0, got {power}")
        kk = min(int(k), self._n)
        d, i = self._tree.query(x, k=kk)
        d, i = np.atleast_1d(d), np.atleast_1d(i)
        if d[0] > limit:
            return None
        if d[0] < _EXACT_HIT_M:
            return MapSample(force[i[0]].copy(), torque[i[0]].copy(), float(d[0]), int(i[0]), vel[i[0]].copy())
        keep = d <= limit
        d, i = d[keep], i[keep]
        w = d ** -power
        w /= w.sum()
        return MapSample(w @ force[i], w @ torque[i], float(d[0]), int(i[0]), w @ vel[i])

    # --- improving a finished record ----------------------------------------------------

    def lag_compensated(self, lag_s: float) -> "DisturbanceMap":
        """A copy whose force and torque are moved back along the path by ``lag_s``.

        A causal low-pass delays the estimate by its time constant at low frequency: the force
        recorded at ``t`` is the one met at ``t - tau``. Each force/torque sample is given the
        position (and velocity) the vehicle had ``lag_s`` earlier, interpolated in time; the
        first samples, for which no earlier position exists, keep the first position. Use the
        force filter's time constant, ``1 / (2 pi force_cutoff_hz)``.
        """
        if not (math.isfinite(lag_s) and lag_s >= 0.0):
            raise MapQueryError(f"DisturbanceMap.lag_compensated(): lag_s must be >= 0, got {lag_s}")
        a = self.arrays()
        if self._n >= 2 and lag_s > 0.0:
            t = a["t_s"]
            order = np.argsort(t, kind="stable")
            ts = t[order]
            for name in ("pos_ned_m", "vel_ned_m_s"):
                src = a[name][order]
                shifted = np.column_stack([np.interp(ts - lag_s, ts, src[:, j]) for j in range(3)])
                a[name][order] = shifted
        meta = dict(self.meta, lag_compensated_s=float(lag_s))
        return DisturbanceMap.from_arrays(meta=meta, **a)

    def smoothed_along_path(self, sigma_m: float) -> "DisturbanceMap":
        """A copy whose force and torque are Gaussian-averaged over the distance flown.

        Weights ``exp(-(s_i - s_j)^2 / (2 sigma^2))`` over the arc length ``s`` of the recorded
        path (samples within 3 sigma), so the smoothing is symmetric (no lag) and independent
        of the outbound speed; positions are unchanged. It averages the turbulence out of the
        record while keeping features wider than a few sigma (the jet's edge, a few
        centimetres at the route, survives sigma of 1-2 cm).
        """
        if not (math.isfinite(sigma_m) and sigma_m >= 0.0):
            raise MapQueryError(f"DisturbanceMap.smoothed_along_path(): sigma_m must be >= 0, got {sigma_m}")
        a = self.arrays()
        if self._n >= 2 and sigma_m > 0.0:
            order = np.argsort(a["t_s"], kind="stable")
            p = a["pos_ned_m"][order]
            s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
            f, tq = a["force_ned_n"][order], a["torque_frd_nm"][order]
            # +1e-9 m: a sample exactly 3 sigma away is included on both sides despite rounding
            half = 3.0 * sigma_m + 1e-9
            lo = np.searchsorted(s, s - half, side="left")
            hi = np.searchsorted(s, s + half, side="right")
            fs, ts = np.empty_like(f), np.empty_like(tq)
            for j in range(len(s)):
                w = np.exp(-0.5 * ((s[lo[j]:hi[j]] - s[j]) / sigma_m) ** 2)
                w /= w.sum()
                fs[j] = w @ f[lo[j]:hi[j]]
                ts[j] = w @ tq[lo[j]:hi[j]]
            a["force_ned_n"][order] = fs
            a["torque_frd_nm"][order] = ts
        meta = dict(self.meta, smoothed_sigma_m=float(sigma_m))
        return DisturbanceMap.from_arrays(meta=meta, **a)


LAG_COMPENSATIONS = ("shift", "invert")
"""How the feed-forward meets the vehicle's response lag (MapFeedForward, mission key
``map.lag_compensation``)."""
INVERSION_STEP_FRACTION = 0.25
"""The ``"invert"`` derivative's step, as a fraction of the lag: lookups a quarter lag either
side of now (a centred difference, exact for a profile that is quadratic over half a lag)."""


class MapFeedForward:
    """Map lookup for the return leg, at the point where the vehicle will be.

    The query point is the vehicle's position plus the reference's displacement over the
    look-ahead, ``p + (p_ref(t + L) - p_ref(t))``: the vehicle's own offset from the path is
    kept, and the look-ahead follows the reference's speed profile (slows with it at the ends).
    The horizontal force components come from the query ``lookahead_s`` ahead, the vertical one
    from ``vertical_lookahead_s`` ahead (the vertical thrust responds faster: motors only).

    **The speed the record was taken at.** A recorded force is the disturbance the vehicle met
    at the outbound's speed; part of it is the vehicle's own rotor drag, ``-m mu v_air`` in the
    rotor plane (linear in the air speed: PX4's ``EKF2_MCOEF``, ArduPilot's ``EK3_DRAG_MCOEF``,
    ``mu`` in 1/s). At another velocity ``v`` the same place gives, to first order in the tilt,

        f(x, v) = f_rec(x) - m mu P_h (v - v_rec(x)),     P_h = diag(1, 1, 0)

    exactly for the linear drag, whatever the flow there (the air velocity changes by the
    vehicle's velocity change alone). With ``rotor_drag_1_s > 0`` the lookups return this
    corrected force: at the look-ahead point for the velocity the vehicle will have there,
    ``v + (v_ref(t + L) - v_ref(t))`` (again keeping its own offset from the reference), and at
    its own position for its current velocity. ``rotor_drag_1_s = 0`` is the paper's record as
    it was taken. docs/control.md "The speed the record was taken at".

    **Lag compensation.** The vehicle turns a commanded force into a real one through its
    thrust-direction response, about first order with the identified lag ``tau`` (= the
    look-ahead L). ``lag_compensation="shift"`` (the default) feeds forward the record one lag
    ahead, ``f(t + tau)``: right for a force that changes slowly against ``tau``, but a first-order
    lag also loses amplitude at higher rates (|G| = 1/sqrt(1 + (w tau)^2)), which a time shift does
    not restore. ``"invert"`` feeds forward the first-order inverse of the recorded profile along
    the path, ``f(t) + tau df/dt`` (the horizontal components; ``df/dt`` the central difference of
    lookups a quarter lag either side), which the lag turns back into ``f(t)`` at every rate.
    docs/control.md "Lag compensation".

    Parameters
    ----------
    dmap : DisturbanceMap
    lookup, k, max_distance_m, power : as :meth:`DisturbanceMap.query`.
    lookahead_s : float
        Horizontal look-ahead L, s (>= 0; 0 is the paper's lookup at the current position); with
        ``lag_compensation="invert"`` the lag ``tau`` that is inverted.
    vertical_lookahead_s : float or None
        Vertical look-ahead, s; ``None``: the same as ``lookahead_s``.
    rotor_drag_1_s : float
        Rotor momentum-drag coefficient ``mu``, 1/s (>= 0; 0: no speed correction).
    mass_kg : float
        Vehicle mass ``m``, kg (> 0; used with ``rotor_drag_1_s``).
    lag_compensation : str
        ``"shift"`` or ``"invert"`` (above).
    """

    def __init__(self, dmap: DisturbanceMap, lookup: str = DEFAULT_LOOKUP, k: int = DEFAULT_K,
                 max_distance_m: float | None = DEFAULT_MAX_DISTANCE_M, lookahead_s: float = DEFAULT_LOOKAHEAD_S,
                 vertical_lookahead_s: float | None = None, power: float = DEFAULT_IDW_POWER,
                 rotor_drag_1_s: float = 0.0, mass_kg: float = 1.0, lag_compensation: str = "shift"):
        if lookup not in LOOKUPS:
            raise MapQueryError(f"MapFeedForward(): lookup must be one of {LOOKUPS}, got {lookup!r}")
        if lag_compensation not in LAG_COMPENSATIONS:
            raise MapQueryError(f"MapFeedForward(): lag_compensation must be one of {LAG_COMPENSATIONS}, "
                                f"got {lag_compensation!r}")
        self.lag_compensation = lag_compensation
        for name, value in (("lookahead_s", lookahead_s), ("vertical_lookahead_s", vertical_lookahead_s),
                            ("rotor_drag_1_s", rotor_drag_1_s)):
            if value is not None and not (math.isfinite(value) and value >= 0.0):
                raise MapQueryError(f"MapFeedForward(): {name} must be >= 0, got {value}")
        if not (math.isfinite(mass_kg) and mass_kg > 0.0):
            raise MapQueryError(f"MapFeedForward(): mass_kg must be > 0, got {mass_kg}")
        self.dmap = dmap
        self.lookup = lookup
        self.k = int(k)
        self.max_distance_m = max_distance_m
        self.power = float(power)
        self.lookahead_s = float(lookahead_s)
        self.vertical_lookahead_s = self.lookahead_s if vertical_lookahead_s is None else float(vertical_lookahead_s)
        self.rotor_drag_1_s = float(rotor_drag_1_s)
        self.mass_kg = float(mass_kg)
        dmap.build_index()

    def query_point(self, t_s: float, pos_ned_m: Sequence[float], reference, lookahead_s: float) -> np.ndarray:
        """``pos + reference.predict_offset(t_s, lookahead_s)``, NED, m."""
        p = np.asarray(pos_ned_m, dtype=float)
        if lookahead_s == 0.0:
            return p
        return p + reference.predict_offset(t_s, lookahead_s)

    def at_velocity(self, sample: MapSample, vel_ned_m_s: Sequence[float] | None) -> MapSample:
        """``sample`` with its force moved from the recorded velocity to ``vel_ned_m_s`` (NED,
        m/s): ``f - m mu P_h (v - v_rec)``. Unchanged when ``rotor_drag_1_s`` is 0, the velocity
        is ``None`` or the record has no velocity."""
        if not self.rotor_drag_1_s or vel_ned_m_s is None or sample.vel_ned_m_s is None:
            return sample
        dv = np.asarray(vel_ned_m_s, dtype=float) - sample.vel_ned_m_s
        force = sample.force_ned_n.copy()
        force[:2] -= self.mass_kg * self.rotor_drag_1_s * dv[:2]
        return MapSample(force, sample.torque_frd_nm, sample.distance_m, sample.index, sample.vel_ned_m_s)

    def lookup_at(self, t_s: float, pos_ned_m: Sequence[float], reference,
                  vel_ned_m_s: Sequence[float] | None = None) -> MapSample | None:
        """The force/torque to feed forward at reference time ``t_s`` for a vehicle at
        ``pos_ned_m`` moving at ``vel_ned_m_s`` (``None``: no speed correction); ``None`` when the
        horizontal query finds nothing within range (the vertical query falling out of range
        alone leaves the vertical component at zero). With ``lag_compensation="invert"`` the
        first-order inverse of the profile (class docstring); where a lookup a quarter lag either
        side finds nothing, the shifted lookup."""
        tau = self.lookahead_s
        if self.lag_compensation == "invert" and tau > 0.0:
            h = INVERSION_STEP_FRACTION * tau
            s0 = self._lookup_ahead(t_s, pos_ned_m, reference, vel_ned_m_s, 0.0)
            sp = self._lookup_ahead(t_s, pos_ned_m, reference, vel_ned_m_s, h)
            sm = self._lookup_ahead(t_s, pos_ned_m, reference, vel_ned_m_s, -h)
            if s0 is not None and sp is not None and sm is not None:
                force = s0.force_ned_n.copy()
                force[:2] += tau * (sp.force_ned_n[:2] - sm.force_ned_n[:2]) / (2.0 * h)
                return MapSample(force, s0.torque_frd_nm, s0.distance_m, s0.index, s0.vel_ned_m_s)
        return self._lookup_ahead(t_s, pos_ned_m, reference, vel_ned_m_s, tau)

    def _lookup_ahead(self, t_s: float, pos_ned_m: Sequence[float], reference,
                      vel_ned_m_s: Sequence[float] | None, lookahead_s: float) -> MapSample | None:
        """The record ``lookahead_s`` ahead (may be negative: behind), moved to the velocity the
        vehicle will have there; the vertical component from ``vertical_lookahead_s`` ahead."""
        # the reference now and one look-ahead on, evaluated once: the query point's offset and
        # the velocity change the speed correction needs both come from them
        x_h = np.asarray(pos_ned_m, dtype=float)
        dv_ref = np.zeros(3)
        if lookahead_s:
            p_now, v_now, _ = reference.kinematics(t_s)
            p_ahead, v_ahead, _ = reference.kinematics(t_s + lookahead_s)
            x_h = x_h + (p_ahead - p_now)
            dv_ref = v_ahead - v_now
        s_h = self.dmap.query(x_h, self.lookup, self.k, self.max_distance_m, self.power)
        if s_h is None:
            return None
        if self.vertical_lookahead_s != lookahead_s:
            x_v = self.query_point(t_s, pos_ned_m, reference, self.vertical_lookahead_s)
            s_v = self.dmap.query(x_v, self.lookup, self.k, self.max_distance_m, self.power)
            force = s_h.force_ned_n.copy()
            force[2] = 0.0 if s_v is None else s_v.force_ned_n[2]
            s_h = MapSample(force, s_h.torque_frd_nm, s_h.distance_m, s_h.index, s_h.vel_ned_m_s)
        if vel_ned_m_s is None:
            return s_h
        return self.at_velocity(s_h, np.asarray(vel_ned_m_s, dtype=float) + dv_ref)

    def lookup_here(self, pos_ned_m: Sequence[float], vel_ned_m_s: Sequence[float] | None = None) -> MapSample | None:
        """The record at the vehicle's own position (no look-ahead), with the same lookup
        options, moved to the vehicle's velocity ``vel_ned_m_s`` (``None``: as recorded): what
        the live estimate is compared with in the return estimate's residual
        (``estimation.ReturnForceEstimator.update``'s ``recorded_here_ned_n``), since the live
        estimate describes the force where the vehicle is, at the speed it flies."""
        s = self.dmap.query(np.asarray(pos_ned_m, dtype=float), self.lookup, self.k, self.max_distance_m,
                            self.power)
        return None if s is None else self.at_velocity(s, vel_ned_m_s)


def check_arrays(data: dict[str, np.ndarray]) -> str | None:
    """The first problem with a set of map arrays (keyed by :data:`MAP_ARRAYS`' names, float),
    as words naming the array ('array pos_ned_m has shape (5, 2), expected (n, 3)'), or None."""
    n = None
    for name, w in MAP_ARRAYS.items():
        v = data[name]
        expected = "(n,)" if w == 0 else f"(n, {w})"
        if (w == 0 and v.ndim != 1) or (w and (v.ndim != 2 or v.shape[1] != w)):
            return f"array {name} has shape {v.shape}, expected {expected}"
        if n is None:
            n = v.shape[0]
        elif v.shape[0] != n:
            return f"array {name} has {v.shape[0]} samples, t_s has {n}: the arrays must have the same length"
        if not np.isfinite(v).all():
            return f"array {name} contains non-finite values"
    return None
