"""flight.csv round trip and the leg metrics of DESIGN's report.json."""

import math

import pytest

from groundstation.app import runlog


def _row(t, phase, err_e_m, fd_true=None):
    return runlog.FlightRow(t, phase, (0.0, 0.0, -1.0), (0.0, err_e_m, -1.0), (0.0, 0.0, 0.0),
                            (1.0, 0.0, 0.0, 0.0), 1.51, (0.1, 0.0, 0.0), (0.0, 0.0, 0.0),
                            (0.0, 0.0, 0.0), fd_true)


def test_leg_rmse_matches_hand_value(tmp_path):
    path = tmp_path / "flight.csv"
    with runlog.FlightCsvWriter(path) as w:
        w.write(_row(0.00, "takeoff", 5.0))  # not a leg: must not count
        for i, e in enumerate((0.03, -0.04)):
            w.write(_row(0.02 * (i + 1), "outbound", e))
        for i, e in enumerate((0.1, 0.1, 0.1, -0.1)):
            w.write(_row(1.0 + 0.02 * i, "return", e, fd_true=(0.2, 0.0, 0.0)))
    table = runlog.read_flight_csv(path)
    legs = runlog.leg_metrics(table, {"outbound": 0.1, "return": 1.0})
    # outbound: sqrt((0.03^2 + 0.04^2) / 2) = sqrt(0.00125)
    assert legs["outbound"].rmse_m == pytest.approx(math.sqrt(0.00125))
    assert legs["outbound"].max_error_m == pytest.approx(0.04)
    assert legs["outbound"].samples == 2
    assert legs["return"].rmse_m == pytest.approx(0.1)
    assert legs["return"].duration_s == pytest.approx(4 * 0.02)
    assert math.isnan(table.columns["fd_true_n_n"][0])
    assert table.columns["fd_true_n_n"][-1] == pytest.approx(0.2)


# DESIGN "What a flight writes", written out here rather than taken from the module under test
DESIGN_COLUMNS = ("t_s, phase, ref_n_m, ref_e_m, ref_d_m, pos_n_m, pos_e_m, pos_d_m, vel_n_m_s, vel_e_m_s, "
                  "vel_d_m_s, q_w, q_x, q_y, q_z, thrust_cmd_n, fd_est_n_n, fd_est_e_n, fd_est_d_n, fd_ff_n_n, "
                  "fd_ff_e_n, fd_ff_d_n, tau_est_x_nm, tau_est_y_nm, tau_est_z_nm, fd_true_n_n, fd_true_e_n, "
                  "fd_true_d_n").split(", ")


def test_header_is_design_order(tmp_path):
    path = tmp_path / "flight.csv"
    runlog.FlightCsvWriter(path).close()
    assert path.read_text().splitlines()[0].split(",") == DESIGN_COLUMNS


def test_the_log_appears_under_its_name_only_when_closed_and_durable(tmp_path, monkeypatch):
    """flight.csv is appended while flying into a temporary of a unique name; on close the rows are
    fsynced, renamed to flight.csv and the directory entry made durable: a crash never leaves a
    partial flight.csv."""
    from groundstation.app import atomic

    path = tmp_path / "flight.csv"
    synced = []
    real_fsync = atomic.os.fsync

    def fsync(fd):
        synced.append("file")
        real_fsync(fd)

    monkeypatch.setattr(atomic.os, "fsync", fsync)
    monkeypatch.setattr(atomic, "fsync_directory", lambda d: synced.append(("dir", str(d))))
    w = runlog.FlightCsvWriter(path)
    w.write(_row(0.0, "takeoff", 0.0))
    assert synced == []  # not every row: a flush at most once a second, no fsync while flying
    assert not path.exists() and w.partial_path.parent == tmp_path and w.partial_path.name.startswith(".flight.csv.")
    assert len(runlog.read_flight_csv(w.partial_path)) == 1   # the flushed rows, readable after a crash
    w.close()
    w.close()  # idempotent
    assert synced == ["file", ("dir", str(tmp_path))]
    assert len(runlog.read_flight_csv(path)) == 1
    assert [p.name for p in tmp_path.iterdir()] == ["flight.csv"]


def test_row_values_line_up_with_the_header(tmp_path):
    path = tmp_path / "flight.csv"
    row = runlog.FlightRow(1.5, "return", (1, 2, 3), (4, 5, 6), (7, 8, 9), (0.5, 0.5, 0.5, 0.5), 1.25,
                           (10, 11, 12), (13, 14, 15), (16, 17, 18), (19, 20, 21))
    with runlog.FlightCsvWriter(path) as w:
        w.write(row)
    header, line = (ln.split(",") for ln in path.read_text().splitlines())
    got = dict(zip(header, line))
    assert got["phase"] == "return" and float(got["t_s"]) == 1.5 and float(got["thrust_cmd_n"]) == 1.25
    assert [float(got[f"ref_{a}_m"]) for a in "ned"] == [1, 2, 3]
    assert [float(got[f"vel_{a}_m_s"]) for a in "ned"] == [7, 8, 9]
    assert [float(got[f"fd_ff_{a}_n"]) for a in "ned"] == [13, 14, 15]
    assert [float(got[f"tau_est_{a}_nm"]) for a in "xyz"] == [16, 17, 18]
    assert [float(got[f"fd_true_{a}_n"]) for a in "ned"] == [19, 20, 21]


def test_report_has_design_keys():
    legs = {"return": runlog.LegMetrics(0.034, 0.09, 1.0, 3.0, 150)}
    report = runlog.build_report("jet_roundtrip", "map", legs, False, None, world="jet")
    assert list(report)[:5] == ["mission", "return_mode", "aborted", "abort_reason", "legs"]
    assert report["legs"] == {"return": {"rmse_m": 0.034, "max_error_m": 0.09, "speed_m_s": 1.0, "duration_s": 3.0,
                                         "samples": 150}}
    assert report["world"] == "jet"


@pytest.mark.parametrize("content, needle", [
    ("", "empty"),
    ("t_s,phase\n0,outbound\n", "missing column"),
])
def test_bad_flight_csv_is_named(tmp_path, content, needle):
    path = tmp_path / "flight.csv"
    path.write_text(content)
    with pytest.raises(runlog.RunFileError, match=needle) as info:
        runlog.read_flight_csv(path)
    assert str(path) in str(info.value)


def test_truncated_last_line_is_dropped(tmp_path):
    path = tmp_path / "flight.csv"
    with runlog.FlightCsvWriter(path) as w:
        w.write(_row(0.0, "outbound", 0.01))
        w.write(_row(0.02, "outbound", 0.01))
    text = path.read_text()
    path.write_text(text[: len(text) - 40])  # a crash mid-line
    assert len(runlog.read_flight_csv(path)) == 1


def _table(tmp_path, name, rows):
    path = tmp_path / f"{name}.csv"
    with runlog.FlightCsvWriter(path) as w:
        for row in rows:
            w.write(row)
    return runlog.read_flight_csv(path)


def test_leg_rows_are_the_leg_ticks_in_order(tmp_path):
    table = _table(tmp_path, "f", [_row(0.0, "takeoff", 0.0), _row(0.02, "return", 0.1), _row(0.04, "land", 0.0),
                                   _row(0.06, "return", 0.2)])
    assert list(runlog.leg_rows(table, "return")) == [1, 3]
    assert len(runlog.leg_rows(table, "outbound")) == 0


def test_twin_rmse_pairs_the_kth_ticks_of_the_leg(tmp_path):
    # east errors 0.05, 0.01 against the twin's 0.02, 0.01 (the twin's take-off is longer):
    # differences 0.03 and 0 -> sqrt((0.03^2 + 0) / 2)
    flight = _table(tmp_path, "f", [_row(0.0, "takeoff", 0.0), _row(0.02, "return", 0.05), _row(0.04, "return", 0.01)])
    twin = _table(tmp_path, "t", [_row(0.0, "takeoff", 0.3)] * 2 + [_row(0.04, "return", 0.02),
                                                                      _row(0.06, "return", 0.01)])
    assert runlog.twin_rmse_m(flight, twin, "return") == pytest.approx(math.sqrt(0.03 ** 2 / 2), rel=1e-12)
    assert runlog.twin_rmse_m(flight, flight, "return") == 0.0
    assert math.isnan(runlog.twin_rmse_m(flight, twin, "outbound"))
    with pytest.raises(ValueError, match="the return leg has 2 ticks in one table, 1 in its twin"):
        runlog.twin_rmse_m(flight, _table(tmp_path, "short", [_row(0.0, "return", 0.0)]), "return")


def test_an_unchanged_flight_csv_is_parsed_once_and_a_changed_one_again(tmp_path):
    from groundstation.app import runlog

    src = tmp_path / "a.csv"
    header = ",".join(runlog.FLIGHT_CSV_COLUMNS)
    row = ",".join("0" if c != "phase" else "outbound" for c in runlog.FLIGHT_CSV_COLUMNS)
    src.write_text(header + "\n" + row + "\n")
    first = runlog.read_flight_csv(src)
    assert runlog.read_flight_csv(src) is first
    # replaced by a longer file (as the atomic writer does: a new file renamed over it)
    new = tmp_path / "b.csv"
    new.write_text(header + "\n" + row + "\n" + row + "\n")
    new.replace(src)
    again = runlog.read_flight_csv(src)
    assert again is not first and len(again) == 2
