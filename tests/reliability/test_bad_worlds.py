"""Bad world files (issue 13, item 6): each one makes ``sitl --world`` and ``gcs fly --sitl --world``
exit 2 with a message naming the file, the key and the problem, before anything flies."""

from __future__ import annotations

import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from sitl_vehicle.wire import cli as sitl_cli
from windback_schema import MAX_YAML_BYTES

ROOT = Path(__file__).resolve().parents[2]
GOOD = """air_density_kg_m3: 1.2
wind:
  - type: jet
    exit_center_ned_m: [0.0, 0.0, -1.0]
    direction_ned: [1.0, 0.0, 0.0]
    exit_diameter_m: 0.1
    exit_speed_m_s: 6.0
    turbulence_intensity: 0.1
"""


def _edit(old: str, new: str) -> str:
    assert old in GOOD
    return GOOD.replace(old, new)


# name: (file content, or a marker for missing/directory/huge; key in the message; problem in the message)
CASES = {
    "unknown_key": (_edit("turbulence_intensity: 0.1", "turbulence_intensity: 0.1\n    speed: 3"),
                    "wind[0].speed", "unknown key"),
    "wrong_type": (_edit("exit_speed_m_s: 6.0", "exit_speed_m_s: fast"), "wind[0].exit_speed_m_s", "must be a number"),
    "negative_diameter": (_edit("exit_diameter_m: 0.1", "exit_diameter_m: -0.1"), "wind[0].exit_diameter_m",
                          "must be > 0"),
    "zero_direction": (_edit("[1.0, 0.0, 0.0]", "[0.0, 0.0, 0.0]"), "wind[0].direction_ned", "unit vector"),
    "nan": (_edit("exit_speed_m_s: 6.0", "exit_speed_m_s: .nan"), "wind[0].exit_speed_m_s", "finite"),
    "unsorted_times": (_edit("turbulence_intensity: 0.1", "turbulence_intensity: 0.1\n    time_profile: "
                             "{kind: ramp, from_s: 5.0, to_s: 2.0, scale_after: 0.5}"),
                       "wind[0].time_profile.to_s", "must be > 5"),
    "empty": ("", "<file>", "is empty"),
    "missing": (None, "<file>", "no such world file"),
    "directory": ("<directory>", "<file>", "is a directory"),
    "huge": ("<huge>", "<file>", f"more than the {MAX_YAML_BYTES}"),
    "not_a_mapping": ("- type: uniform\n  velocity_ned_m_s: [1, 0, 0]\n", "<top level>", "must be a mapping"),
    "jet_in_ground": (_edit("[0.0, 0.0, -1.0]", "[0.0, 0.0, 0.5]"), "wind[0].exit_center_ned_m", "inside the ground"),
    "not_yaml": ("air_density_kg_m3: [1.2\n", "<file>", "not valid YAML"),
    "negative_density": (_edit("air_density_kg_m3: 1.2", "air_density_kg_m3: -1.2"), "air_density_kg_m3", "must be > 0"),
}


def _write(tmp_path: Path, name: str) -> Path:
    content = CASES[name][0]
    path = tmp_path / f"{name}.yaml"
    if content is None:
        return path
    if content == "<directory>":
        path.mkdir()
    elif content == "<huge>":
        entry = "  - {type: uniform, velocity_ned_m_s: [0.1, 0.0, 0.0]}\n"
        path.write_text("air_density_kg_m3: 1.2\nwind:\n" + entry * (MAX_YAML_BYTES // len(entry) + 1))
    else:
        path.write_text(content)
    return path


def _expected(path: Path, name: str) -> tuple[str, str]:
    """The message's start (``FILE: KEY: ``, or ``FILE: `` for a problem of the whole file, whose
    key ``<file>`` is not printed) and the problem it must name."""
    _, key, problem = CASES[name]
    return (f"{path}: " if key == "<file>" else f"{path}: {key}: "), problem


@pytest.mark.parametrize("name", sorted(CASES))
def test_sitl_exits_2_naming_file_key_and_problem(tmp_path, capsys, name):
    path = _write(tmp_path, name)
    code = sitl_cli.main(["--world", str(path), "--api-url", "udpout:127.0.0.1:9", "--gcs-url", "none"])
    err = capsys.readouterr().err
    assert code == sitl_cli.EXIT_BAD_INPUT
    where, problem = _expected(path, name)
    assert where in err and problem in err and "<file>" not in err, err


def test_sitl_names_a_world_that_is_no_packaged_one(capsys):
    code = sitl_cli.main(["--world", "marsjet", "--api-url", "udpout:127.0.0.1:9", "--gcs-url", "none"])
    err = capsys.readouterr().err
    assert code == sitl_cli.EXIT_BAD_INPUT
    assert "marsjet: no such packaged world (packaged worlds: complex, " in err and ".yaml" not in err, err


@pytest.mark.sitl
def test_gcs_fly_exits_2_naming_file_key_and_problem(tmp_path):
    """``gcs`` passes the world to the SITL child, which checks it (groundstation never imports
    sitl_vehicle): the child's message reaches the user and gcs exits 2. The cases run four at a
    time, each a ``gcs`` and a ``sitl`` start (about 2 s each)."""
    exe = Path(sys.executable).with_name("gcs")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "groundstation.app.cli"]

    def run(name: str):
        path = _write(tmp_path, name)
        proc = subprocess.run(cmd + ["fly", "missions/short_jet.yaml", "--sitl", "--lockstep", "--world", str(path),
                                     "--out", str(tmp_path / f"run-{name}"), "--no-dashboard"],
                              cwd=ROOT, capture_output=True, text=True, timeout=120)
        return name, path, proc

    with ThreadPoolExecutor(4) as pool:
        results = list(pool.map(run, sorted(CASES)))
    for name, path, proc in results:
        where, problem = _expected(path, name)
        out = proc.stdout + proc.stderr
        assert proc.returncode == 2, (name, out)
        assert where in out and problem in out, (name, out)
