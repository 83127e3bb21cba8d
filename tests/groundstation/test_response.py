"""Response-lag identification against systems whose lag is known in closed form."""

from __future__ import annotations

import math

import numpy as np
import pytest

from groundstation.method.response import (LagFit, LeadSchedule, ResponseLagEstimator, VehicleTiming, horizontal_thrust_dir,
                                          model_response, response_residual)

TICK_S = 0.02


def simulate(tau_s: float, dead_s: float, seconds: float = 20.0, seed: int = 1, noise: float = 0.0):
    """A thrust direction following its command through a dead time and a first-order lag, the
    command held over each 20 ms tick (what a vehicle does with a 50 Hz setpoint), integrated
    exactly on a 1 ms grid. The command is a random walk through a 1 Hz low-pass, like a
    position loop's output. Returns the estimator fed tick by tick."""
    rng = np.random.default_rng(seed)
    n = int(seconds / TICK_S)
    u = np.zeros((n, 2))
    state = np.zeros(2)
    alpha = 1.0 - math.exp(-2.0 * math.pi * 1.0 * TICK_S)
    for k in range(1, n):
        state += alpha * (rng.normal(0.0, 0.05, 2) - state)
        u[k] = state
    fine = 1e-3
    steps = int(round(TICK_S / fine))
    dead_steps = int(round(dead_s / fine))
    decay = math.exp(-fine / tau_s)
    y = np.zeros(2)
    u_fine = np.repeat(u, steps, axis=0)
    est = ResponseLagEstimator(TICK_S)
    for k in range(n):
        measured = y + rng.normal(0.0, noise, 2)
        est.add(u[k], measured)
        for i in range(k * steps, (k + 1) * steps):
            j = i - dead_steps
            target = u_fine[j] if j >= 0 else np.zeros(2)
            y = target + (y - target) * decay
    return est


@pytest.mark.parametrize("tau_s,dead_s", [(0.1, 0.0), (0.2, 0.0), (0.1, 0.04), (0.15, 0.02)])
def test_the_lag_of_a_first_order_loop_behind_a_dead_time(tau_s, dead_s):
    # the group delay of exp(-s d) / (tau s + 1) behind a zero-order hold: d + tau + dt/2
    fit = simulate(tau_s, dead_s).fit()
    assert fit is not None and fit.r2 > 0.9
    assert fit.lag_s == pytest.approx(dead_s + tau_s + TICK_S / 2, abs=0.012)


def test_attitude_noise_of_an_estimator_does_not_move_the_lag():
    # 0.1 deg rms of attitude noise (an autopilot's attitude estimate; the fit's prefilter and
    # its least squares take it) on a 2.9 deg rms command
    fit = simulate(0.1, 0.02, noise=math.radians(0.1)).fit()
    assert fit is not None
    assert fit.lag_s == pytest.approx(0.13, abs=0.015)


def test_too_few_ticks_or_a_still_command_give_no_fit():
    assert simulate(0.1, 0.0, seconds=2.0).fit() is None
    est = ResponseLagEstimator(TICK_S)
    for _ in range(1000):
        est.add((0.0, 0.0), (0.0, 0.0))
    assert est.fit() is None


def test_thrust_direction_of_a_tilt():
    # level: thrust straight up, no horizontal part; 10 deg pitch up (nose up) tilts it south
    assert horizontal_thrust_dir((1.0, 0.0, 0.0, 0.0)) == pytest.approx((0.0, 0.0))
    a = math.radians(10.0)
    n, e = horizontal_thrust_dir((math.cos(a / 2), 0.0, math.sin(a / 2), 0.0))
    assert n == pytest.approx(-math.sin(a)) and e == pytest.approx(0.0, abs=1e-12)
    # 10 deg roll right tilts it east
    n, e = horizontal_thrust_dir((math.cos(a / 2), math.sin(a / 2), 0.0, 0.0))
    assert e == pytest.approx(math.sin(a)) and n == pytest.approx(0.0, abs=1e-12)


def test_the_mission_overrides_and_the_default_holds_until_identified():
    leads = LeadSchedule(TICK_S, default_s=0.11)
    assert leads.acc_lead_s == leads.lookahead_s == 0.11 and leads.fit is None
    fixed = LeadSchedule(TICK_S, default_s=0.11, acc_lead_s=0.3, lookahead_s=0.0)
    src = simulate(0.2, 0.0)
    fixed.estimator, leads.estimator = src, src
    assert leads.refit() is not None and leads.acc_lead_s == pytest.approx(0.21, abs=0.012)
    fixed.refit()
    assert (fixed.acc_lead_s, fixed.lookahead_s) == (0.3, 0.0)
    assert fixed.as_dict()["acc_lead_source"] == "mission" and "identified" in leads.as_dict()["lookahead_source"]


def test_a_lag_within_one_tick_of_the_design_keeps_the_design():
    near = LeadSchedule(TICK_S, default_s=0.12)
    near.estimator = simulate(0.1, 0.0)  # 0.11 s
    near.refit()
    assert near.fit is not None and not near.adopted and near.lag_s == 0.12
    assert "within 0.02 s" in near.as_dict()["acc_lead_source"]


def test_the_uplink_delay_is_counted_in_ticks_beyond_the_direct_links_one():
    from groundstation.method.response import UplinkDelay

    direct, radio = UplinkDelay(20), UplinkDelay(20)
    for k in range(60):
        thrust = 0.3 + 0.001 * k  # every setpoint's thrust differs a little, as in flight
        direct.sent(20 * k, thrust)
        radio.sent(20 * k, thrust)
        direct.echo(20 * k + 20, thrust)  # applied until the next tick, reported with it
        radio.echo(20 * k + 60, thrust)  # 40 ms more: uplink and telemetry age
    assert (direct.extra_ticks, direct.delay_ms) == (0, 20.0)
    assert (radio.extra_ticks, radio.delay_ms) == (2, 60.0)
    assert UplinkDelay(20).extra_ticks == 0  # no echo (a vehicle without ATTITUDE_TARGET): no delay


def test_an_echo_of_no_setpoint_sent_is_ignored():
    from groundstation.method.response import UplinkDelay

    u = UplinkDelay(20)
    u.sent(0, 0.5)
    u.echo(40, 0.25)  # the vehicle's own setpoint (e.g. its failsafe), not ours
    assert u.delay_ms is None


def test_the_written_out_butterworth_is_scipys():
    from scipy.signal import butter, lfilter

    from groundstation.method.response import biquad, butter2_lowpass

    for cutoff_hz, dt in ((2.0, 0.02), (0.5, 0.02), (10.0, 0.002), (24.0, 0.02)):
        b, a = butter2_lowpass(cutoff_hz, dt)
        bs, as_ = butter(2, 2.0 * cutoff_hz * dt)
        assert b == pytest.approx(tuple(bs), rel=1e-12, abs=1e-15) and a == pytest.approx(tuple(as_), rel=1e-12)
        x = np.random.default_rng(3).normal(size=(500, 2))
        assert biquad(b, a, x) == pytest.approx(lfilter(bs, as_, x, axis=0), rel=1e-9, abs=1e-12)
    with pytest.raises(ValueError, match="Nyquist"):
        butter2_lowpass(25.0, 0.02)


@pytest.mark.parametrize("tau_s,dead_s", [(0.2, 0.0), (0.1, 0.04), (0.3, 0.02)])
def test_the_fit_splits_the_lag_into_dead_time_and_first_order_part(tau_s, dead_s):
    # lag = dead time + half a tick of hold + tau: the first-order part on its own
    fit = simulate(tau_s, dead_s).fit()
    assert fit.tau_s == pytest.approx(tau_s, abs=0.015)
    assert fit.lag_s - fit.tau_s == pytest.approx(dead_s + TICK_S / 2, abs=0.015)


def test_the_feedback_lead_restores_the_design_lag_after_the_vehicles_dead_time():
    leads = LeadSchedule(TICK_S, default_s=0.11, feedback_lead=True)
    assert leads.feedback_lead is None and "not identified" in leads.feedback_lead_source
    leads.estimator = simulate(0.2, 0.04)          # lag 0.25 s: 0.05 s dead, 0.2 s first order
    leads.refit()
    tau, tau0 = leads.feedback_lead
    assert tau == pytest.approx(0.2, abs=0.015)
    assert tau0 == pytest.approx(0.11 - 0.05, abs=0.015)   # the design's 0.11 s after 0.05 s dead
    assert leads.as_dict()["feedback_lead_tau_s"] == [tau, tau0]
    off = LeadSchedule(TICK_S, default_s=0.11, feedback_lead=False)
    off.estimator = leads.estimator
    off.refit()
    assert off.adopted and off.feedback_lead is None and "off in the mission" in off.feedback_lead_source
    # a long dead time (a slow link) leaves little to restore: tau0 is held at two ticks
    slow_link = LeadSchedule(TICK_S, default_s=0.11, feedback_lead=True)
    slow_link.estimator = simulate(0.1, 0.14)
    slow_link.refit()
    assert slow_link.feedback_lead == pytest.approx((0.1, 2 * TICK_S), abs=0.015)


def test_no_feedback_lead_for_the_design_vehicle_or_a_fast_one():
    design = LeadSchedule(TICK_S, default_s=0.11, feedback_lead=True)
    design.estimator = simulate(0.05, 0.05)        # lag 0.11 s: the design's
    design.refit()
    assert not design.adopted and design.feedback_lead is None
    fast = LeadSchedule(TICK_S, default_s=0.11, feedback_lead=True)
    fast.estimator = simulate(0.02, 0.16)          # slower overall (0.19 s), but all dead time
    fast.refit()
    assert fast.adopted and fast.feedback_lead is None
    assert "no slower than the design" in fast.feedback_lead_source


def test_auto_lag_compensation_inverts_only_an_adopted_lag_the_mission_left_to_the_flight():
    leads = LeadSchedule(TICK_S, default_s=0.11)
    assert leads.lag_compensation("auto") == "shift"            # nothing identified yet
    leads.estimator = simulate(0.2, 0.04)
    leads.refit()
    assert leads.adopted and leads.lag_compensation("auto") == "invert"
    assert leads.lag_compensation("shift") == "shift" and leads.lag_compensation("invert") == "invert"
    fixed = LeadSchedule(TICK_S, default_s=0.11, lookahead_s=0.2)  # the mission set the look-ahead
    fixed.estimator = leads.estimator
    fixed.refit()
    assert fixed.adopted and fixed.lag_compensation("auto") == "shift"
    design = LeadSchedule(TICK_S, default_s=0.11)
    design.estimator = simulate(0.05, 0.05)
    design.refit()
    assert not design.adopted and design.lag_compensation("auto") == "shift"


def test_the_model_reproduces_the_discrete_loop_it_was_fitted_as():
    # y[k+1] = y[k] + a (u[k-d] - y[k]) with d = 3 ticks, tau = 0.12 s: the model run on the
    # same commands gives the same response, so nothing departs from it
    tau, dead = 0.12, 3
    fit = LagFit(lag_s=TICK_S * (dead + 0.5) + tau, r2=1.0, samples=500, tau_s=tau)
    a = 1.0 - math.exp(-TICK_S / tau)
    rng = np.random.default_rng(3)
    u = np.cumsum(rng.normal(0.0, 0.01, (500, 2)), axis=0)
    y = np.zeros_like(u)
    y[0] = u[0]
    for k in range(499):
        y[k + 1] = y[k] + a * (u[max(k - dead, 0)] - y[k])
    np.testing.assert_allclose(model_response(fit, u, TICK_S, y[0]), y, atol=1e-15)
    res = response_residual(fit, u, y, slice(200, 400), TICK_S)
    assert res.ticks == 200 and res.rms == (0.0, 0.0) and res.r2 == (1.0, 1.0)


def test_a_departure_the_commands_do_not_explain_is_measured_per_axis():
    # a vehicle that follows the first-order loop exactly, plus a 1.25 Hz swing of 0.01 on the
    # north axis only over the window (what a disturbance the command did not ask for does):
    # the window's residual is that swing's rms, 0.01 / sqrt(2), and east stays exact
    est = simulate(0.15, 0.04)
    fit = est.fit()
    u, y = np.asarray(est._cmd), np.asarray(est._meas)
    clean = model_response(fit, u, TICK_S, y[0])
    swing = np.zeros_like(y)
    t = np.arange(len(y)) * TICK_S
    swing[600:800, 0] = 0.01 * np.sin(2.0 * np.pi * 1.25 * t[600:800])  # 200 ticks: five periods
    res = response_residual(fit, u, clean + swing, slice(600, 800), TICK_S)
    assert res.rms[0] == pytest.approx(0.01 / math.sqrt(2.0), rel=1e-6)
    assert res.rms[1] == pytest.approx(0.0, abs=1e-15)
    var_n = float(np.var(clean[600:800, 0] + swing[600:800, 0]))
    assert res.r2[0] == pytest.approx(1.0 - 0.5e-4 / var_n, rel=1e-6)


def test_the_returns_departure_is_reported_from_its_first_to_its_last_tick_as_a_force():
    timing = VehicleTiming(TICK_S, 0.11)
    assert timing.as_dict(10.0)["return_response"] is None  # no return yet
    est = simulate(0.15, 0.04)
    for c, m in zip(est._cmd[:600], est._meas[:600]):
        timing.leads.estimator.add(c, m)
    timing.start_return()
    for c, m in zip(est._cmd[600:800], est._meas[600:800]):
        timing.leads.estimator.add(c, m)
    timing.end_return()
    for c, m in zip(est._cmd[800:], est._meas[800:]):   # the landing: not the return's
        timing.leads.estimator.add(c, m)
    expected = response_residual(timing.leads.fit, np.asarray(est._cmd), np.asarray(est._meas), slice(600, 800), TICK_S)
    ret = timing.as_dict(10.0)["return_response"]
    assert ret["ticks"] == 200
    assert ret["residual_ne"] == list(expected.rms)
    assert ret["residual_force_ne_n"] == [10.0 * x for x in expected.rms]
    # the simulated vehicle is the model's kind, so it departs by little (the fit's error alone)
    assert max(ret["residual_ne"]) < 0.02 * float(np.std(np.asarray(est._meas)[600:800]))
