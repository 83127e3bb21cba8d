"""Position controller against hand computations: hover, PD terms, disturbance subtraction,
limits; and the documented stability margins of the default gains."""

import math

import numpy as np
import pytest

from groundstation.method.control import (
    DEFAULT_INNER_LOOP,
    DEFAULT_KD_1_S,
    DEFAULT_KP_1_S2,
    ControlError,
    ControllerGains,
    InnerLoopModel,
    PositionController,
    loop_margins,
)
from groundstation.method.frames import euler_to_quat, quat_rotate, quat_to_euler, tilt_from_quat
from groundstation.method.reference import ReferenceSample

M = 0.154
G = 9.81


def ref_at(pos=(0.0, 0.0, -1.0), vel=(0.0, 0.0, 0.0), acc=(0.0, 0.0, 0.0), yaw=0.0):
    return ReferenceSample(t_s=0.0, phase="outbound", pos_ned_m=pos, vel_ned_m_s=vel, acc_ned_m_s2=acc, yaw_rad=yaw)


def controller(**kw):
    return PositionController(ControllerGains(**kw), mass_kg=M, gravity_m_s2=G)


def same_rotation(q1, q2, tol=1e-9):
    q1, q2 = np.asarray(q1), np.asarray(q2)
    return min(np.max(np.abs(q1 - q2)), np.max(np.abs(q1 + q2))) < tol


@pytest.mark.parametrize("yaw", [0.0, 0.8, -2.9])
def test_zero_error_hovers_level_at_mg_with_the_held_yaw(yaw):
    c = controller()
    cmd = c.update([0.0, 0.0, -1.0], [0.0, 0.0, 0.0], ref_at(yaw=yaw), yaw, None)
    assert cmd.thrust_n == pytest.approx(M * G)
    assert np.allclose(cmd.thrust_dir_ned, [0.0, 0.0, -1.0])
    assert same_rotation(cmd.q_wxyz, euler_to_quat(0.0, 0.0, yaw))
    assert not cmd.tilt_limited and not cmd.thrust_limited


def test_known_disturbance_is_subtracted_exactly():
    c = controller()
    fd = np.array([0.12, -0.05, 0.03])
    cmd = c.update([0.0, 0.0, -1.0], [0.0, 0.0, 0.0], ref_at(), 0.0, fd)
    expected = np.array([0.0, 0.0, -M * G]) - fd
    assert np.allclose(cmd.thrust_vector_ned_n, expected, atol=1e-12)
    assert cmd.thrust_n == pytest.approx(np.linalg.norm(expected))
    # the attitude's body -z is the thrust direction: thrust + disturbance + weight = 0
    assert np.allclose(quat_rotate(cmd.q_wxyz, [0, 0, -1]) * cmd.thrust_n + fd + [0, 0, M * G], 0.0, atol=1e-9)


def test_pd_and_feed_forward_terms_by_hand():
    kp, kd = (4.0, 5.0, 16.0), (3.0, 2.0, 8.0)
    c = controller(kp_1_s2=kp, kd_1_s=kd)
    pos, vel = np.array([0.1, -0.05, -0.9]), np.array([0.02, 0.1, 0.0])
    r = ref_at(pos=(0.0, 0.0, -1.0), vel=(0.0, 0.3, 0.0), acc=(0.2, 0.0, -0.1))
    cmd = c.update(pos, vel, r, 0.0, None)
    a = np.array(r.acc_ned_m_s2) + np.array(kp) * (np.array(r.pos_ned_m) - pos) + np.array(kd) * (np.array(r.vel_ned_m_s) - vel)
    assert np.allclose(cmd.accel_cmd_ned_m_s2, a)
    # a_n = 0.2 - 0.4 - 0.06 = -0.26; a_e = 0 + 0.25 + 0.4 = 0.65; a_d = -0.1 - 1.6 - 0 = -1.7
    assert np.allclose(a, [-0.26, 0.65, -1.7])
    assert np.allclose(cmd.thrust_vector_ned_n, M * (a - [0.0, 0.0, G]))


def test_tilt_limit_holds_and_keeps_the_vertical_demand():
    c = controller(max_tilt_deg=30.0)
    cmd = c.update([-5.0, 0.0, -1.0], [0.0, 0.0, 0.0], ref_at(), 0.3, None)  # 5 m behind
    assert cmd.tilt_limited
    assert tilt_from_quat(cmd.q_wxyz) == pytest.approx(math.radians(30.0))
    assert cmd.thrust_vector_ned_n[2] == pytest.approx(-M * G)  # vertical kept
    assert cmd.thrust_vector_ned_n[0] == pytest.approx(M * G * math.tan(math.radians(30.0)))
    assert cmd.thrust_vector_ned_n[1] == pytest.approx(0.0, abs=1e-12)
    assert quat_to_euler(cmd.q_wxyz)[2] == pytest.approx(0.3)


def test_thrust_clipped_at_the_top_with_vertical_priority():
    c = controller(min_thrust_n=0.4, max_thrust_n=4.0)
    cmd = c.update([1.0, 0.0, 5.0], [0.0, 0.0, 0.0], ref_at(), 0.0, None)  # far below, behind
    assert cmd.thrust_limited
    assert cmd.thrust_n == pytest.approx(4.0)
    assert cmd.thrust_vector_ned_n[2] == pytest.approx(-4.0)  # all of it vertical


def test_horizontal_cut_by_the_thrust_ceiling():
    c = controller(min_thrust_n=0.4, max_thrust_n=2.0, max_tilt_deg=60.0)
    cmd = c.update([-5.0, 0.0, -1.0], [0.0, 0.0, 0.0], ref_at(), 0.0, None)
    # demand 0.154 * 4 * 5 = 3.08 N north; vertical m g = 1.511 N kept, horizontal cut to
    # sqrt(2^2 - 1.511^2) = 1.310 N, below the tilt bound tan 60 * 1.511 = 2.62 N
    assert cmd.thrust_limited and not cmd.tilt_limited
    assert cmd.thrust_n == pytest.approx(2.0)
    assert cmd.thrust_vector_ned_n[0] == pytest.approx(math.sqrt(4.0 - (M * G) ** 2))


def test_thrust_floor_when_the_demand_points_down():
    c = controller(min_thrust_n=0.46, max_thrust_n=4.14)
    cmd = c.update([0.0, 0.0, -10.0], [0.0, 0.0, 3.0], ref_at(pos=(0.0, 0.0, 0.0)), 0.0, None)
    assert cmd.thrust_limited
    assert cmd.thrust_n == pytest.approx(0.46)
    assert np.allclose(cmd.thrust_dir_ned, [0.0, 0.0, -1.0])


def test_bad_gains_and_inputs_are_refused():
    with pytest.raises(ControlError, match="max_tilt_deg"):
        ControllerGains(max_tilt_deg=95.0)
    with pytest.raises(ControlError, match="kp_1_s2"):
        ControllerGains(kp_1_s2=(1.0, 2.0))
    with pytest.raises(ControlError, match="min_thrust_n"):
        ControllerGains(min_thrust_n=0.0)
    c = controller()
    with pytest.raises(ControlError, match="fd_ned_n"):
        c.update([0, 0, -1], [0, 0, 0], ref_at(), 0.0, [math.nan, 0, 0])


def test_gains_for_vehicle_scale_the_thrust_limits():
    g = ControllerGains.for_vehicle(4.6)
    assert g.min_thrust_n == pytest.approx(0.46) and g.max_thrust_n == pytest.approx(4.14)
    assert g.kp_1_s2 == DEFAULT_KP_1_S2 and g.kd_1_s == DEFAULT_KD_1_S


# --- the derivation of the defaults (docs/control.md) --------------------------------------

def test_default_gains_are_critically_damped_at_the_documented_frequencies():
    for kp, kd, wn in zip(DEFAULT_KP_1_S2, DEFAULT_KD_1_S, (2.0, 2.0, 4.0)):
        assert math.sqrt(kp) == pytest.approx(wn)
        assert kd / (2.0 * math.sqrt(kp)) == pytest.approx(1.0)


def test_loop_margins_of_a_pure_double_integrator_match_the_closed_form():
    # No inner lag: L = (kd s + kp)/s^2; crossover w^4 = kd^2 w^2 + kp^2, PM = atan(kd w / kp)
    kp, kd = 4.0, 4.0
    wc = math.sqrt((kd ** 2 + math.sqrt(kd ** 4 + 4 * kp ** 2)) / 2.0)
    w, pm, _ = loop_margins(kp, kd, lambda s: np.ones_like(s))
    assert w == pytest.approx(wc, rel=2e-3)
    assert pm == pytest.approx(math.degrees(math.atan(kd * wc / kp)), abs=0.2)


def test_default_gains_meet_the_design_rule_on_the_vehicle_inner_loop():
    _, pm_xy, peak_xy = loop_margins(DEFAULT_KP_1_S2[0], DEFAULT_KD_1_S[0], DEFAULT_INNER_LOOP.horizontal)
    _, pm_z, peak_z = loop_margins(DEFAULT_KP_1_S2[2], DEFAULT_KD_1_S[2], DEFAULT_INNER_LOOP.vertical)
    assert pm_xy >= 45.0 and peak_xy <= 1.3
    assert pm_z >= 45.0 and peak_z <= 1.3
    # and they stay stable with a full extra tick of transport delay (real-time jitter)
    slow = InnerLoopModel(delay_s=0.03)
    assert loop_margins(DEFAULT_KP_1_S2[0], DEFAULT_KD_1_S[0], slow.horizontal)[1] >= 40.0


def test_the_brief_example_gains_would_be_too_fast_for_this_inner_loop():
    # omega_n = 4 rad/s horizontally leaves under 30 deg of phase margin: why 2 rad/s was chosen
    _, pm, _ = loop_margins(16.0, 8.0, DEFAULT_INNER_LOOP.horizontal)
    assert pm < 30.0


def test_closed_loop_hover_settles_with_a_simulated_inner_loop():
    # Integrate the documented linear model (double integrator + first-order tilt lag) at 500 Hz
    # with the controller at 50 Hz: from 0.2 m off, the error falls below 1 cm within 3 s and the
    # overshoot of a critically damped loop with lag stays under 15 %.
    c = PositionController(ControllerGains(), mass_kg=M, gravity_m_s2=G)
    tau = DEFAULT_INNER_LOOP.tilt_time_constant_s
    p, v, f = np.array([0.2, 0.0, -1.0]), np.zeros(3), np.array([0.0, 0.0, -M * G])
    r = ref_at()
    worst = 0.0
    cmd = None
    for k in range(2000):  # 4 s at 500 Hz
        if k % 10 == 0:
            cmd = c.update(p, v, r, 0.0, None)
        f += (np.array(cmd.thrust_vector_ned_n) - f) * (0.002 / tau)
        a = f / M + [0.0, 0.0, G]
        v = v + a * 0.002
        p = p + v * 0.002
        if k * 0.002 > 0.5:
            worst = min(worst, p[0])
        if k == 1500:
            assert abs(p[0]) < 0.01
    assert worst > -0.15 * 0.2


def test_feedback_lead_turns_a_slow_first_order_response_into_the_design_one():
    """Lead (tau s + 1)/(tau0 s + 1) then a first-order lag tau (exact, on a 1 ms grid, the
    command held over each tick) against the lag tau0 alone: the same step response."""
    from groundstation.method.control import TICK_S, FeedbackLead
    tau, tau0, fine = 0.2, 0.05, 0.001

    def respond(time_constant, commands):
        y, out = 0.0, []
        for u in commands:
            for _ in range(int(round(TICK_S / fine))):
                y += (u - y) * (1.0 - math.exp(-fine / time_constant))
            out.append(y)
        return np.array(out)

    step = [0.0] * 5 + [1.0] * 60
    lead = FeedbackLead(tau, tau0)
    led = [lead.apply((u, -u))[0] for u in step]
    assert led[:5] == [0.0] * 5 and led[-1] == pytest.approx(1.0, abs=1e-6)   # DC gain 1, no start jump
    with_lead = respond(tau, led)
    design = respond(tau0, step)
    slow = respond(tau, step)
    assert np.max(np.abs(with_lead - design)) < 0.1 < np.max(np.abs(slow - design))
    # half-way up in about tau0, not tau
    assert np.argmax(with_lead > 0.5) - 5 <= round(2 * tau0 / TICK_S)


def test_feedback_lead_gives_a_slow_vehicle_the_design_margins():
    """The default gains over PX4's identified thrust-direction response (0.07 s dead time,
    0.21 s first order, docs/control.md "Feedback lead") break the design rule (phase margin
    >= 45 deg, peak <= 1.3); led to 0.04 s they keep it."""
    from groundstation.method.control import DEFAULT_KD_1_S, DEFAULT_KP_1_S2, loop_margins
    kp, kd, dead, tau, tau0 = DEFAULT_KP_1_S2[0], DEFAULT_KD_1_S[0], 0.07, 0.21, 0.04
    _, pm, peak = loop_margins(kp, kd, lambda s: np.exp(-dead * s) / (tau * s + 1))
    assert pm < 30.0 and peak > 2.0
    _, pm, peak = loop_margins(kp, kd, lambda s: np.exp(-dead * s) / (tau * s + 1) * (tau * s + 1) / (tau0 * s + 1))
    assert pm >= 45.0 and peak <= 1.3
