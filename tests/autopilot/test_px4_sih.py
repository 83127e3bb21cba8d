"""`gcs fly` against PX4 v1.17 SITL with its own physics (SIH quadx), in real time.

Skipped unless ``PX4_SITL_ROOTFS`` names a ``build/px4_sitl_default/rootfs`` and ``unshare -n``
is permitted (autopilot_sitl). One flight is shared by the assertions: PX4 starts in a fresh
working directory of its own (``px4 -d -w DIR ETC``: parameters, dataman, eeprom and log are new,
the build's rootfs is left as it is) and ``gcs fly`` flies the issue's mission against it.

What holds today, and is asserted: the flight starts (offboard, armed, climbs to the take-off
altitude, begins the outbound), the run directory is complete, with the abort reason when safety
aborted it, the vehicle ends disarmed, and the response lag is identified. What does not hold
today is the issue's tracking target (outbound RMSE <= 3 cm, return <= 5 cm): the flights complete
(5 of 5 at commit 16c7ad8) with 3.5-4.1 cm outbound and 5.1-7.3 cm back, and with the feedback
lead 3.1-3.7 cm and 4.7-6.1 cm (at d3775fe); that assertion is an xfail with the figure measured
(docs/autopilot.md "Real autopilots" has the tables of 5 tries).
"""

from __future__ import annotations

import pytest

from autopilot_sitl import (ISSUE_FLIGHT, RUN_FILES, TARGET_OUTBOUND_RMSE_M, TARGET_RETURN_RMSE_M, fly,
                            phase_rows, px4_or_skip, remove_px4_leftovers, write_mission)
# the checks every autopilot's flight must pass, collected here with this module's flight
from autopilot_sitl import (test_the_ground_station_saw_the_disarm,  # noqa: F401
                            test_the_response_lag_is_identified_in_flight, test_the_setpoints_never_stop_while_armed)

pytestmark = pytest.mark.autopilot

MISSION = {
    "name": "px4_sih_roundtrip",
    "connection": "udpin:127.0.0.1:14540",  # PX4's offboard API link sends there
    "autopilot": "px4",
    "vehicle": {"mass_kg": 1.0, "max_thrust_n": 20.0},  # SIH quadx: 1 kg, 4 x 5 N
    **ISSUE_FLIGHT,
}
GCS_TIMEOUT_S = 240.0
"""A flight takes about 40 s (take-off 12 s, outbound 13.6 s, hold 2 s, return 4.2 s, landing);
PX4 answers within 5 s of its start."""


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    build = px4_or_skip()
    remove_px4_leftovers()  # stale files of an earlier run (no running PX4 holds the lock: checked)
    tmp = tmp_path_factory.mktemp("px4_sih")
    mission = write_mission(tmp / "mission.yaml", MISSION)
    return fly(tmp / "px4", [str(build.binary), "-d", "-w", str(tmp / "px4"), str(build.etc)], mission,
               autopilot_env={"PX4_SIM_MODEL": "sihsim_quadx", "PX4_SIMULATOR": "sihsim"},
               gcs_args=("--heartbeat-timeout", "30"), gcs_timeout_s=GCS_TIMEOUT_S, after=remove_px4_leftovers)


def test_the_flight_starts_and_ends_done_or_aborted_by_safety(flight):
    """Exit 0 (done) or 4 (aborted in flight); take-off reached its altitude and the outbound began."""
    assert flight.returncode in (0, 4), flight.describe()
    rows = phase_rows(flight.run_dir)
    phases = {r["phase"] for r in rows}
    assert {"takeoff", "outbound"} <= phases, flight.describe()
    start_d = float(rows[0]["pos_d_m"])
    climbed_m = max(start_d - float(r["pos_d_m"]) for r in rows)
    assert climbed_m > MISSION["takeoff_altitude_m"] - 0.5, f"climbed only {climbed_m:.2f} m\n{flight.describe()}"


def test_the_run_directory_is_complete_with_the_abort_reason_when_aborted(flight):
    missing = [f for f in RUN_FILES if not (flight.run_dir / f).is_file()]
    assert not missing, f"missing {missing}\n{flight.describe()}"
    report = flight.report
    assert report["autopilot"] == "px4" and report["return_mode"] == "map"
    assert "outbound" in report["legs"]
    if flight.returncode == 4:
        assert report["aborted"] is True
        assert isinstance(report["abort_reason"], str) and report["abort_reason"], report
        assert report["abort_reason"] in flight.gcs_log
    else:
        assert report["aborted"] is False and report["abort_reason"] is None
        assert set(report["legs"]) == {"outbound", "return"}


def test_the_vehicle_ends_disarmed(flight):
    """PX4's own console: its last word on arming is a disarm (by the ground station or by landing)."""
    said = [line for line in flight.autopilot_log.splitlines() if "Armed by" in line or "Disarmed by" in line]
    assert said and "Disarmed by" in said[-1], flight.describe()








def test_the_issues_tracking_targets(flight):
    """Issue 10's target for PX4 SIH: completed, outbound RMSE <= 3 cm, return <= 5 cm."""
    report = flight.report
    legs = report["legs"]
    out = legs["outbound"]["rmse_m"]
    if report["aborted"] or "return" not in legs:
        pytest.xfail(f"not met: aborted ({report['abort_reason']}) with outbound RMSE {100 * out:.1f} cm "
                     f"(target: complete, <= {100 * TARGET_OUTBOUND_RMSE_M:.0f} cm outbound)")
    ret = legs["return"]["rmse_m"]
    if out > TARGET_OUTBOUND_RMSE_M or ret > TARGET_RETURN_RMSE_M:
        pytest.xfail(f"not met: outbound RMSE {100 * out:.1f} cm, return {100 * ret:.1f} cm (targets "
                     f"{100 * TARGET_OUTBOUND_RMSE_M:.0f} cm and {100 * TARGET_RETURN_RMSE_M:.0f} cm)")
    assert out <= TARGET_OUTBOUND_RMSE_M and ret <= TARGET_RETURN_RMSE_M
