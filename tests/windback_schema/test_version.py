"""``gcs --version`` and ``sitl --version``: the installed package's version, looked up only when asked."""

from __future__ import annotations

import subprocess
import sys
from importlib.metadata import version

import pytest

from groundstation.app import cli as gcs_cli
from sitl_vehicle.wire import cli as sitl_cli


@pytest.mark.parametrize("main, prog", [(gcs_cli.main, "gcs"), (sitl_cli.main, "sitl")])
def test_version_prints_the_installed_version_and_exits_0(capsys, main, prog):
    try:  # gcs's main returns argparse's exit code, sitl's lets its SystemExit through
        code = main(["--version"])
    except SystemExit as exc:
        code = exc.code
    assert code == 0
    assert capsys.readouterr().out == f"{prog} (windback) {version('windback')}\n"


def test_building_the_command_line_does_not_read_the_package_metadata():
    """Reading the installed metadata costs some 70 ms; every gcs start would pay it."""
    code = ("import sys\nfrom groundstation.app.cli import build_parser\nbuild_parser()\n"
            "from sitl_vehicle.wire.cli import build_parser as b\nb()\n"
            "print('importlib.metadata' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True).stdout
    assert out.strip() == "False"
