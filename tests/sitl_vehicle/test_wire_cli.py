"""The sitl command line: value parsing and exit 2 on bad input (in-process, before any socket)."""

from __future__ import annotations

import pytest

from sitl_vehicle.wire.cli import main, parse_home, parse_spawn, read_signing_key
from sitl_vehicle.wire.errors import CliValueError, SigningKeyError


def test_spawn_and_home_parse_and_name_the_option():
    assert parse_spawn("1,-2") == (1.0, -2.0, 0.0)
    assert parse_spawn("1,-2,-0.5") == (1.0, -2.0, -0.5)
    home = parse_home("47.397742,8.545594,488")
    assert (home.lat_deg, home.lon_deg, home.alt_m) == (47.397742, 8.545594, 488.0)
    for text in ("1", "1,2,3,4", "a,b", "nan,0"):
        with pytest.raises(CliValueError, match="--spawn"):
            parse_spawn(text)
    with pytest.raises(CliValueError, match="latitude"):
        parse_home("91,0,0")
    with pytest.raises(CliValueError, match="longitude"):
        parse_home("0,181,0")


def test_signing_key_file_raw_or_hex(tmp_path):
    key = bytes(range(32))
    raw = tmp_path / "raw.key"
    raw.write_bytes(key)
    hexed = tmp_path / "hex.key"
    hexed.write_text(key.hex().upper() + "\n")
    assert read_signing_key(str(raw)) == key
    assert read_signing_key(str(hexed)) == key
    short = tmp_path / "short.key"
    short.write_text("abcd")
    for path in (short, tmp_path / "missing.key"):
        with pytest.raises(SigningKeyError, match="signing key"):
            read_signing_key(str(path))


@pytest.mark.parametrize("args, word", [
    (["--world", "no_such_world"], "no_such_world"),
    (["--spawn", "1"], "--spawn"),
    (["--home", "91,0,0"], "latitude"),
    (["--api-url", "tcp:1.2.3.4:5"], "scheme"),
    (["--gcs-url", "udpout:127.0.0.1:0"], "outside"),
    (["--signing-key-file", "/nonexistent/key"], "signing key"),
    (["--seed", "-1"], "--seed"),
    (["--parent-pid", "0"], "--parent-pid"),
])
def test_bad_values_exit_2_with_a_message_naming_them(args, word, capsys):
    assert main(args) == 2
    assert word in capsys.readouterr().err


def test_malformed_options_exit_2_from_argparse(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--seed", "x"])
    assert exc.value.code == 2
    assert "--seed" in capsys.readouterr().err


def test_a_spawn_or_home_that_starts_with_a_minus_sign_is_a_value_not_an_option():
    from sitl_vehicle.wire.cli import build_parser, join_number_lists
    argv = join_number_lists(["--spawn", "-0.6,-1.2", "--home", "-33.9,151.2,10", "--seed", "3"])
    args = build_parser().parse_args(argv)
    assert parse_spawn(args.spawn) == (-0.6, -1.2, 0.0)
    assert parse_home(args.home).lat_deg == -33.9
    assert args.seed == 3
    # a plain option after --spawn is left alone (argparse then names the missing value)
    assert join_number_lists(["--spawn", "--lockstep"]) == ["--spawn", "--lockstep"]


def test_a_parent_that_has_exited_is_noticed_and_a_running_one_is_not():
    import os
    import subprocess
    import sys
    import threading

    from sitl_vehicle.wire.cli import parent_gone, watch_parent

    assert not parent_gone(os.getpid(), was_child=False)
    assert not parent_gone(os.getppid(), was_child=True)
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()  # reaped: no such process any more
    assert parent_gone(gone.pid, was_child=False)
    stopped = threading.Event()
    messages = []
    watch_parent(gone.pid, lambda m: (messages.append(m), stopped.set()), poll_s=0.01)
    assert stopped.wait(10.0) and messages == [f"parent process {gone.pid} exited"]


def test_sitl_stops_by_itself_when_its_parent_is_killed(tmp_path):
    """A parent killed with SIGKILL cannot stop its sitl: the sitl notices and stops as on SIGTERM."""
    import os
    import signal
    import subprocess
    import sys
    import time

    log = tmp_path / "sitl.log"
    # the parent starts sitl (its own pid as --parent-pid), says the child's pid, and waits to be killed
    parent_code = (
        "import os, subprocess, sys, time\n"
        f"log = open({str(log)!r}, 'w')\n"
        "p = subprocess.Popen([sys.executable, '-m', 'sitl_vehicle.wire.cli', '--lockstep', '--gcs-url', 'none',\n"
        "                      '--api-url', 'udpout:127.0.0.1:9', '--parent-pid', str(os.getpid())],\n"
        "                     stdout=log, stderr=subprocess.STDOUT)\n"
        "print(p.pid, flush=True)\n"
        "time.sleep(120)\n")
    parent = subprocess.Popen([sys.executable, "-c", parent_code], stdout=subprocess.PIPE, text=True)
    try:
        sitl_pid = int(parent.stdout.readline())
        deadline = time.monotonic() + 60.0
        while "sitl ready" not in log.read_text() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert "sitl ready" in log.read_text(), log.read_text()
        parent.send_signal(signal.SIGKILL)
        parent.wait()
        deadline = time.monotonic() + 30.0
        while "sitl stopped" not in log.read_text() and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        if parent.poll() is None:
            parent.kill()
    text = log.read_text()
    if "sitl stopped" not in text:  # the test failed: do not leave the vehicle running
        os.kill(sitl_pid, signal.SIGKILL)
    assert f"parent process {parent.pid} exited: stopping" in text and "sitl stopped" in text, text


def test_help_lists_every_packaged_world(capsys):
    from sitl_vehicle.physics.wind import world_names

    with pytest.raises(SystemExit):
        main(["--help"])
    text = " ".join(capsys.readouterr().out.split())
    names = world_names()
    assert "dryden" in names and "…" not in text and "..." not in text
    assert f"a packaged name ({', '.join(names)})" in text
