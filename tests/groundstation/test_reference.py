"""Round-trip reference: endpoints, phases, constant cruise speed, continuity, acceleration
bound, the return retracing the outbound route."""

import math

import numpy as np
import pytest

from groundstation.method.reference import (
    PHASES,
    RestToRestMove,
    RoundTripReference,
    TrajectoryError,
)

A = [0.0, -1.25, -1.0]
B = [0.0, 1.25, -1.0]


def straight(**kw):
    args = dict(start_ned_m=[0.0, 0.0, 0.0], takeoff_altitude_m=1.0, route_points_ned_m=[A, B],
                outbound_speed_m_s=0.1, return_speed_m_s=1.0, hold_at_b_s=2.0)
    args.update(kw)
    return RoundTripReference(**args)


def polyline(**kw):
    args = dict(start_ned_m=[0.5, 0.0, 0.0], takeoff_altitude_m=1.0,
                route_points_ned_m=[A, [0.5, 0.0, -1.2], [0.5, 1.0, -1.2], B],
                outbound_speed_m_s=0.3, return_speed_m_s=1.0, hold_at_b_s=1.0)
    args.update(kw)
    return RoundTripReference(**args)


def dense(ref, dt=0.002):
    ts = np.arange(-0.5, ref.duration_s + 1.0, dt)
    ks = [ref.kinematics(t) for t in ts]
    return ts, np.array([k[0] for k in ks]), np.array([k[1] for k in ks]), np.array([k[2] for k in ks])


# --- one move -----------------------------------------------------------------------------

def test_move_profile_by_hand():
    # v = 1, a_peak = 2: T_a = 1 s covering 0.5 m; L = 3 m: cruise 2 s; total 4 s
    m = RestToRestMove([0, 0, 0], [3, 0, 0], 1.0, 2.0)
    assert (m.t_acc_s, m.t_cruise_s, m.duration_s) == pytest.approx((1.0, 2.0, 4.0))
    assert m.profile(0.5) == pytest.approx((0.5 * 2.0 * (0.125 - 1.0 / (2 * math.pi) ** 2 * 2), 0.5, 2.0))
    assert m.profile(1.0) == pytest.approx((0.5, 1.0, 0.0), abs=1e-12)
    assert m.profile(2.0) == pytest.approx((1.5, 1.0, 0.0))
    assert m.profile(4.0) == (3.0, 0.0, 0.0)
    assert m.max_jerk_m_s3 == pytest.approx(math.pi * 2.0)


def test_short_move_lowers_its_speed():
    # L = 0.2 m cannot reach 1 m/s at 2 m/s^2 (needs 0.5 m): v = sqrt(a L / 2) = sqrt(0.2)
    m = RestToRestMove([0, 0, 0], [0, 0.2, 0], 1.0, 2.0)
    assert m.speed_m_s == pytest.approx(math.sqrt(0.2))
    assert m.t_cruise_s == pytest.approx(0.0, abs=1e-12)
    assert m.profile(m.duration_s / 2)[0] == pytest.approx(0.1)


# --- the round trip -----------------------------------------------------------------------

def test_endpoints_and_phases_of_a_straight_route():
    ref = straight()
    times = ref.phase_times
    assert list(times) == list(PHASES)
    starts = [times[p][0] for p in PHASES]
    ends = [times[p][1] for p in PHASES]
    assert starts[0] == 0.0 and ends[-1] == ref.duration_s
    assert all(e == s2 for e, s2 in zip(ends[:-1], starts[1:]))  # contiguous, ordered
    assert all(e >= s for s, e in zip(starts, ends))
    assert np.allclose(ref.sample(0.0).pos_ned_m, [0, 0, 0])
    assert np.allclose(ref.sample(times["outbound"][0]).pos_ned_m, A)
    assert np.allclose(ref.sample(times["outbound"][1]).pos_ned_m, B)
    assert np.allclose(ref.sample(times["return"][1]).pos_ned_m, A)
    assert np.allclose(ref.sample(ref.duration_s).pos_ned_m, [0.0, -1.25, 0.0])
    assert np.allclose(ref.sample(ref.duration_s + 100.0).pos_ned_m, [0.0, -1.25, 0.0])
    assert ref.sample(ref.duration_s + 100.0).phase == "land"
    assert ref.sample(-1.0).phase == "takeoff"
    # hold lasts hold_at_b_s at B
    h0, h1 = times["hold"]
    assert h1 - h0 == pytest.approx(2.0)
    assert np.allclose(ref.sample(0.5 * (h0 + h1)).pos_ned_m, B)
    assert ref.sample(0.5 * (h0 + h1)).phase == "hold"


def test_takeoff_climbs_vertically_first_then_transfers():
    ref = straight()
    s = ref.sample(1.0)  # climbing at 0.5 m/s, after the 0.25 s ramp
    assert s.phase == "takeoff"
    assert s.pos_ned_m[0] == 0.0 and s.pos_ned_m[1] == 0.0
    assert s.vel_ned_m_s[2] == pytest.approx(-0.5)


def test_constant_speed_in_the_middle_of_each_leg():
    ref = straight()
    for leg, speed, direction in (("outbound", 0.1, [0, 1, 0]), ("return", 1.0, [0, -1, 0])):
        t0, t1 = ref.phase_times[leg]
        mid = ref.sample(0.5 * (t0 + t1))
        assert np.allclose(mid.vel_ned_m_s, speed * np.array(direction), atol=1e-12)
        assert np.allclose(mid.acc_ned_m_s2, 0.0)
        assert mid.phase == leg


def test_leg_durations_by_hand():
    ref = straight()
    # 2.5 m at 0.1 m/s with a 2 m/s^2 raised-cosine start and stop: 25 s + T_a = 25.05 s
    t0, t1 = ref.phase_times["outbound"]
    assert t1 - t0 == pytest.approx(2.5 / 0.1 + 2 * 0.1 / 2.0)
    t0, t1 = ref.phase_times["return"]
    assert t1 - t0 == pytest.approx(2.5 / 1.0 + 2 * 1.0 / 2.0)


def test_each_leg_reports_the_speed_it_reaches():
    # 2.5 m at 2 m/s^2 reaches at most sqrt(2 * 2.5 / 2) = 1.58 m/s (no cruise): a 3 m/s return
    # flies as that, and the fastest sample of the reference says so; 1 m/s is reached
    ref = straight(return_speed_m_s=3.0)
    assert ref.return_reached_speed_m_s == pytest.approx(math.sqrt(2.0 * 2.5 / 2.0))
    t0, t1 = ref.phase_times["return"]
    ts = np.linspace(t0, t1, 2001)
    assert max(np.linalg.norm(ref.kinematics(t)[1]) for t in ts) == pytest.approx(ref.return_reached_speed_m_s,
                                                                                  rel=1e-4)
    assert straight().return_reached_speed_m_s == 1.0
    assert straight().outbound_reached_speed_m_s == 0.1


@pytest.mark.parametrize("make", [straight, polyline, lambda: polyline(corner_blend=True)])
def test_continuity_and_acceleration_bound(make):
    ref = make()
    dt = 0.002
    ts, p, v, a = dense(ref, dt)
    a_max = ref.max_accel_m_s2
    assert np.max(np.linalg.norm(a, axis=1)) <= a_max * (1 + 1e-9)
    # position and velocity continuous: increments bounded by the max speed and acceleration
    vmax = max(ref.outbound_speed_m_s, ref.return_speed_m_s, 0.5)
    assert np.max(np.linalg.norm(np.diff(p, axis=0), axis=1)) <= vmax * dt * (1 + 1e-6)
    assert np.max(np.linalg.norm(np.diff(v, axis=0), axis=1)) <= a_max * dt * (1 + 1e-6)
    # acceleration continuous too (raised cosine): increments bounded by the max jerk
    jerk = math.pi * a_max / (2 * 0.1 / a_max)  # the largest: the slowest move has the shortest T_a
    assert np.max(np.linalg.norm(np.diff(a, axis=0), axis=1)) <= jerk * dt * 1.01
    # the velocity is the derivative of the position
    assert np.allclose(np.gradient(p, dt, axis=0)[1:-1], v[1:-1], atol=a_max * dt)


def test_return_is_the_outbound_route_reversed():
    ref = polyline()
    (o0, o1), (r0, r1) = ref.phase_times["outbound"], ref.phase_times["return"]
    out = np.array([ref.position(t) for t in np.linspace(o0, o1, 400)])
    ret = np.array([ref.position(t) for t in np.linspace(r0, r1, 400)])
    # every return point lies on the outbound path (within the sampling step of the outbound)
    step = np.max(np.linalg.norm(np.diff(out, axis=0), axis=1))
    dist = np.min(np.linalg.norm(ret[:, None, :] - out[None, :, :], axis=2), axis=1)
    assert np.max(dist) <= step
    # ... and the progress goes the other way: the return starts at B and ends at A
    assert np.allclose(ret[0], B) and np.allclose(ret[-1], A)
    assert np.allclose(ref.route_points_ned_m[0], A) and np.allclose(ref.route_points_ned_m[-1], B)


def test_polyline_stops_at_corners_by_default_and_blends_if_asked():
    stop = polyline()
    corner = np.array([0.5, 0.0, -1.2])
    ts, p, v, _ = dense(stop, 0.01)
    i = np.argmin(np.linalg.norm(p - corner, axis=1))
    assert np.linalg.norm(p[i] - corner) < 1e-6 and np.linalg.norm(v[i]) < 1e-3
    blend = polyline(corner_blend=True)
    ts, p, v, _ = dense(blend, 0.01)
    (o0, o1) = blend.phase_times["outbound"]
    # never stops between the leg's start and stop ramps (T_a = 2 v / (a/2) = 0.6 s)
    sel = (ts > o0 + 0.7) & (ts < o1 - 0.7)
    assert np.min(np.linalg.norm(v[sel], axis=1)) > 0.05
    assert blend.phase_times["outbound"][1] - o0 < stop.phase_times["outbound"][1] - stop.phase_times["outbound"][0]


def test_collinear_waypoints_are_merged_into_one_segment():
    ref = straight(route_points_ned_m=[A, [0.0, 0.0, -1.0], B])
    assert len(ref.route_points_ned_m) == 2
    t0, t1 = ref.phase_times["outbound"]
    assert ref.sample(0.5 * (t0 + t1)).vel_ned_m_s[1] == pytest.approx(0.1)


def test_predict_offset_and_progress():
    ref = straight()
    t0, t1 = ref.phase_times["return"]
    t = 0.5 * (t0 + t1)
    assert np.allclose(ref.predict_offset(t, 0.1), [0.0, -0.1, 0.0])
    assert ref.leg_progress(t) == pytest.approx(0.5)
    assert ref.progress(t) == ("return", pytest.approx(0.5))
    assert ref.leg_progress(t0 - 1.0, "return") == 0.0
    assert ref.leg_progress(t1 + 1.0, "return") == 1.0
    assert ref.leg_progress(t, "outbound") == 1.0
    h0, h1 = ref.phase_times["hold"]
    assert ref.progress(h0 + 0.5) == ("hold", pytest.approx(0.25))
    assert np.allclose(ref.predict_offset(ref.duration_s + 1.0, 0.5), 0.0)


def test_landing_descends_at_half_a_metre_per_second_to_the_start_altitude():
    ref = straight(start_ned_m=[0.0, 0.0, 0.3])
    l0, l1 = ref.phase_times["land"]
    s = ref.sample(0.5 * (l0 + l1))
    assert s.vel_ned_m_s == pytest.approx((0.0, 0.0, 0.5))
    assert ref.sample(l1).pos_ned_m[2] == pytest.approx(0.3)
    assert ref.sample(l1 + 5.0).pos_ned_m[2] == pytest.approx(0.3)
    deeper = straight(land_depth_m=0.05)
    assert deeper.sample(deeper.duration_s).pos_ned_m[2] == pytest.approx(0.05)


def test_zero_hold_still_has_ordered_phases():
    ref = straight(hold_at_b_s=0.0)
    h0, h1 = ref.phase_times["hold"]
    assert h0 == h1
    assert ref.phase_at(h0) == "return"


@pytest.mark.parametrize("kw, name", [
    (dict(outbound_speed_m_s=0.0), "outbound_speed_m_s"),
    (dict(takeoff_altitude_m=-1.0), "takeoff_altitude_m"),
    (dict(hold_at_b_s=-1.0), "hold_at_b_s"),
    (dict(route_points_ned_m=[A]), "route_points_ned_m"),
    (dict(route_points_ned_m=[A, A]), "route_points_ned_m"),
    (dict(route_points_ned_m=[A, [0.0, math.nan, -1.0]]), "route_points_ned_m"),
])
def test_invalid_parameters_are_named(kw, name):
    with pytest.raises(TrajectoryError, match=name):
        straight(**kw)


def test_acceleration_feed_forward_lead():
    ref = straight()
    t0, _ = ref.phase_times["return"]
    t = t0 + 0.3  # speeding up
    plain = ref.sample(t)
    led = ref.sample(t, acc_lead_s=0.11)
    assert led.pos_ned_m == plain.pos_ned_m and led.vel_ned_m_s == plain.vel_ned_m_s
    assert np.allclose(led.acc_ned_m_s2, ref.kinematics(t + 0.11)[2])
    # vertical lead separately: during the climb
    tc = 0.2
    s = ref.sample(tc, acc_lead_s=0.11, vertical_acc_lead_s=0.03)
    assert s.acc_ned_m_s2[2] == pytest.approx(ref.kinematics(tc + 0.03)[2][2])
    assert s.acc_ned_m_s2[2] != pytest.approx(ref.kinematics(tc + 0.11)[2][2])
    only_vertical = ref.sample(tc, vertical_acc_lead_s=0.03)
    assert only_vertical.acc_ned_m_s2[2] == pytest.approx(ref.kinematics(tc + 0.03)[2][2])
