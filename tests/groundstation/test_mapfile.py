"""map.npz: the round trip in DESIGN's array names, the checks on reading (each naming the file and
the problem), the atomic save (permissions, no temporary left, a refresh killed by SIGKILL at
random moments), and the method package left without file I/O."""

import ast
import json
import textwrap
from pathlib import Path

import numpy as np
import pytest

from groundstation.app import mapfile
from killed_writer import kill_during_writes
from groundstation.app.mapfile import MapFileError, load_map, save_map
from groundstation.method.dmap import DisturbanceMap

ROOT = Path(__file__).resolve().parents[2]


def line_map(n=101, speed=0.1, dt=0.02):
    """Samples along east at constant speed, the force growing with east position."""
    m = DisturbanceMap(meta={"world": "test"})
    for i in range(n):
        e = -1.0 + speed * dt * i
        m.append(i * dt, [0.0, e, -1.0], [0.0, speed, 0.0], (0.1 * e, 0.0, 0.0), [0.0, 0.0, 0.001 * i])
    return m


def test_save_load_round_trip(tmp_path):
    m = line_map()
    path = tmp_path / "map.npz"
    save_map(path, m, {"mission": "jet_roundtrip", "force_cutoff_hz": 2.0})
    back = load_map(path)
    assert back.meta == {"mission": "jet_roundtrip", "force_cutoff_hz": 2.0}
    for name, arr in m.arrays().items():
        assert np.array_equal(getattr(back, name), arr)
    with np.load(path) as raw:  # DESIGN's names, readable without windback
        assert set(raw.files) == {"t_s", "pos_ned_m", "vel_ned_m_s", "force_ned_n", "torque_frd_nm", "meta"}
        assert json.loads(str(raw["meta"])) == back.meta
    assert [p.name for p in tmp_path.iterdir()] == ["map.npz"]  # no temporary left behind


def test_meta_defaults_to_the_maps_own(tmp_path):
    save_map(tmp_path / "map.npz", line_map(3))
    assert load_map(tmp_path / "map.npz").meta == {"world": "test"}


def test_an_empty_map_round_trips(tmp_path):
    save_map(tmp_path / "map.npz", DisturbanceMap(), {})
    back = load_map(tmp_path / "map.npz")
    assert len(back) == 0 and back.pos_ned_m.shape == (0, 3)


def test_saved_map_has_the_permissions_of_a_plain_file(tmp_path):
    """The temporary file behind the atomic save must not leave the map private (0600)."""
    plain = tmp_path / "plain"
    plain.write_bytes(b"")
    path = tmp_path / "map.npz"
    save_map(path, line_map())
    assert (path.stat().st_mode & 0o777) == (plain.stat().st_mode & 0o777)


def test_load_errors_name_the_file_and_the_problem(tmp_path):
    with pytest.raises(MapFileError, match="no such file") as e:
        load_map(tmp_path / "none.npz")
    assert "none.npz" in str(e.value)
    with pytest.raises(MapFileError, match="is a directory, expected a map file") as e:
        load_map(tmp_path)
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"this is not a zip archive at all")
    with pytest.raises(MapFileError, match="not an npz") as e:
        load_map(junk)
    assert e.value.path == str(junk)
    mission = tmp_path / "mission.yaml"        # a mission passed where the map goes
    mission.write_text("name: x\n")
    with pytest.raises(MapFileError, match="no zip header") as e:
        load_map(mission)
    assert "pickle" not in str(e.value)
    single = tmp_path / "single.npz"           # one .npy array under an npz name
    np.save(single.with_suffix(".npy"), np.zeros(3))
    single.with_suffix(".npy").rename(single)
    with pytest.raises(MapFileError, match=r"not an npz archive \(a single \.npy array\)"):
        load_map(single)
    a = line_map(5).arrays()
    bad = tmp_path / "missing.npz"
    np.savez(bad, **{k: v for k, v in a.items() if k != "force_ned_n"})
    with pytest.raises(MapFileError, match="missing array.*force_ned_n"):
        load_map(bad)
    shape = tmp_path / "shape.npz"
    np.savez(shape, **dict(a, pos_ned_m=a["pos_ned_m"][:, :2]))
    with pytest.raises(MapFileError, match=r"pos_ned_m has shape \(5, 2\)"):
        load_map(shape)
    length = tmp_path / "length.npz"
    np.savez(length, **dict(a, torque_frd_nm=a["torque_frd_nm"][:4]))
    with pytest.raises(MapFileError, match="same length"):
        load_map(length)
    meta = tmp_path / "meta.npz"
    np.savez(meta, meta=np.array("{not json"), **a)
    with pytest.raises(MapFileError, match="meta"):
        load_map(meta)
    truncated = tmp_path / "truncated.npz"
    save_map(truncated, line_map())
    truncated.write_bytes(truncated.read_bytes()[:300])
    with pytest.raises(MapFileError):
        load_map(truncated)


def test_load_rejects_text_arrays_and_meta_that_is_no_object(tmp_path):
    a = line_map(5).arrays()
    text = tmp_path / "text.npz"
    np.savez(text, **dict(a, t_s=np.array(["a"] * 5)))
    with pytest.raises(MapFileError, match=r"text.npz: array t_s has dtype <U1, expected numbers"):
        load_map(text)
    listed = tmp_path / "list.npz"
    np.savez(listed, meta=np.array("[1, 2]"), **a)
    with pytest.raises(MapFileError, match="meta is a JSON list, expected an object"):
        load_map(listed)


def test_meta_must_be_json(tmp_path):
    with pytest.raises(MapFileError, match="JSON"):
        save_map(tmp_path / "m.npz", line_map(3), {"bad": object()})
    assert not list(tmp_path.iterdir())


def test_a_save_that_fails_names_the_file_and_keeps_the_old_map(tmp_path, monkeypatch):
    path = tmp_path / "map.npz"
    save_map(path, line_map(5))

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(mapfile.np, "savez", full_disk)
    with pytest.raises(MapFileError, match=r"map.npz: cannot write: .*No space left") as e:
        save_map(path, line_map(9))
    assert e.value.path == str(path)
    monkeypatch.undo()
    assert len(load_map(path)) == 5
    assert [p.name for p in tmp_path.iterdir()] == ["map.npz"]


def test_a_missing_directory_is_said(tmp_path):
    with pytest.raises(MapFileError, match="cannot create a temporary file in"):
        save_map(tmp_path / "no" / "such" / "map.npz", line_map(3))


_WRITER = textwrap.dedent("""
    import sys
    from groundstation.app.mapfile import save_map
    from groundstation.method.dmap import DisturbanceMap
    path = sys.argv[1]
    m = DisturbanceMap()
    i = 0
    while True:
        for _ in range(50):  # one second of samples between refreshes, as a flight would
            m.append(i * 0.02, [0.0, 0.002 * i, -1.0], [0.0, 0.1, 0.0], [1e-3 * i, 0.0, 0.0], [0.0, 0.0, 1e-6 * i])
            i += 1
        sys.stdout.write("s")
        sys.stdout.flush()
        save_map(path, m, {"samples": len(m)})
""")


def test_refresh_killed_at_random_moments_never_leaves_a_broken_file(tmp_path):
    path = tmp_path / "map.npz"
    for _ in kill_during_writes(_WRITER, path, trials=6, max_writes=25, seed=11):
        m = load_map(path)  # must not raise
        n = len(m)
        assert n % 50 == 0 and n >= 50
        assert m.meta == {"samples": n}
        i = np.arange(n)
        assert np.allclose(m.t_s, i * 0.02)
        assert np.allclose(m.pos_ned_m[:, 1], 0.002 * i)
        assert np.allclose(m.force_ned_n[:, 0], 1e-3 * i)
    # temporaries of killed writers are dot-files beside the map, never the map itself
    assert all(p.name == "map.npz" or p.name.startswith(".map.npz.") for p in tmp_path.iterdir())


_NO_IO_MODULES = {"os", "io", "tempfile", "zipfile", "json", "pathlib", "shutil"}


@pytest.mark.parametrize("path", sorted((ROOT / "groundstation" / "method").glob("*.py")), ids=lambda p: p.name)
def test_the_method_package_does_no_file_io(path):
    """Pure math (STYLE 5): no module of the method imports what file I/O needs, or calls open()."""
    tree = ast.parse(path.read_text())
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imported.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            imported.add(node.module.split(".")[0])
    assert imported & _NO_IO_MODULES == set()
    calls = {n.func.id for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)}
    assert "open" not in calls
