"""The vehicle's thrust-direction response lag, identified from the flight itself.

The look-ahead of the map and the lead of the acceleration feed-forward must match how long the
vehicle takes to point its thrust where it was told (docs/control.md "The vehicle's response
lag"), and that differs by autopilot and airframe. :class:`ResponseLagEstimator` collects, once
per control tick k, the horizontal part of the commanded thrust direction u[k] (the setpoint
sent after the state of tick k) and of the measured one y[k] (the attitude at tick k). Both go
through the same low-pass (:data:`FIT_CUTOFF_HZ`; a linear filter applied to input and output
leaves their relation unchanged and drops the command noise a vehicle does not follow), and the
discrete model of a first-order loop behind a dead time, held over each tick,

    y[k+1] = y[k] + a (u[k-d] - y[k]),      0 < a < 1,  d = 0 .. MAX_DEAD_TICKS,

is fitted by least squares for every d, keeping the d with the smallest residual. The lag is
the model's low-frequency group delay in continuous time::

    lag_s = dt (d + 1/2) + tau,      tau = -dt / ln(1 - a)

(the half tick is the zero-order hold of a 50 Hz setpoint). Because u[k] is stamped with the
vehicle time of the state it answers, the lag includes everything between that state and the
response: the telemetry's age, the uplink, the autopilot's attitude loop.

Checked against systems whose lag is known (tests/groundstation/test_response.py) and vehicles
whose lag is known by construction (docs/control.md): windback's SITL (0.11 s) gives 0.114 s,
the same SITL with a 40 ms motor (0.21 s) 0.216 s; PX4 SIH gives 0.15 s, ArduPilot Copter SITL
0.18 s.

Pure: no I/O, no clock. Directions are NED unit-vector components (dimensionless).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

def butter2_lowpass(cutoff_hz: float, dt_s: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Second-order Butterworth low-pass, digital, by the bilinear transform with the cut-off
    prewarped (the coefficients of ``scipy.signal.butter(2, 2 cutoff_hz dt_s)``): ``(b, a)`` with
    ``a[0] = 1``. Written out so that the ground station need not import ``scipy.signal``, 0.7 s
    of every start-up (and, imported at the first fit, a stall of the 50 Hz loop)."""
    wn = 2.0 * cutoff_hz * dt_s
    if not 0.0 < wn < 1.0:
        raise ValueError(f"butter2_lowpass(): the cut-off must lie below the Nyquist frequency, got {cutoff_hz} Hz "
                         f"at dt {dt_s} s")
    k = math.tan(math.pi * wn / 2.0)
    norm = 1.0 / (1.0 + math.sqrt(2.0) * k + k * k)
    b0 = k * k * norm
    return (b0, 2.0 * b0, b0), (1.0, 2.0 * (k * k - 1.0) * norm, (1.0 - math.sqrt(2.0) * k + k * k) * norm)


def biquad(b: Sequence[float], a: Sequence[float], x: np.ndarray) -> np.ndarray:
    """``x`` (samples along axis 0) through the biquad ``(b, a)`` from rest (as ``scipy.signal.lfilter``
    with zero initial conditions), direct form II transposed."""
    b0, b1, b2 = (float(c) for c in b)
    _, a1, a2 = (float(c) for c in a)
    x = np.asarray(x, dtype=float)
    columns = x.reshape(x.shape[0], -1).T.tolist()  # plain floats: a fit must not stall the loop
    out = []
    for col in columns:
        z1 = z2 = 0.0
        y = []
        for xi in col:
            yi = b0 * xi + z1
            z1 = b1 * xi - a1 * yi + z2
            z2 = b2 * xi - a2 * yi
            y.append(yi)
        out.append(y)
    return np.array(out).T.reshape(x.shape)


FIT_CUTOFF_HZ = 2.0
"""Cut-off of the second-order Butterworth low-pass applied to command and response, Hz."""
MAX_LAG_S = 0.6
"""A fitted lag above this is taken as a failed fit, s."""
MAX_DEAD_TICKS = 12
"""Longest dead time tried, ticks (0.24 s at 50 Hz: link delays included)."""
MIN_SAMPLES = 250
"""Ticks needed before a fit is trusted (5 s at 50 Hz)."""
MIN_EXCITATION = 1e-3
"""Smallest RMS of the filtered command (about 0.06 deg of tilt): below it the command is too
still to tell the lag from noise."""
ADOPT_MARGIN_S = 0.02
"""An identified lag replaces the design value only when it differs from it by more than this, s:
one control tick, the fit's resolution (tests/groundstation/test_response.py holds it to 12 ms on
known systems; on windback's own vehicle, designed at 0.11 s, it reads 0.114-0.118 s)."""
FEEDBACK_LEAD_MIN_TAU_TICKS = 2
"""The feedback lead's restored time constant is at least this many control ticks: a faster
first-order pole is not represented at 50 Hz (control.FeedbackLead's backward-Euler step)."""
MIN_FIT = 0.3
"""Smallest share of the filtered response's tick-to-tick change the model must explain (R^2)."""


@dataclass(frozen=True)
class LagFit:
    """One identification: the lag ``lag_s`` (s: the dead time, half a tick of setpoint hold
    included, plus the first-order time constant ``tau_s``), the share of the response's
    variance the delayed command explains ``r2``, and the ticks used."""

    lag_s: float
    r2: float
    samples: int
    tau_s: float    # the first-order part: lag_s = dead time + tau_s


class ResponseLagEstimator:
    """Collects (command, response) pairs tick by tick and fits the lag on request."""

    def __init__(self, tick_s: float):
        if not (math.isfinite(tick_s) and tick_s > 0.0):
            raise ValueError(f"ResponseLagEstimator(): tick_s must be > 0, got {tick_s}")
        self.tick_s = float(tick_s)
        self._cmd: list[tuple[float, float]] = []
        self._meas: list[tuple[float, float]] = []

    def __len__(self) -> int:
        return len(self._meas)

    def add(self, commanded_dir_ned: Sequence[float], measured_dir_ned: Sequence[float]) -> None:
        """One tick: the thrust direction measured at this tick and the one commanded at it
        (sent after the measurement). Only the north and east components are used."""
        self._meas.append((float(measured_dir_ned[0]), float(measured_dir_ned[1])))
        self._cmd.append((float(commanded_dir_ned[0]), float(commanded_dir_ned[1])))

    def residual(self, fit: LagFit, start: int, stop: int | None = None) -> ResponseResidual | None:
        """:func:`response_residual` over ticks ``start .. stop`` of those collected so far."""
        return response_residual(fit, np.asarray(self._cmd), np.asarray(self._meas), slice(start, stop), self.tick_s)

    def fit(self) -> LagFit | None:
        """The best delay, or None with too few ticks, too little excitation, or a fit that
        explains less than :data:`MIN_FIT` of the response."""
        n = len(self._meas)
        if n < MIN_SAMPLES:
            return None
        b, a = butter2_lowpass(FIT_CUTOFF_HZ, self.tick_s)
        u = np.asarray(self._cmd)
        y = np.asarray(self._meas)
        u = biquad(b, a, u - u.mean(axis=0))
        y = biquad(b, a, y - y.mean(axis=0))
        if float(np.sqrt(np.mean(u * u))) < MIN_EXCITATION:
            return None
        dt = self.tick_s
        dy = y[1:] - y[:-1]
        best: tuple[float, int, float] | None = None  # (residual, dead ticks, a)
        for d in range(0, min(MAX_DEAD_TICKS, n // 4) + 1):
            x = (u[:n - 1 - d] - y[d:n - 1]).ravel()  # u[k-d] - y[k] for k = d .. n-2
            z = dy[d:].ravel()
            xx = float(x @ x)
            if xx <= 0.0:
                continue
            a = float(x @ z) / xx
            if not 0.0 < a < 1.0:
                continue
            resid = float(np.mean((z - a * x) ** 2))
            if best is None or resid < best[0]:
                best = (resid, d, a)
        if best is None:
            return None
        resid, d, a = best
        r2 = 1.0 - resid / float(np.mean((dy - dy.mean(axis=0)) ** 2))
        if r2 < MIN_FIT:
            return None
        tau_s = -dt / math.log(1.0 - a)
        lag_s = dt * (d + 0.5) + tau_s
        if lag_s > MAX_LAG_S:
            return None
        return LagFit(float(lag_s), float(r2), n, float(tau_s))


@dataclass(frozen=True)
class ResponseResidual:
    """How far the measured thrust direction departed from what the fitted model makes of the
    commands, over a window of ticks, per horizontal axis (north, east): the share of the
    measured direction's variance the model explains ``r2`` and the rms of what it does not
    ``rms`` (dimensionless: a unit vector's component; times the thrust it is a force)."""

    ticks: int
    r2: tuple[float, float]
    rms: tuple[float, float]


def model_response(fit: LagFit, commands: np.ndarray, tick_s: float, start: np.ndarray | None = None) -> np.ndarray:
    """The fitted loop ``y[k+1] = y[k] + a (u[k-d] - y[k])`` run on ``commands`` (ticks along
    axis 0), from ``start`` (default the first command) with the commands before the first held
    at it: the response the model expects, on the fit's own ``d`` and ``a``."""
    u = np.asarray(commands, dtype=float)
    dead = max(0, int(round((fit.lag_s - fit.tau_s) / tick_s - 0.5)))
    a = 1.0 - math.exp(-tick_s / fit.tau_s)
    y0 = (u[0] if start is None else np.asarray(start, dtype=float)).reshape(-1).tolist()
    out = []
    for col, yk in zip(u.reshape(len(u), -1).T.tolist(), y0):  # plain floats: run at the landing's first tick
        y = [yk]
        for k in range(len(col) - 1):
            yk = yk + a * (col[max(k - dead, 0)] - yk)
            y.append(yk)
        out.append(y)
    return np.ascontiguousarray(np.array(out).T).reshape(u.shape)  # laid out as the commands: sums agree


def response_residual(fit: LagFit, commands: np.ndarray, measured: np.ndarray, window: slice,
                      tick_s: float) -> ResponseResidual | None:
    """The measured response against the model's over ``window`` (the model run from the first
    tick, so the window starts in its own state); each series' mean over the window is removed
    (an attitude offset is not a departure). None for a window of fewer than 10 ticks."""
    u = np.asarray(commands, dtype=float)
    y = np.asarray(measured, dtype=float)
    model = model_response(fit, u, tick_s, y[0])[window]
    y = y[window]
    if len(y) < 10:
        return None
    e = (y - y.mean(axis=0)) - (model - model.mean(axis=0))
    var = np.mean((y - y.mean(axis=0)) ** 2, axis=0)
    rms = np.sqrt(np.mean(e * e, axis=0))
    r2 = [float(1.0 - rms[i] ** 2 / var[i]) if var[i] > 0.0 else float("nan") for i in range(2)]
    return ResponseResidual(len(y), (r2[0], r2[1]), (float(rms[0]), float(rms[1])))


def horizontal_thrust_dir(q_wxyz: Sequence[float]) -> tuple[float, float]:
    """North and east components of the thrust direction (body -z in NED) of attitude ``q``."""
    w, x, y, z = (float(c) for c in q_wxyz)
    # third column of R_ned_frd, negated: thrust acts along body -z
    return (-2.0 * (x * z + w * y), -2.0 * (y * z - w * x))





class LeadSchedule:
    """The horizontal acceleration lead and map look-ahead a flight uses, s.

    Each is the mission's value when it gives one; otherwise the vehicle's response lag as last
    identified (:meth:`refit`, called by the flight when the return begins) where it differs
    from ``default_s`` by more than the fit's resolution, else ``default_s`` (the lag of
    windback's own vehicle, control.DEFAULT_ACC_LEAD_S)."""

    def __init__(self, tick_s: float, default_s: float, acc_lead_s: float | None = None,
                 lookahead_s: float | None = None, feedback_lead: bool = False):
        self.estimator = ResponseLagEstimator(tick_s)
        self.tick_s = float(tick_s)
        self.default_s = float(default_s)
        self.mission_acc_lead_s = acc_lead_s
        self.mission_lookahead_s = lookahead_s
        self.feedback_lead_enabled = bool(feedback_lead)
        self.fit: LagFit | None = None

    def add(self, commanded_q_wxyz: Sequence[float], measured_q_wxyz: Sequence[float]) -> None:
        """One tick's commanded and measured attitude."""
        self.estimator.add(horizontal_thrust_dir(commanded_q_wxyz), horizontal_thrust_dir(measured_q_wxyz))

    def refit(self) -> LagFit | None:
        """Identify the lag from every tick so far; a failed fit keeps the previous one."""
        fit = self.estimator.fit()
        if fit is not None:
            self.fit = fit
        return self.fit

    @property
    def adopted(self) -> bool:
        """Whether the identified lag replaces the default: it must differ from it by more than
        the fit's resolution (:data:`ADOPT_MARGIN_S`)."""
        return self.fit is not None and abs(self.fit.lag_s - self.default_s) > ADOPT_MARGIN_S

    @property
    def lag_s(self) -> float:
        """The identified lag where adopted, else the default."""
        return self.fit.lag_s if self.adopted else self.default_s

    @property
    def source(self) -> str:
        if self.fit is None:
            return "default (not identified)"
        fit = f"identified {self.fit.lag_s:.3f} s in flight (R^2 {self.fit.r2:.2f}, {self.fit.samples} ticks)"
        return fit if self.adopted else f"default: {fit}, within {ADOPT_MARGIN_S:g} s of it"

    @property
    def acc_lead_s(self) -> float:
        return self.mission_acc_lead_s if self.mission_acc_lead_s is not None else self.lag_s

    @property
    def lookahead_s(self) -> float:
        return self.mission_lookahead_s if self.mission_lookahead_s is not None else self.lag_s

    @property
    def feedback_lead(self) -> tuple[float, float] | None:
        """``(tau, tau0)`` of the position loop's lead (control.FeedbackLead), or None: where the
        identified lag is adopted, the lead cancels the fit's first-order time constant ``tau``
        and puts back the one that gives the design's lag after the fit's dead time, ``tau0 =
        default_s - dead`` (at least FEEDBACK_LEAD_MIN_TAU_TICKS ticks); none where that is no
        faster than ``tau``, or the mission turned the lead off."""
        if not (self.feedback_lead_enabled and self.adopted):
            return None
        dead = self.fit.lag_s - self.fit.tau_s
        tau0 = max(self.default_s - dead, FEEDBACK_LEAD_MIN_TAU_TICKS * self.tick_s)
        return (self.fit.tau_s, tau0) if self.fit.tau_s > tau0 else None

    @property
    def feedback_lead_source(self) -> str:
        lead = self.feedback_lead
        if lead is not None:
            return (f"identified first-order part {lead[0]:.3f} s of the {self.fit.lag_s:.3f} s lag, led to "
                    f"{lead[1]:.3f} s")
        if not self.feedback_lead_enabled:
            return "none: off in the mission"
        if self.fit is None:
            return "none: lag not identified"
        return "none: the design lag" if not self.adopted else "none: the first-order part is no slower than the design's"

    def lag_compensation(self, mode: str) -> str:
        """The map's lag compensation for mission ``map.lag_compensation`` ``mode``: "auto" is
        "invert" where the identified lag is adopted and the mission left the look-ahead to it
        (the record's first-order response inverted), else "shift" (docs/control.md "Lag
        compensation: shift or invert"); "shift" and "invert" are themselves."""
        if mode != "auto":
            return mode
        return "invert" if self.adopted and self.mission_lookahead_s is None else "shift"

    def as_dict(self) -> dict:
        """For report.json: the identified lag and what each lead came from."""
        lead = self.feedback_lead
        return {"identified_lag_s": None if self.fit is None else float(self.fit.lag_s),
                "identified_tau_s": None if self.fit is None else float(self.fit.tau_s),
                "fit_r2": None if self.fit is None else float(self.fit.r2),
                "fit_ticks": None if self.fit is None else int(self.fit.samples),
                "feedback_lead_tau_s": None if lead is None else [float(lead[0]), float(lead[1])],
                "feedback_lead_source": self.feedback_lead_source,
                "acc_lead_s": float(self.acc_lead_s),
                "acc_lead_source": "mission" if self.mission_acc_lead_s is not None else self.source,
                "lookahead_s": float(self.lookahead_s),
                "lookahead_source": "mission" if self.mission_lookahead_s is not None else self.source}



ECHO_WINDOW = 25
"""Echoes the uplink delay is the median of (half a second of ATTITUDE_TARGET at 50 Hz)."""


class UplinkDelay:
    """How many control ticks later than on a direct link the vehicle applies a setpoint.

    The vehicle reports the setpoint it is applying (ATTITUDE_TARGET: its thrust and the
    vehicle time). :meth:`sent` records each setpoint's normalized thrust (as the wire carries
    it, float32) under the vehicle time of the state it answered; :meth:`echo` matches a report
    to the newest setpoint with the same thrust and measures the vehicle time between that
    state and the report. On a direct link that is one tick (the setpoint answering the state
    of tick k is applied until tick k+1, whose report carries it); what is more is the uplink's
    delay and the telemetry's age. :attr:`extra_ticks` is the median over the last
    :data:`ECHO_WINDOW` matches, in whole ticks beyond that one: the eq. (7) force estimate
    delays its model of the commanded thrust by as much (a thrust applied 40 ms later than the
    model assumes reads as a vertical force of the size of the thrust's change)."""

    def __init__(self, tick_ms: int, keep: int = 50):
        self.tick_ms = int(tick_ms)
        self._sent: list[tuple[int, float]] = []
        self._keep = keep
        self._delays: list[int] = []

    def sent(self, time_ms: int, thrust_norm: float) -> None:
        self._sent.append((int(time_ms), float(np.float32(thrust_norm))))
        if len(self._sent) > self._keep:
            del self._sent[0]

    def echo(self, time_ms: int, thrust_norm: float) -> None:
        x = float(np.float32(thrust_norm))
        for t_sent, thrust in reversed(self._sent):
            if thrust == x:
                if time_ms >= t_sent:
                    self._delays.append(int(time_ms) - t_sent)
                    if len(self._delays) > ECHO_WINDOW:
                        del self._delays[0]
                return

    @property
    def extra_ticks(self) -> int:
        if not self._delays:
            return 0
        median = float(np.median(self._delays))
        return max(0, int(round((median - self.tick_ms) / self.tick_ms)))

    @property
    def delay_ms(self) -> float | None:
        """Median setpoint-to-report delay, vehicle ms (None before a match)."""
        return float(np.median(self._delays)) if self._delays else None



class VehicleTiming:
    """What a flight learns of the vehicle's timing: its response lag (the leads it sets) and
    the uplink's delay (the thrust model's), with the values in use when the return began."""

    def __init__(self, tick_s: float, default_lag_s: float, acc_lead_s: float | None = None,
                 lookahead_s: float | None = None, feedback_lead: bool = False):
        self.leads = LeadSchedule(tick_s, default_lag_s, acc_lead_s, lookahead_s, feedback_lead)
        self.uplink = UplinkDelay(int(round(tick_s * 1000.0)))
        self._uplink_at_return: tuple[float | None, int] = (None, 0)
        self._return_ticks: list[int | None] = [None, None]  # the estimator's samples: first of the return, first after it
        self._return_residual: ResponseResidual | None = None  # measured when the return ended

    def start_outbound(self) -> bool:
        """Fit the lag on the take-off for the outbound; True when the identified lag is adopted."""
        return self.leads.refit() is not None and self.leads.adopted

    def start_return(self) -> bool:
        """Refit the lag for the return; True when the identified lag is adopted."""
        self._uplink_at_return = (self.uplink.delay_ms, self.uplink.extra_ticks)
        self._return_ticks[0] = len(self.leads.estimator)
        return self.leads.refit() is not None and self.leads.adopted

    def end_return(self) -> None:
        """The return's last tick has been added: its departure is measured, once."""
        if self._return_ticks[0] is not None and self._return_ticks[1] is None:
            self._return_ticks[1] = len(self.leads.estimator)
            self._return_residual = self._residual()

    def return_residual(self) -> ResponseResidual | None:
        """How far the vehicle's thrust direction departed on the return (until now, if it has
        not ended) from what the lag fitted for it makes of the commands; None before the
        return or without a fit."""
        return self._return_residual if self._return_ticks[1] is not None else self._residual()

    def _residual(self) -> ResponseResidual | None:
        start, stop = self._return_ticks
        if start is None or self.leads.fit is None:
            return None
        return self.leads.estimator.residual(self.leads.fit, start, stop)

    def as_dict(self, weight_n: float | None = None) -> dict:
        """For report.json's ``response_lag``; ``weight_n`` (the vehicle's weight, N) turns the
        return's departure from the model into a force, as the hover thrust would produce it."""
        res = self.return_residual()
        ret = None if res is None else {
            "ticks": res.ticks, "r2_ne": list(res.r2), "residual_ne": list(res.rms),
            "residual_force_ne_n": None if weight_n is None else [weight_n * x for x in res.rms]}
        return dict(self.leads.as_dict(), setpoint_echo_delay_ms=self._uplink_at_return[0],
                    thrust_model_delay_ticks=self._uplink_at_return[1], return_response=ret)


__all__ = ["ResponseLagEstimator", "LagFit", "ResponseResidual", "model_response", "response_residual", "LeadSchedule", "UplinkDelay", "VehicleTiming", "horizontal_thrust_dir",
           "FIT_CUTOFF_HZ", "MAX_LAG_S", "MIN_SAMPLES"]
