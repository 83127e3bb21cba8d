"""``make demo`` on a fresh machine says what it is doing before each long, quiet step
(``make -n``: the commands are listed, nothing is run)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.skipif(shutil.which("make") is None, reason="no make on this machine")
def test_make_demo_announces_the_install_and_the_flight_before_each(tmp_path):
    venv = tmp_path / "fresh-venv"  # does not exist: make plans the whole fresh-machine path
    out = subprocess.run(["make", "-n", "-C", str(ROOT), f"VENV={venv}", "demo"], capture_output=True, text=True,
                         timeout=60, check=True).stdout.splitlines()
    lines = [line for line in out if not line.startswith("make")]

    def first(word: str) -> int:
        return next(i for i, line in enumerate(lines) if word in line)

    assert lines[first("-m venv") - 1].startswith("echo") and "virtual environment" in lines[first("-m venv") - 1]
    before_pip = lines[first("pip install") - 1]
    assert before_pip.startswith("echo") and "installing windback" in before_pip
    before_fly = lines[first("gcs fly") - 1]
    assert before_fly.startswith("echo") and "flying missions/jet_roundtrip.yaml" in before_fly
