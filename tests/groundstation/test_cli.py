"""The ``gcs`` command line: argument checks and exit codes of ``gcs experiment`` before any flight."""

from __future__ import annotations

from pathlib import Path

import pytest

from groundstation.app import cli

REPO = Path(__file__).resolve().parents[2]
JET_MISSION = REPO / "missions" / "jet_roundtrip.yaml"


def test_cli_requires_sitl(capsys):
    assert cli.main(["experiment", str(JET_MISSION)]) == 2
    assert "gcs experiment: --sitl is required" in capsys.readouterr().err


@pytest.mark.parametrize("args, message", [
    (["--variants", "map,fast"], "unknown variant 'fast' in 'map,fast': each must be one of pd, baseline, map, oracle"),
    (["--variants", ","], "each variant must be one of pd, baseline, map, oracle, got ','"),
    (["--variants", "map,map"], "a variant is repeated"),
    (["--repeats", "0"], "must be >= 1, got 0"),
    (["--repeats", "two"], "must be an integer"),
])
def test_cli_bad_options_exit_2(capsys, args, message):
    assert cli.main(["experiment", str(JET_MISSION), "--sitl"] + args) == 2
    assert message in capsys.readouterr().err


def test_cli_bad_mission_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nroute: {a_ned_m: [0, 0, -1], b_ned_m: [0, 1, -1]}\nreturn: {speed_m_s: -1}\n")
    assert cli.main(["experiment", str(bad), "--sitl"]) == 2
    assert f"{bad}: return.speed_m_s: must be > 0" in capsys.readouterr().err


SHORT_MISSION = REPO / "missions" / "short_jet.yaml"


@pytest.mark.parametrize("content, problem", [
    (None, "cannot read the signing key (No such file or directory)"),
    (b"abcd", "not a signing key: it holds 4 bytes, neither 64 hexadecimal characters nor 32 raw bytes"),
])
def test_a_bad_signing_key_file_is_bad_input_naming_the_option_and_the_file(tmp_path, capsys, content, problem):
    key = tmp_path / "key.hex"
    if content is not None:
        key.write_bytes(content)
    out = tmp_path / "run"
    assert cli.main(["fly", str(SHORT_MISSION), "--sitl", "--signing-key-file", str(key), "--out", str(out)]) == 2
    assert f"gcs fly: --signing-key-file: {key}: {problem}" in capsys.readouterr().err
    assert not out.exists()  # refused before anything was started or written


def test_a_bad_signing_key_in_the_mission_is_bad_input_naming_the_mission_and_the_key(tmp_path, capsys):
    key = tmp_path / "key.hex"
    key.write_text("0123")
    mission = tmp_path / "signed.yaml"
    mission.write_text(SHORT_MISSION.read_text() + "\nsigning_key_file: key.hex\n")
    for command in (["fly", str(mission), "--sitl"], ["experiment", str(mission), "--sitl"]):
        assert cli.main(command + ["--out", str(tmp_path / "run")]) == 2
        assert f"{mission}: signing_key_file: {key}: not a signing key: it holds 4 bytes" in capsys.readouterr().err


@pytest.mark.parametrize("command", ["fly", "experiment"])
def test_a_used_out_dir_is_refused_before_anything_starts(tmp_path, capsys, command):
    out = tmp_path / "old"
    out.mkdir()
    (out / "report.json").write_text("{}")
    assert cli.main([command, str(SHORT_MISSION), "--sitl", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"gcs {command}: {out}: not empty (holds report.json)" in err and "--overwrite" in err
    assert [p.name for p in out.iterdir()] == ["report.json"]


def test_overwrite_needs_out(capsys):
    assert cli.main(["fly", str(SHORT_MISSION), "--sitl", "--overwrite"]) == 2
    assert "--overwrite: only with --out" in capsys.readouterr().err


@pytest.mark.parametrize("command", [["report"], ["map", "show"], ["fly"], ["experiment"]])
def test_every_command_says_what_it_does_in_its_help(capsys, command):
    assert cli.main(command + ["--help"]) == 0
    out = " ".join(capsys.readouterr().out.split())
    usage, _, rest = out.partition("positional arguments")
    assert len(usage.split(" ", 1)[1]) > 80  # a description after the usage line, not only the usage
