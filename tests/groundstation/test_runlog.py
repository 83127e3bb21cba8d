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


def test_header_is_design_order(tmp_path):
    path = tmp_path / "flight.csv"
    runlog.FlightCsvWriter(path).close()
    assert path.read_text().splitlines()[0].split(",")[:5] == ["t_s", "phase", "ref_n_m", "ref_e_m", "ref_d_m"]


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
