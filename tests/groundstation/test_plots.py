"""plots/*.png from a synthetic run directory: valid PNGs, and what is skipped when data is missing."""

import numpy as np
import pytest
from matplotlib import image as mpimg

from groundstation.app import plots, runlog
from synthetic_run import make_run

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
MAP_ARROW_RGB = np.array([0x2C, 0xA0, 0x2C]) / 255.0  # matplotlib's C2, the recorded-force arrows


def _assert_png(path):
    assert path.read_bytes()[:8] == PNG_SIGNATURE
    img = mpimg.imread(path)
    assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 200
    return img


def _count_colour(img, rgb, tol=0.06):
    return int(np.all(np.abs(img[:, :, :3] - rgb) < tol, axis=2).sum())


def test_writes_three_valid_pngs(tmp_path):
    run = make_run(tmp_path / "run")
    notes = []
    written = plots.write_plots(run, notes)
    assert [p.name for p in written] == ["error.png", "force.png", "topview.png"]
    for p in written:
        assert p.parent == run / "plots"
        _assert_png(p)
    assert notes == []
    assert _count_colour(mpimg.imread(run / "plots" / "topview.png"), MAP_ARROW_RGB) > 50


def test_no_true_force_and_no_map_are_skipped_and_said(tmp_path):
    run = make_run(tmp_path / "run", with_true=False, with_map=False)
    notes = []
    written = plots.write_plots(run, notes)
    assert len(written) == 3
    for p in written:
        _assert_png(p)
    assert any("force.png" in n and "fd_true" in n for n in notes)
    assert any("topview.png" in n and "no map.npz" in n for n in notes)
    # No map: none of the recorded-force arrow colour in the top view.
    assert _count_colour(mpimg.imread(run / "plots" / "topview.png"), MAP_ARROW_RGB) == 0


def test_a_run_aborted_before_any_leg_does_not_say_the_true_force_is_missing(tmp_path):
    """The log has fd_true (on the take-off); only no leg was flown to draw it along."""
    run = make_run(tmp_path / "run", with_map=False)
    table = runlog.read_flight_csv(run / "flight.csv")
    keep = table.phase == "takeoff"
    lines = (run / "flight.csv").read_text().splitlines()
    (run / "flight.csv").write_text("\n".join([lines[0]] + [l for l, k in zip(lines[1:], keep) if k]) + "\n")
    notes = []
    plots.write_plots(run, notes)
    assert "topview.png: no outbound or return leg flown: true force not drawn" in notes
    assert not any("no fd_true" in n for n in notes)


def test_missing_flight_csv_is_named(tmp_path):
    run = make_run(tmp_path / "run")
    (run / "flight.csv").unlink()
    with pytest.raises(runlog.RunFileError, match="flight.csv: no such file"):
        plots.write_plots(run)


def test_corrupt_map_is_named(tmp_path):
    run = make_run(tmp_path / "run")
    (run / "map.npz").write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(runlog.RunFileError, match="map.npz"):
        plots.write_plots(run)


def test_empty_log_draws_nothing_and_says_so(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    runlog.FlightCsvWriter(run / "flight.csv").close()
    notes = []
    assert plots.write_plots(run, notes) == []
    assert "no rows" in notes[0]


def test_phase_segments_by_hand():
    t = np.array([0.0, 0.02, 0.04, 0.06, 0.08, 0.10])
    phase = np.array(["takeoff", "takeoff", "outbound", "outbound", "outbound", "return"], dtype=object)
    table = runlog.FlightTable({"t_s": t}, phase)
    segs = plots.phase_segments(table)
    assert [s[0] for s in segs] == ["takeoff", "outbound", "return"]
    assert segs[0][1:] == pytest.approx((0.0, 0.04))
    assert segs[1][1:] == pytest.approx((0.04, 0.10))
    assert segs[2][1:] == pytest.approx((0.10, 0.12))  # last tick plus one period


def test_read_map_arrays_and_meta(tmp_path):
    run = make_run(tmp_path / "run")
    dmap = plots.read_map(run / "map.npz")
    assert len(dmap) == 51
    assert dmap.force_ned_n[:, 0].min() == pytest.approx(0.1)
    assert dmap.force_ned_n[:, 0].max() == pytest.approx(0.3)
    assert dmap.meta == {"mission": "synthetic_trip", "rate_hz": 50}


def _arrays(n=3, **changes):
    arrays = {"pos_ned_m": np.zeros((n, 3)), "force_ned_n": np.zeros((n, 3)), "torque_frd_nm": np.zeros((n, 3)),
              "vel_ned_m_s": np.zeros((n, 3)), "t_s": np.arange(n, dtype=float)}
    arrays.update(changes)
    return {k: v for k, v in arrays.items() if v is not None}


@pytest.mark.parametrize("arrays, needle", [
    (_arrays(force_ned_n=None), "missing array"),
    (_arrays(force_ned_n=np.zeros((2, 3))), "force_ned_n"),
    (_arrays(pos_ned_m=np.zeros((3, 2))), "pos_ned_m"),
])
def test_read_map_rejects_bad_arrays(tmp_path, arrays, needle):
    path = tmp_path / "map.npz"
    np.savez(path, **arrays)
    with pytest.raises(runlog.RunFileError, match=needle) as info:
        plots.read_map(path)
    assert str(path) in str(info.value)


def test_read_map_says_when_it_is_not_a_zip(tmp_path):
    path = tmp_path / "map.npz"
    path.write_text("pos_ned_m,force_ned_n\n")
    with pytest.raises(runlog.RunFileError, match="not a zip archive"):
        plots.read_map(path)
