"""Learning the return across trips: what the feedback still had to do, fed forward the next time.

A vehicle that flies the same return again and again makes the same errors again where they come
from something that repeats: its own response at the speed changes, the part of the flow that the
record and its speed correction do not carry. Iterative learning control removes such errors from
trial to trial by feeding forward what the feedback did on the trials before, taken a lead ahead
in time and low-passed (Arimoto, Kawamura and Miyazaki 1984, "Bettering operation of robots by
learning", J. Robotic Systems 1(2); Bristow, Tharayil and Alleyne 2006, "A survey of iterative
learning control", IEEE Control Systems Magazine 26(3): the update ``u_{j+1} = Q (u_j + L e_j)``
converges monotonically where ``|Q (1 - L T)| < 1``).

Per return tick, a trip's *needed force* is the learnt force it flew with plus the position
loop's feedback force ``m (a_cmd - a_ref)`` taken :func:`learning_design`'s lead later, low-passed
without phase (:func:`smooth`, the Q filter): the force that, fed forward, would have left the
feedback nothing to do where the closed loop ``T`` is 1.

What a trip does not repeat (the vibrating accelerometer's noise through the estimate, the
turbulence of the moment) is in each trip's feedback too, and fed forward it adds that much
error. The trips flown without a learnt force therefore measure first how much repeats: their
needed force's mean and spread per sample (Welford's update, at most ``MAX_TRIPS`` trips, as the
record's merge does), and from them the repeating share per axis, ``w = R / (R + N / n)`` (the
Wiener weight of a mean of n noisy copies; :meth:`ReturnLearning.weights`). With fewer than
``MIN_TRIPS`` such trips nothing is fed. Then :func:`fold` learns the force the next trip feeds:
first ``gain w mean`` at ``LEARNING_GAIN``, after each later trip ``c + g w (needed - applied)``,
the classic update with what the feedback still did, where ``g = 1 / k`` with ``k`` the loop
gain that trip measured: how many times the fed force its feedback answered with
(:func:`loop_gain`, :func:`step_gain`). On windback's own vehicle in
lockstep the return's error repeats little from seed to seed (docs/results.md "Trips on the same
route") and the share measures 0.04-0.7; on ArduPilot's and PX4's firmware 0.92-0.99.

Times are s since the return's first reference sample; forces NED, N. Pure: no I/O, no clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["ReturnLearning", "ReturnLearner", "LEARNING_ARRAYS", "MAX_TRIPS", "MIN_TRIPS", "REFERENCE_TOLERANCE_M",
           "RAMP_S", "LEARNING_GAIN", "STEP_GAIN_RANGE", "RELEASE", "learning_design", "loop_gain", "step_gain", "needed_force", "smooth", "fold", "ramp_in"]

MAX_TRIPS = 10
"""The mean counts at most this many trips (as ``method.trips.MAX_TRIPS``): a slowly drifting
vehicle or flow is followed with a memory of ten trips."""

MIN_TRIPS = 2
"""Trips needed before anything is fed: the spread over trips, which sets the weight, needs two."""

REFERENCE_TOLERANCE_M = 0.01
"""A learnt return is used only where this return's reference passes within this distance of the
one it was learnt on, at the same times (m): a return flown at another speed, from another B or
with another profile is another trajectory, whose errors the learning does not know."""

LEARNING_ARRAYS = {"return_t_s": 0, "return_ref_ned_m": 3, "return_need_mean_ned_n": 3,
                   "return_need_m2_ned_n2": 3, "return_trips": 0, "return_correction_ned_n": 3, "return_steps": 0}
"""map.npz's arrays of a learnt return (name: width, 0 for a vector), all of one length."""


@dataclass(frozen=True)
class LearningDesign:
    """The lead and the Q filter, derived from the closed position loop (:func:`learning_design`)."""

    lead_s: float          # the feedback is taken this much later
    smoothing_s: float     # the Gaussian Q filter's standard deviation, s
    band_hz: float         # the closed loop's -3 dB bandwidth the lead was chosen over
    contraction: float     # max |1 - T e^{j w lead}| over that band: the error left per trip
    limit_hz: float        # the lowest frequency where the learning would not contract


def learning_design(kp_1_s2: float, kd_1_s: float, inner) -> LearningDesign:
    """The lead and the Q filter for the position loop ``L = (kd s + kp) / s^2 inner(s)``.

    With ``T = L / (1 + L)`` the error a trip leaves to the next is ``(1 - T e^{j w lead})`` of
    what repeats (learning gain 1). The lead minimises its largest value over the closed loop's
    -3 dB band (where the loop acts; errors above it pass the feedback unseen); the Q filter is a
    Gaussian down to 0.1 at ``limit_hz``, the lowest frequency where that factor reaches 1, so
    the learning contracts wherever it passes. The default gains on the design inner loop
    (``control.DEFAULT_INNER_LOOP``): horizontally lead 0.27 s, 0.29 left per trip up to 1.3 Hz,
    limit 3.2 Hz, smoothing 0.107 s; vertically 0.115 s, 0.29 up to 2.0 Hz, 5.4 Hz, 0.063 s."""
    w = 2.0 * math.pi * np.linspace(0.005, 20.0, 8000)
    s = 1j * w
    L = (kd_1_s * s + kp_1_s2) / (s * s) * inner(s)
    T = L / (1.0 + L)
    below = np.nonzero(np.abs(T) < 2.0 ** -0.5)[0]
    band = w[below[0]] if len(below) else w[-1]
    in_band = w <= band
    leads = np.arange(0.0, 0.6 + 1e-9, 0.005)
    worst = [float(np.max(np.abs(1.0 - T[in_band] * np.exp(1j * w[in_band] * d)))) for d in leads]
    i = int(np.argmin(worst))
    lead = float(leads[i])
    r = np.abs(1.0 - T * np.exp(1j * w * lead))
    over = np.nonzero(r >= 1.0)[0]
    limit = float(w[over[0]]) if len(over) else float(w[-1])
    smoothing = math.sqrt(2.0 * math.log(10.0)) / limit
    return LearningDesign(lead_s=lead, smoothing_s=smoothing, band_hz=float(band / (2.0 * math.pi)),
                          contraction=worst[i], limit_hz=limit / (2.0 * math.pi))


def smooth(values: np.ndarray, sigma_s: float, tick_s: float) -> np.ndarray:
    """A zero-phase Gaussian low-pass along the first axis (edges held), ``sigma_s`` s."""
    v = np.asarray(values, dtype=float)
    n = int(math.ceil(4.0 * sigma_s / tick_s))
    if n < 1 or len(v) < 2:
        return v.copy()
    k = np.exp(-0.5 * (np.arange(-n, n + 1) * tick_s / sigma_s) ** 2)
    k /= k.sum()
    pad = np.pad(v, ((n, n),) + ((0, 0),) * (v.ndim - 1), mode="edge")
    if v.ndim == 1:
        return np.convolve(pad, k, mode="valid")
    return np.stack([np.convolve(pad[:, i], k, mode="valid") for i in range(v.shape[1])], axis=1)


def needed_force(t_s, feedback_ned_n, applied_ned_n, designs, tick_s: float) -> np.ndarray:
    """This trip's needed force at ``t_s`` (module docstring): per axis, ``applied + feedback(t +
    lead)`` smoothed by the Q filter, with ``designs`` the axes' :class:`LearningDesign` (N, E, D).
    ``feedback_ned_n`` is ``(times, forces)`` and may run on beyond ``t_s`` (the ticks after the
    return, for the lead); beyond its end it is held at its last value."""
    t = np.asarray(t_s, dtype=float)
    fb_t, fb = feedback_ned_n
    fb_t = np.asarray(fb_t, dtype=float)
    fb = np.asarray(fb, dtype=float)
    applied = np.asarray(applied_ned_n, dtype=float)
    out = np.empty((len(t), 3))
    for i, d in enumerate(designs):
        later = np.interp(t + d.lead_s, fb_t, fb[:, i])
        out[:, i] = smooth(applied[:, i] + later, d.smoothing_s, tick_s)
    return out


@dataclass
class ReturnLearning:
    """A learnt return, per sample of the return's time: its reference position; the needed
    force's mean, Welford sum of squares and count over the trips flown *without* a learnt force
    (the measurement of how much repeats, :meth:`weights`); the learnt force the next trip feeds
    (``correction_ned_n``, before its ramps) and the learning steps taken there (``steps``)."""

    t_s: np.ndarray
    ref_ned_m: np.ndarray
    mean_ned_n: np.ndarray
    m2_ned_n2: np.ndarray
    trips: np.ndarray
    correction_ned_n: np.ndarray
    steps: np.ndarray
    loop_gain: np.ndarray | None = None   # per axis, as this trip measured it (not in the file)
    step_gain: np.ndarray | None = None   # per axis, the gain of the step just taken (not in the file)

    def __len__(self) -> int:
        return len(self.t_s)

    def arrays(self) -> dict[str, np.ndarray]:
        return {"return_t_s": self.t_s, "return_ref_ned_m": self.ref_ned_m, "return_need_mean_ned_n": self.mean_ned_n,
                "return_need_m2_ned_n2": self.m2_ned_n2, "return_trips": self.trips,
                "return_correction_ned_n": self.correction_ned_n, "return_steps": self.steps}

    @classmethod
    def from_arrays(cls, arrays: dict) -> "ReturnLearning":
        a = {k: np.asarray(arrays[k], dtype=float) for k in LEARNING_ARRAYS}
        return cls(a["return_t_s"], a["return_ref_ned_m"], a["return_need_mean_ned_n"], a["return_need_m2_ned_n2"],
                   a["return_trips"], a["return_correction_ned_n"], a["return_steps"])

    def mismatch_m(self, reference_at) -> float:
        """The largest distance, m, between this learning's reference and ``reference_at(t)``
        (the reference position at return time t) over its samples."""
        ref = np.array([reference_at(t) for t in self.t_s], dtype=float)
        return float(np.max(np.linalg.norm(ref - self.ref_ned_m, axis=1))) if len(ref) else math.inf

    def weights(self) -> np.ndarray:
        """The repeating share per axis, ``R / (R + N / n)``, over the samples measured on at
        least MIN_TRIPS trips without a learnt force (0 where none is)."""
        ok = self.trips >= MIN_TRIPS
        if not ok.any():
            return np.zeros(3)
        n = self.trips[ok][:, None]
        noise = self.m2_ned_n2[ok] / (n - 1.0)            # N per sample and axis
        of_mean = noise / n                                # the mean's own noise
        repeat = np.maximum(np.mean(self.mean_ned_n[ok] ** 2 - of_mean, axis=0), 0.0)
        mean_noise = np.mean(of_mean, axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            w = np.where(repeat + mean_noise > 0.0, repeat / (repeat + mean_noise), 0.0)
        return w

    def correction(self, tick_s: float) -> tuple[np.ndarray, np.ndarray]:
        """``(t_s, force)``: the force to add to the return's command, N, ramped in and out over
        ``RAMP_S`` at the return's ends and wherever no step was taken, so the command does not jump."""
        ok = self.steps > 0
        return self.t_s, self.correction_ned_n * ramp_in(ok, RAMP_S / tick_s)[:, None]


RAMP_S = 0.1
"""The learnt correction fades in and out over this long (s): five ticks, a tenth of the return's
speed-up at the shipped missions' 2 m/s^2 and 2 m/s."""

LEARNING_GAIN = 0.5
"""The first step's learning gain ``gamma`` (``c = gamma w mean``), and a later step's where the
loop gain could not be measured (:func:`step_gain`). With gain 1 the
learning contracts where ``T e^{jw lead}`` lies in the disc of centre 1 and radius 1; with 0.5 in
the disc of centre 2 and radius 2: a closed loop that answers a fed force with up to four times it
in phase. Measured on ArduPilot's firmware (docs/results.md "Trips on the same route"), its loop
answered the learnt force with 1.1-2.9 times it at 0.2-1.6 Hz, within 36 degrees: outside gain
1's disc, inside gain 0.5's (``|1 - T/2|`` 0.3-0.8)."""


def ramp_in(ok: np.ndarray, ramp_samples: float) -> np.ndarray:
    """Per sample, ``min(1, d / ramp_samples)`` with ``d`` the distance in samples to the nearest
    sample that is not ``ok`` (the samples before the first and after the last count as not ok)."""
    ok = np.asarray(ok, dtype=bool)
    m = len(ok)
    left = np.empty(m)
    right = np.empty(m)
    d = 0.0
    for i in range(m):
        d = d + 1.0 if ok[i] else 0.0
        left[i] = d
    d = 0.0
    for i in range(m - 1, -1, -1):
        d = d + 1.0 if ok[i] else 0.0
        right[i] = d
    return np.minimum(np.minimum(left, right) / max(ramp_samples, 1.0), 1.0)


def fold(prior: ReturnLearning | None, t_s, ref_ned_m, needed_ned_n, applied_ned_n=None, *,
         max_trips: int = MAX_TRIPS, gain: float = LEARNING_GAIN) -> ReturnLearning:
    """This trip's needed force learnt into ``prior`` (None: the first trip), on this trip's
    samples (the prior taken at the nearest of its samples in time; beyond its ends it starts
    again). ``applied_ned_n``: the learnt force this trip flew (None: none).

    - A trip flown without a learnt force is folded into the statistics (Welford, the prior
      counting for at most ``max_trips - 1`` trips, its variance kept).
    - Once the statistics span MIN_TRIPS trips, the first step is ``gain w mean`` (every trip
      in the mean flew none; ``w`` :meth:`ReturnLearning.weights`); after each later trip the
      classic update ``c + g w (needed - applied)`` per axis, ``g`` :func:`step_gain` of the
      loop gain this trip measured. A need that changes
      (a changed flow) is followed by the same update: what is left of a change after s steps
      is ``(1 - gain k)^s`` on a loop answering with k times the fed force."""
    t = np.asarray(t_s, dtype=float)
    x = np.asarray(needed_ned_n, dtype=float)
    m = len(t)
    applied = np.zeros((m, 3)) if applied_ned_n is None else np.asarray(applied_ned_n, dtype=float)
    flew_none = applied_ned_n is None or not np.any(applied)
    if prior is None or len(prior) == 0:
        mean, m2, n = np.zeros((m, 3)), np.zeros((m, 3)), np.zeros(m)
        corr, steps = np.zeros((m, 3)), np.zeros(m)
    else:
        j = np.abs(prior.t_s[None, :] - t[:, None]).argmin(axis=1)   # the nearest prior sample in time
        inside = (t >= prior.t_s[0] - 1e-9) & (t <= prior.t_s[-1] + 1e-9)
        mean, m2 = prior.mean_ned_n[j].copy(), prior.m2_ned_n2[j].copy()
        n = np.where(inside, prior.trips[j], 0.0)
        corr = np.where(inside[:, None], prior.correction_ned_n[j], 0.0)
        steps = np.where(inside, prior.steps[j], 0.0)
    mean = np.where(n[:, None] > 0, mean, 0.0)
    m2 = np.where(n[:, None] > 0, m2, 0.0)
    fresh = steps == 0          # no learnt force there yet: this trip measures how much repeats
    upd = np.ones(m, dtype=bool) if flew_none else fresh
    if upd.any():
        cap = float(max_trips - 1)
        over = upd & (n > cap)
        if over.any():
            m2[over] *= ((cap - 1.0) / np.maximum(n[over] - 1.0, 1.0))[:, None]
            n = np.where(over, cap, n)
        n1 = np.where(upd, n + 1.0, n)
        delta = np.where(upd[:, None], x - mean, 0.0)
        mean = mean + delta / np.maximum(n1, 1.0)[:, None]
        m2 = m2 + delta * (x - mean)
        n = n1
    out = ReturnLearning(t.copy(), np.asarray(ref_ned_m, dtype=float).copy(), mean, m2, n, corr, steps)
    w = out.weights()
    if np.any(w > 0.0):
        measured = n >= MIN_TRIPS
        first = measured & (steps == 0)
        later = steps > 0
        g = np.full(3, gain)
        keep = np.ones(3)
        if later.any() and not flew_none:
            out.loop_gain = loop_gain(x[later] - applied[later], mean[later], applied[later])
            g = step_gain(out.loop_gain, gain)
            # an axis whose feedback did not answer the fed force (k <= 0): the update there would
            # add up what the trips do not repeat without bound, so it lets go of it instead
            against = np.isfinite(out.loop_gain) & (out.loop_gain <= 0.0)
            g = np.where(against, 0.0, g)
            keep = np.where(against, RELEASE, 1.0)
        out.correction_ned_n = np.where(first[:, None], gain * w * mean,
                                        np.where(later[:, None], keep * corr + g * w * (x - applied), corr))
        out.steps = np.where(first | later, steps + 1.0, steps)
        out.step_gain = g
    return out


def loop_gain(feedback_ned_n, unlearnt_ned_n, applied_ned_n) -> np.ndarray:
    """Per axis, how many times the fed force the loop answered with: ``k`` of ``feedback -
    unlearnt = -k applied`` by least squares, where ``unlearnt`` is what the feedback did on the
    trips flown without a learnt force (the statistics' mean). NaN where nothing was fed."""
    du = np.asarray(feedback_ned_n, dtype=float) - np.asarray(unlearnt_ned_n, dtype=float)
    a = np.asarray(applied_ned_n, dtype=float)
    aa = np.sum(a * a, axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(aa > 0.0, -np.sum(du * a, axis=0) / aa, np.nan)


STEP_GAIN_RANGE = (0.25, 1.0)
"""The later steps' gain ``1 / k`` (k the loop gain this trip measured), kept within this range:
never above 1, since a k measured low would otherwise overshoot, and never below a quarter."""


RELEASE = 0.5
"""Where a trip's feedback did not answer the fed force (loop gain <= 0: the learning cannot tell
what that axis does with it), the learnt force there is multiplied by this and not stepped: let
go of geometrically, not added to. Measured on PX4's firmware, whose vertical axis answered the
learnt force with -1.05 to -0.11 times it while the learnt vertical force grew from 0.23 to 0.46
N rms over three trips."""


def step_gain(k: np.ndarray, default: float = LEARNING_GAIN) -> np.ndarray:
    """The gain of a later step per axis: ``1 / k`` (a loop answering with k times the fed force is
    then left ``|1 - k_true / k|`` of what repeats, none where k is right), within
    ``STEP_GAIN_RANGE``; ``default`` where k is not a positive number."""
    k = np.asarray(k, dtype=float)
    lo, hi = STEP_GAIN_RANGE
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(np.isfinite(k) & (k > 0.0), np.clip(1.0 / k, lo, hi), default)


class ReturnLearner:
    """One flight's part in the learning: the correction it flies on the return (from the
    earlier trips' learnt return, where it fits this return's reference) and the feedback it
    records, folded at the end into the learnt return this trip's map carries.

    ``prior``: the earlier trips' :class:`ReturnLearning` (None: none); ``designs``: the N, E, D
    axes' :class:`LearningDesign`; ``reference_at(t)``: this return's reference position at return
    time ``t`` (s since the return's first reference sample); ``duration_s``: the return's."""

    def __init__(self, prior: ReturnLearning | None, designs, reference_at, duration_s: float, tick_s: float):
        self.prior = prior
        self.designs = tuple(designs)
        self.reference_at = reference_at
        self.duration_s = float(duration_s)
        self.tick_s = float(tick_s)
        self.end_s = self.duration_s + max(d.lead_s for d in self.designs)   # the feedback needed up to here
        self._t: list[float] = []
        self._fb: list[tuple[float, float, float]] = []
        self._applied: list[tuple[float, float, float]] = []
        self._corr: tuple[np.ndarray, np.ndarray] | None = None
        self.result: ReturnLearning | None = None
        self.facts: dict = {"lead_s": [d.lead_s for d in self.designs],
                            "smoothing_s": [d.smoothing_s for d in self.designs],
                            "prior_trips": int(np.max(prior.trips)) if prior is not None and len(prior) else 0,
                            "used": False, "reason": None, "weights": None, "max_correction_n": 0.0,
                            "learnt": False, "not_learnt": None, "trips": None, "steps": None,
                            "gain": LEARNING_GAIN}
        if prior is None or len(prior) == 0:
            self.facts["reason"] = "no earlier trip learnt this return"
            return
        miss = prior.mismatch_m(reference_at)
        if not miss <= REFERENCE_TOLERANCE_M:
            self.facts["reason"] = (f"the earlier trips' return differs from this one (references up to {miss:.3f} m "
                                    f"apart, more than {REFERENCE_TOLERANCE_M} m)")
            self.prior = None
            return
        t, f = prior.correction(tick_s)
        w = prior.weights()
        self.facts["weights"] = [float(x) for x in w]
        if int(np.max(prior.trips)) < MIN_TRIPS:
            self.facts["reason"] = f"fewer than {MIN_TRIPS} earlier trips: how much repeats is not known yet"
            return
        if not np.any(w > 0.0):
            self.facts["reason"] = "nothing of the earlier trips' feedback repeats (weights 0)"
            return
        if not np.any(f):
            self.facts["reason"] = "nothing of the earlier trips' feedback repeats (weights 0)"
            return
        self._corr = (t, f)
        self.facts["used"] = True
        self.facts["max_correction_n"] = float(np.max(np.linalg.norm(f, axis=1)))

    @property
    def used(self) -> bool:
        return self._corr is not None

    def correction_at(self, t_s: float) -> np.ndarray | None:
        """The learnt force to add at return time ``t_s``, N NED (None: nothing learnt is fed)."""
        if self._corr is None:
            return None
        t, f = self._corr
        if t_s < t[0] or t_s > t[-1]:
            return np.zeros(3)
        return np.array([np.interp(t_s, t, f[:, i]) for i in range(3)])

    def wants(self, t_s: float) -> bool:
        """Whether the feedback at return time ``t_s`` is still needed (the return and one lead after)."""
        return self.result is None and t_s <= self.end_s + self.tick_s

    def add(self, t_s: float, feedback_ned_n, applied_ned_n) -> None:
        """The position loop's feedback force at return time ``t_s`` and the learnt force flown with it, N."""
        self._t.append(float(t_s))
        self._fb.append(tuple(float(x) for x in feedback_ned_n))
        self._applied.append(tuple(float(x) for x in applied_ned_n) if applied_ned_n is not None else (0.0, 0.0, 0.0))

    def finish(self) -> ReturnLearning | None:
        """This trip folded into the earlier trips' learnt return (None: the return was not flown
        to its end, nothing learnt)."""
        t = np.asarray(self._t)
        if len(t) < 2 or t[-1] < self.duration_s - self.tick_s:
            self.facts["not_learnt"] = "the return was not flown to its end"
            return None
        ret = t <= self.duration_s + 1e-9
        tr = t[ret]
        ref = np.array([self.reference_at(x) for x in tr], dtype=float)
        need = needed_force(tr, (t, np.asarray(self._fb)), np.asarray(self._applied)[ret], self.designs, self.tick_s)
        applied = np.asarray(self._applied)[ret] if self.used else None
        self.result = fold(self.prior, tr, ref, need, applied)
        self.facts["learnt"] = True
        self.facts["trips"] = int(np.max(self.result.trips))
        self.facts["steps"] = int(np.max(self.result.steps))
        lg, sg = self.result.loop_gain, self.result.step_gain
        self.facts["loop_gain"] = [float(x) if np.isfinite(x) else None for x in lg] if lg is not None else None
        self.facts["step_gain"] = [float(x) for x in sg] if sg is not None else None
        return self.result
