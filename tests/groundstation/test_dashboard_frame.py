"""The live dashboard's frame: a synthetic mid-return snapshot rendered into a recording rich
console; each field the issue names must appear with the value the snapshot carries (or one
computed by hand from it), and missing data shows as a note, never as an error."""

import pytest

from groundstation.app import dashboard_frame
from groundstation.app.status import FlightStatus, LinkHealth

from synthetic_status import snapshot, text


def test_frame_shows_every_named_field():
    out = text(dashboard_frame.render(snapshot()))
    for phase in ("takeoff", "outbound", "hold", "return", "land"):
        assert phase in out
    # mission: 34 of 50 s -> 68 %, 16 s left; return leg: 2 of 4 s -> 50 %, 2 s left
    assert "68%" in out and "16.0 s left of 50.0 s" in out
    assert "50%" in out and "2.0 s left of 4.0 s" in out
    # position, reference and error: (0.03, 0.54, -1.0) - (0, 0.5, -1) = (0.03, 0.04, 0), |e| = 0.05
    assert "+0.030" in out and "+0.540" in out and "-1.000" in out and "+0.500" in out
    assert "+0.040" in out and "0.050" in out
    assert "0.021 m" in out and "0.035 m" in out and "0.052" in out and "0.089" in out  # leg RMSE and max
    assert "+0.311" in out and "+0.287" in out and "+0.333" in out  # fd est / fed forward / true
    assert "1.62 N" in out and "35 %" in out and "12.3°" in out
    assert "LOCAL_POSITION_NED 50" in out and "DEBUG_VECT 100" in out and "HEARTBEAT 1.0" in out
    assert "COMMAND_ACK" not in out  # not heard from lately
    assert "lost 7 of 1007 packets (0.70 %)" in out  # 7 / 1007 = 0.695 %
    assert "0.4 s ago" in out and "ARMED" in out and "OFFBOARD" in out
    assert "1234 samples" in out
    assert "tracking error near limit" in out
    assert "Armed by external command" in out and "Offboard mode active" in out
    assert "jet_roundtrip" in out and "map" in out


def test_frame_copes_with_missing_data():
    out = text(dashboard_frame.render(FlightStatus()))
    assert "no map yet" in out
    assert "not sent by the vehicle" in out
    assert "no link yet" in out
    assert "no position yet" in out
    assert "heartbeat none yet" in out


def test_no_true_force_no_feed_forward_still_shows_the_rest():
    out = text(dashboard_frame.render(snapshot(fd_true_ned_n=None, fd_ff_ned_n=None, map_samples=0, phase="outbound",
                                         t_s=17.5)))
    assert "not sent by the vehicle" in out and "nothing fed forward" in out and "no map yet" in out
    assert "+0.311" in out  # the live estimate is still there
    assert "50%" in out  # outbound 12.5 of 25 s


def test_stale_heartbeat_and_quiet_loop_are_called_out():
    link = LinkHealth(connected=False, heartbeat_age_s=3.2, packets_received=50)
    out = text(dashboard_frame.render(snapshot(link=link), stale_s=2.5))
    assert "DISCONNECTED" in out and "3.2 s ago" in out
    assert "no update for 2.5 s" in out


def test_fd_is_spelled_out_as_the_disturbance_force_wherever_it_is_shown():
    for shown in (snapshot(), snapshot(fd_est_ned_n=None, fd_ff_ned_n=None, fd_true_ned_n=None)):
        fd_lines = [line for line in text(dashboard_frame.render(shown)).splitlines() if line.startswith("│ fd ")]
        assert len(fd_lines) == 3 and all("disturbance force" in line for line in fd_lines), fd_lines


def test_abort_is_shown():
    out = text(dashboard_frame.render(snapshot(phase="aborted", abort_reason="geofence: north 3.1 m > 2.0 m")))
    assert "aborted" in out and "geofence: north 3.1 m > 2.0 m" in out


@pytest.mark.parametrize("width", [80, 120])
def test_frame_fits_common_terminal_widths(width):
    out = text(dashboard_frame.render(snapshot()), width=width)
    assert max(len(line) for line in out.splitlines()) <= width


def test_after_an_abort_the_mission_bar_stops_and_the_landing_has_its_own():
    # aborted at t 20 of a 50 s mission (40 %) at 1.0 m; now at t 21.2, 0.4 m: 60 % of the way down
    out = text(dashboard_frame.render(snapshot(phase="aborted", t_s=21.2, abort_reason="tracking error",
                                               abort_t_s=20.0, abort_height_m=1.0, height_m=0.4)))
    assert "40%  aborted at t 20.0 s" in out
    assert "landing" in out and "60%  height 0.40 of 1.00 m" in out and "…" not in out
    assert "left of" not in out  # no bar pretends the mission goes on


def test_the_vehicles_response_and_its_leads_are_shown_once_identified():
    said = ("lag 0.317 s (identified)", "leads: acc 0.317 s, look-ahead 0.317 s, feedback 0.249→0.040 s")
    out = text(dashboard_frame.render(snapshot(response=said)))
    assert "response" in out and "lag 0.317 s (identified)" in out and "feedback 0.249→0.040 s" in out
    assert "look-ahead 0.317" not in text(dashboard_frame.render(snapshot()))
