"""`gcs fly --sitl --lockstep` end to end: two processes, MAVLink 2 over real UDP on 127.0.0.1.

One flight per mission and variant, shared between the assertions (module-scoped fixtures);
the SITL picks free ports, so runs never collide. In lockstep a 40 s round trip takes a few
seconds of wall time.
"""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from groundstation.method.observer import DisturbanceObserver

pytestmark = pytest.mark.sitl

ROOT = Path(__file__).resolve().parents[2]
MISSIONS = ROOT / "missions"
BIN = Path(sys.executable).parent
FLIGHT_TIMEOUT_S = 300


def gcs(*args: str) -> subprocess.CompletedProcess:
    """Run the installed ``gcs`` command (as a user types it)."""
    exe = BIN / "gcs"
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "groundstation.app.cli"]
    return subprocess.run(cmd + list(args), cwd=ROOT, capture_output=True, text=True, timeout=FLIGHT_TIMEOUT_S)


def fly(tmp: Path, mission: Path, *extra: str) -> tuple[subprocess.CompletedProcess, Path]:
    out = tmp / "run"
    proc = gcs("fly", str(mission), "--sitl", "--lockstep", "--no-dashboard", "--out", str(out), *extra)
    return proc, out


def rows(run_dir: Path) -> list[dict]:
    with open(run_dir / "flight.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def leg_rmse_by_hand(rs: list[dict], leg: str) -> float:
    e2 = [sum((float(r[f"pos_{a}_m"]) - float(r[f"ref_{a}_m"])) ** 2 for a in "ned") for r in rs if r["phase"] == leg]
    return math.sqrt(sum(e2) / len(e2))


def report(run_dir: Path) -> dict:
    return json.loads((run_dir / "report.json").read_text())


@pytest.fixture(scope="module")
def jet_map(tmp_path_factory):
    return fly(tmp_path_factory.mktemp("jet_map"), MISSIONS / "jet_roundtrip.yaml")


@pytest.fixture(scope="module")
def jet_baseline(tmp_path_factory):
    return fly(tmp_path_factory.mktemp("jet_baseline"), MISSIONS / "jet_roundtrip.yaml", "--return-mode", "baseline")


@pytest.fixture(scope="module")
def still(tmp_path_factory):
    return fly(tmp_path_factory.mktemp("still"), MISSIONS / "still_roundtrip.yaml")


def test_jet_roundtrip_exits_0_and_writes_every_file(jet_map):
    proc, out = jet_map
    assert proc.returncode == 0, proc.stderr[-2000:]
    for name in ("flight.csv", "map.npz", "telemetry.tlog", "report.json"):
        assert (out / name).stat().st_size > 0, name
    assert sorted(p.name for p in (out / "plots").glob("*.png")) == ["error.png", "force.png", "topview.png"]
    assert "plot workers" not in proc.stdout and "plots not drawn" not in proc.stdout  # drawn by them, unremarked
    assert f"run directory: {out}" in proc.stdout
    r = report(out)
    assert r["aborted"] is False and r["mission"] == "jet_roundtrip" and r["return_mode"] == "map"
    assert r["world"] == "jet" and r["seed"] == 1 and r["lockstep"] is True
    # the map lookup used the vehicle's own rotor drag (EKF2_MCOEF): 4 k_d omega_hover / m from the
    # vehicle's parameter file, omega_hover = sqrt(m g / 4 / k_T)
    vp = {k: v["value"] for k, v in yaml.safe_load((ROOT / "sitl_vehicle" / "vehicle_params.yaml").read_text()).items()
          if isinstance(v, dict) and "value" in v}
    omega = math.sqrt(vp["mass_kg"] * vp["gravity_m_s2"] / 4.0 / vp["rotor_thrust_coeff_n_s2_rad2"])
    assert r["vehicle"]["rotor_drag_1_s"] == pytest.approx(4.0 * vp["rotor_drag_coeff_kg_rad"] * omega / vp["mass_kg"],
                                                           rel=1e-6)
    assert r["vehicle"]["rotor_drag_source"] == "vehicle EKF2_MCOEF"
    assert not any("MCOEF" in w for w in r["warnings"])
    # the record was moved back by the delay of the observer that recorded it, with the noise it
    # measured (reported at the return's start, one tick before the delay was taken)
    obs = DisturbanceObserver()
    obs._noise_var = np.array(r["estimator"]["accel_noise_m_s2"]) ** 2
    assert r["map"]["delay_compensation_s"] == pytest.approx(obs.ramp_lag_s(), rel=0.05)
    assert "record moved back" in proc.stdout
    # and smoothed along the path to the vehicle's response at the return's speed (the design lag,
    # shifted: windback's own vehicle)
    assert r["map"]["lag_compensation"] == "shift"
    assert r["map"]["response_smoothing_m"] == pytest.approx(
        math.sqrt(math.log(2.0)) * r["legs"]["return"]["speed_m_s"] * r["map"]["lookahead_s"])
    assert "record smoothed along the path over 9.2 cm" in proc.stdout


def test_the_design_vehicle_keeps_the_design_leads(jet_map):
    """windback's own vehicle is the design: its lag is not adopted, no feedback lead, the record
    shifted by the design look-ahead ("auto" lag compensation)."""
    lag = report(jet_map[1])["response_lag"]
    assert lag["acc_lead_s"] == lag["lookahead_s"] == 0.11
    assert lag["feedback_lead_tau_s"] is None and lag["lag_compensation"] == "shift"


def test_the_design_vehicle_follows_its_fitted_response_on_the_return(jet_map):
    """Every return tick is compared with the fitted first-order loop behind a dead time; windback's
    own vehicle is that structure (docs/control.md "The vehicle's inner loop"), so what it does
    beyond its commands is its onboard estimate's noise: a few mN at hover thrust, against the
    0.1-0.3 N the jet pushes it with (the firmwares depart by up to 0.2 N, docs/results.md)."""
    proc, out = jet_map
    r = report(out)
    ret = r["response_lag"]["return_response"]
    assert ret["ticks"] == r["legs"]["return"]["samples"]
    assert min(ret["r2_ne"]) > 0.9, ret
    assert max(ret["residual_force_ne_n"]) < 0.01, ret
    weight_n = 0.154 * 9.81
    assert ret["residual_force_ne_n"] == pytest.approx([weight_n * x for x in ret["residual_ne"]], rel=1e-12)
    assert "the thrust direction followed the fitted response" in proc.stdout


def test_report_return_rmse_equals_the_log(jet_map):
    _, out = jet_map
    rs = rows(out)
    r = report(out)
    for leg in ("outbound", "return"):
        assert r["legs"][leg]["rmse_m"] == pytest.approx(leg_rmse_by_hand(rs, leg), rel=1e-9)
        assert r["legs"][leg]["samples"] == sum(row["phase"] == leg for row in rs)
    # 2.5 m at 1 m/s with 0.5 s speeding up and slowing down: about 3 s, 150 ticks
    assert 140 <= r["legs"]["return"]["samples"] <= 200


def test_tlog_is_readable_by_mavlogdump(jet_map):
    _, out = jet_map
    script = BIN / "mavlogdump.py"
    if not script.exists():
        pytest.skip("mavlogdump.py not installed beside this Python")
    dump = subprocess.run([sys.executable, str(script), "--types", "HEARTBEAT,SET_ATTITUDE_TARGET",
                           str(out / "telemetry.tlog")], capture_output=True, text=True, timeout=120)
    assert dump.returncode == 0, dump.stderr
    lines = dump.stdout.splitlines()
    assert any("SET_ATTITUDE_TARGET" in line for line in lines)  # what we sent
    assert any("HEARTBEAT" in line and "autopilot : 12" in line for line in lines)  # the vehicle's (PX4)


def test_map_records_the_jet_pushing_north_where_it_is(jet_map):
    _, out = jet_map
    data = np.load(out / "map.npz")
    pos, force = data["pos_ned_m"], data["force_ned_n"]
    meta = json.loads(str(data["meta"]))
    assert meta["complete"] is True and meta["world"] == "jet"
    # along the route A (east -1.25) -> B (east +1.25), north 0, 1 m up
    assert pos[:, 1].min() < -1.2 and pos[:, 1].max() > 1.2
    assert np.abs(pos[:, 0]).max() < 0.1 and np.abs(pos[:, 2] + 1.0).max() < 0.1
    # jet.yaml: 0.15 m nozzle on the east = 0 axis, blowing north (+x NED), the route 0.30 m downstream
    in_jet = np.abs(pos[:, 1]) < 0.05
    far = np.abs(pos[:, 1]) > 0.6
    f_jet = force[in_jet].mean(axis=0)
    assert in_jet.sum() >= 10
    assert f_jet[0] > 0.05  # pushes north (downstream)
    assert f_jet[0] > 3 * abs(f_jet[1])  # mostly along the jet
    assert np.abs(force[far, 0]).mean() < 0.25 * f_jet[0]  # little force outside the jet


def test_map_return_beats_baseline_on_the_jet(jet_map, jet_baseline):
    (p_map, out_map), (p_base, out_base) = jet_map, jet_baseline
    assert p_map.returncode == 0 and p_base.returncode == 0, p_base.stderr[-2000:]
    r_map, r_base = report(out_map), report(out_base)
    assert r_base["map"]["delay_compensation_s"] is None  # baseline feeds nothing forward
    assert r_base["map"]["response_smoothing_m"] is None
    if r_map["link"]["setpoint_resends"] == 0 and r_base["link"]["setpoint_resends"] == 0:
        # same seed, same commands on the same ticks: the outbound legs are identical (lockstep)
        assert r_map["legs"]["outbound"]["rmse_m"] == r_base["legs"]["outbound"]["rmse_m"]
    assert r_map["legs"]["return"]["rmse_m"] < r_base["legs"]["return"]["rmse_m"]


def test_no_plots_writes_every_file_but_the_plots_and_report_draws_them_later(tmp_path):
    proc, out = fly(tmp_path, MISSIONS / "short_jet.yaml", "--no-plots")
    assert proc.returncode == 0, proc.stderr[-2000:]
    for name in ("flight.csv", "map.npz", "telemetry.tlog", "report.json"):
        assert (out / name).stat().st_size > 0, name
    assert not list(out.glob("plots/*.png"))
    assert "plots/" not in proc.stdout  # the summary lists no plot it did not draw
    later = gcs("report", str(out))
    assert later.returncode == 0, later.stderr[-2000:]
    assert sorted(p.name for p in (out / "plots").glob("*.png")) == ["error.png", "force.png", "topview.png"]


def test_still_air_outbound_tracks_within_2_cm(still):
    proc, out = still
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert report(out)["legs"]["outbound"]["rmse_m"] < 0.02


def test_tiny_tracking_limit_aborts_exit_4_with_the_run_written(tmp_path):
    m = yaml.safe_load((MISSIONS / "short_jet.yaml").read_text())
    m["name"] = "short_jet_tight"
    m.setdefault("safety", {})["max_tracking_error_m"] = 0.001
    path = tmp_path / "tight.yaml"
    path.write_text(yaml.safe_dump(m))
    proc, out = fly(tmp_path, path)
    assert proc.returncode == 4, proc.stderr[-2000:]
    r = report(out)
    assert r["aborted"] is True and "tracking error" in r["abort_reason"]
    assert "aborted: tracking error" in proc.stderr
    assert (out / "flight.csv").exists() and (out / "telemetry.tlog").exists()


def test_a_return_too_fast_for_its_route_smooths_the_record_for_the_speed_it_reaches(tmp_path):
    """The 1.0 m route at the reference's 2 m/s^2 reaches sqrt(2 * 1.0 / 2) = 1.0 m/s whatever is
    asked above it: a return asked for at 3 m/s flies as 1 m/s, and the record is smoothed for the
    vehicle's response at 1 m/s, not at 3."""
    m = yaml.safe_load((MISSIONS / "short_jet.yaml").read_text())
    m["name"] = "short_jet_fast"
    m["return"]["speed_m_s"] = 3.0
    path = tmp_path / "fast.yaml"
    path.write_text(yaml.safe_dump(m))
    proc, out = fly(tmp_path, path, "--no-plots")
    assert proc.returncode == 0, proc.stderr[-2000:]
    r = report(out)
    assert r["map"]["lag_compensation"] == "shift"
    assert r["map"]["response_smoothing_m"] == pytest.approx(math.sqrt(math.log(2.0)) * 1.0 * r["map"]["lookahead_s"])
    assert "at the 1 m/s the return reaches" in proc.stdout


def test_a_route_south_and_west_of_the_origin_spawns_there(tmp_path):
    """A with negative north and east: the spawn handed to the SITL starts with a minus sign."""
    m = yaml.safe_load((MISSIONS / "short_jet.yaml").read_text())
    m["name"] = "short_jet_southwest"
    m["route"] = {"a_ned_m": [-0.4, -0.5, -1.0], "b_ned_m": [-0.2, 0.5, -1.0]}
    path = tmp_path / "southwest.yaml"
    path.write_text(yaml.safe_dump(m))
    proc, out = fly(tmp_path, path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    rs = rows(out)
    first = rs[0]
    assert float(first["pos_n_m"]) == pytest.approx(-0.4, abs=0.01)  # on the ground below A
    assert float(first["pos_e_m"]) == pytest.approx(-0.5, abs=0.01)


def test_signed_flight_flies_as_the_unsigned_one(tmp_path):
    """Issue 13, item 4: with a key on both sides nothing is refused, and the lockstep flight is the
    same tick for tick as without one (signing changes the frames, not what they carry)."""
    key = tmp_path / "key.hex"
    key.write_text(bytes(range(100, 132)).hex())
    proc, out = fly(tmp_path / "signed", MISSIONS / "short_jet.yaml", "--signing-key-file", str(key))
    assert proc.returncode == 0, proc.stderr[-2000:]
    r = report(out)
    link = r["link"]
    assert link["signed"] is True and link["bad_data"] == 0
    assert link["unsigned_rejected"] == link["bad_signature"] == link["replayed"] == link["unsigned_received"] == 0
    assert "--signing-key-file" in r["sitl"]["command"]  # the SITL got the key too, so it checked ours
    plain_proc, plain = fly(tmp_path / "unsigned", MISSIONS / "short_jet.yaml")
    assert plain_proc.returncode == 0, plain_proc.stderr[-2000:]
    assert report(plain)["legs"] == r["legs"]
    assert (plain / "flight.csv").read_bytes() == (out / "flight.csv").read_bytes()


def default_sigint() -> None:
    """In the child before it starts: Ctrl-C's default action. A shell that starts the tests in the
    background without job control has the child inherit SIGINT ignored, and a Python started so
    never raises KeyboardInterrupt: the Ctrl-C tests would test nothing."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start_flight(out: Path, env: dict | None = None) -> subprocess.Popen:
    """``gcs fly`` of the jet round trip, in the background, until the outbound is being flown."""
    exe = BIN / "gcs"
    proc = subprocess.Popen([str(exe), "fly", str(MISSIONS / "jet_roundtrip.yaml"), "--sitl", "--lockstep",
                             "--no-dashboard", "--out", str(out)], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, preexec_fn=default_sigint)
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline and proc.poll() is None:
        # flight.csv gets its name when the flight is over; until then the rows are in a temporary
        if any(",outbound," in p.read_text() for p in out.glob(".flight.csv.*.tmp")):
            break
        time.sleep(0.05)
    return proc


@pytest.mark.parametrize("sig, reason", [(signal.SIGINT, "Ctrl-C"), (signal.SIGTERM, "interrupted by SIGTERM"),
                                         (signal.SIGHUP, "interrupted by SIGHUP")])
def test_a_stop_signal_mid_flight_lands_writes_the_run_and_stops_the_sitl(tmp_path, sig, reason):
    out = tmp_path / "run"
    proc = start_flight(out)
    try:
        assert proc.poll() is None, "the flight ended before it could be interrupted"
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 4, err[-2000:]
    r = report(out)
    assert r["aborted"] is True and reason in r["abort_reason"]
    assert rows(out)[-1]["phase"] == "land"
    assert r["sitl"]["exit_code"] is not None  # reaped
    with pytest.raises(ProcessLookupError):
        os.kill(r["sitl"]["pid"], 0)


def test_a_killed_gcs_leaves_no_sitl_running(tmp_path):
    """SIGKILL cannot be handled: the SITL child notices that its parent is gone and stops."""
    logs = tmp_path / "tmp"
    logs.mkdir()
    proc = start_flight(tmp_path / "run", env=dict(os.environ, TMPDIR=str(logs)))  # the child's log goes there
    try:
        assert proc.poll() is None, "the flight ended before it could be killed"
        (log,) = logs.glob("windback-sitl-*.log")
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=60)
        deadline = time.monotonic() + 30.0
        while "sitl stopped" not in log.read_text() and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        if proc.poll() is None:
            proc.kill()
    text = log.read_text()
    assert f"parent process {proc.pid} exited: stopping" in text and "sitl stopped" in text, text


def test_a_slower_airframe_is_flown_identified_and_led(tmp_path):
    """sitl.airframe reaches windback's own SITL too: with a 40 ms motor (twice the packaged
    one) the identified response lag is that vehicle's, about 0.21 s against the packaged 0.11 s
    (docs/control.md "The vehicle's response lag"), and the position loop leads the slower
    response back to the design's (docs/control.md "Feedback lead"). Its return then inverts the
    record (lag_compensation auto) and smooths it for the design's 0.11 s at the return's 1 m/s,
    not for the vehicle's own slower lag (docs/control.md "Smoothing the record to the vehicle's
    response")."""
    params = tmp_path / "motor40.yaml"
    params.write_text("motor_time_constant_s:\n  value: 0.04\n  unit: s\n  source: test\n")
    m = yaml.safe_load((MISSIONS / "short_jet.yaml").read_text())
    m["name"] = "short_jet_motor40"
    m["sitl"]["airframe"] = str(params)
    path = tmp_path / "motor40_mission.yaml"
    path.write_text(yaml.safe_dump(m))
    proc, out = fly(tmp_path, path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    lag = report(out)["response_lag"]
    assert lag["identified_lag_s"] > 0.17, lag
    tau, tau0 = lag["feedback_lead_tau_s"]
    assert tau > tau0 and "identified" in lag["feedback_lead_source"]
    assert report(out)["map"]["response_smoothing_m"] == pytest.approx(math.sqrt(math.log(2.0)) * 1.0 * 0.11)
    assert "the design vehicle's 0.110 s response" in " ".join(proc.stdout.split())  # a narrow terminal wraps
    assert lag["lag_compensation"] == "invert"   # "auto": the identified, adopted lag is inverted
    assert report(out)["map"]["lag_compensation"] == "invert"   # what was flown, not the mission's "auto"
    assert "airframe" in proc.stdout and "motor40.yaml" in proc.stdout   # (the line may wrap)
