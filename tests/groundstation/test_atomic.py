"""The one atomic-write helper: unique temporaries, permissions of a plain file, nothing left behind
on an exception, the directory fsync'ed after the rename, concurrent writers and a writer killed
by SIGKILL, and every whole-file write of the app going through it."""

import ast
import json
import os
import textwrap
import threading
from pathlib import Path

import pytest

from groundstation.app import atomic
from killed_writer import kill_during_writes
from groundstation.app.atomic import (AtomicWriteError, write_atomic, write_bytes_atomic, write_json_atomic,
                                      write_text_atomic)

ROOT = Path(__file__).resolve().parents[2]


def names(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir())


def test_bytes_text_and_json_are_written_whole(tmp_path):
    write_bytes_atomic(tmp_path / "b.bin", b"\x00\x01")
    write_text_atomic(tmp_path / "t.txt", "a\nü\n")
    write_json_atomic(tmp_path / "j.json", {"x": 1.5, "nan": float("nan"), "legs": {}})
    assert (tmp_path / "b.bin").read_bytes() == b"\x00\x01"
    assert (tmp_path / "t.txt").read_bytes() == "a\nü\n".encode()
    # the layout report.json and experiment.json have always had: json.dump(indent=2) and a newline
    assert (tmp_path / "j.json").read_text() == json.dumps({"x": 1.5, "nan": float("nan"), "legs": {}}, indent=2) + "\n"
    assert names(tmp_path) == ["b.bin", "j.json", "t.txt"]


def test_a_new_file_replaces_the_old_one(tmp_path):
    path = tmp_path / "report.json"
    write_json_atomic(path, {"v": 1})
    write_json_atomic(path, {"v": 2})
    assert json.loads(path.read_text()) == {"v": 2}
    assert names(tmp_path) == ["report.json"]


@pytest.mark.parametrize("umask", [0o022, 0o027, 0o002])
def test_permissions_are_those_of_a_plain_file_not_0600(tmp_path, umask):
    old = os.umask(umask)
    try:
        (tmp_path / "plain").write_bytes(b"")
        write_bytes_atomic(tmp_path / "atomic", b"x")
    finally:
        os.umask(old)
    mode = (tmp_path / "atomic").stat().st_mode & 0o777
    assert mode == (tmp_path / "plain").stat().st_mode & 0o777 == 0o666 & ~umask
    assert mode != 0o600


def test_an_exception_while_writing_leaves_the_old_file_and_no_temporary(tmp_path):
    path = tmp_path / "experiment.json"
    write_text_atomic(path, "old\n")

    def half_then_fail(f):
        f.write(b"new, but only ha")
        raise ValueError("figures cannot be computed")

    with pytest.raises(ValueError, match="figures cannot be computed"):  # propagates unchanged
        write_atomic(path, half_then_fail)
    assert path.read_text() == "old\n"
    assert names(tmp_path) == ["experiment.json"]


def test_an_interrupt_while_writing_leaves_no_temporary(tmp_path):
    def interrupted(f):
        f.write(b"x")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_atomic(tmp_path / "plot.png", interrupted)
    assert names(tmp_path) == []


def test_an_os_error_names_the_file_and_is_still_an_os_error(tmp_path):
    def full_disk(f):
        raise OSError(28, "No space left on device")

    with pytest.raises(AtomicWriteError, match=r"report.json: cannot write: .*No space left") as e:
        write_atomic(tmp_path / "report.json", full_disk)
    assert isinstance(e.value, OSError) and e.value.path == str(tmp_path / "report.json")
    assert names(tmp_path) == []
    with pytest.raises(OSError, match="cannot create a temporary file in"):
        write_bytes_atomic(tmp_path / "missing" / "report.json", b"{}")


def test_a_value_json_cannot_hold_fails_before_the_file_is_touched(tmp_path):
    with pytest.raises(TypeError):
        write_json_atomic(tmp_path / "report.json", {"bad": object()})
    assert names(tmp_path) == []


def test_the_directory_is_fsynced_after_the_rename(tmp_path, monkeypatch):
    seen = []
    monkeypatch.setattr(atomic, "fsync_directory",
                        lambda d: seen.append((Path(d), (tmp_path / "map.npz").read_bytes())))
    write_bytes_atomic(tmp_path / "map.npz", b"new")
    assert seen == [(tmp_path, b"new")]  # once, with the new file already in place


def test_temporaries_are_unique_beside_the_file(tmp_path):
    seen = []

    def look(f):
        seen.extend(n for n in names(tmp_path) if n != "report.json")  # the temporary being written
        f.write(b"x")

    write_atomic(tmp_path / "report.json", look)
    write_atomic(tmp_path / "report.json", look)
    assert len(seen) == 2 and seen[0] != seen[1]
    assert all(n.startswith(".report.json.") and n.endswith(".tmp") for n in seen)


def test_concurrent_writers_and_a_reader_never_see_half_a_file(tmp_path):
    """With a fixed temporary name two writers would write into one file and rename each other's
    half-written data; with unique names each rename brings one whole file."""
    path = tmp_path / "report.json"
    write_json_atomic(path, {"writer": -1, "rows": []})
    errors: list[BaseException] = []
    done = threading.Event()

    def writer(k: int) -> None:
        try:
            for i in range(40):
                write_json_atomic(path, {"writer": k, "i": i, "rows": [k] * (2000 + 97 * i)})
        except BaseException as exc:  # noqa: BLE001 - collected for the assertion
            errors.append(exc)

    def reader() -> None:
        while not done.is_set():
            try:
                data = json.loads(path.read_text())
                assert len(data["rows"]) in (0, 2000 + 97 * data.get("i", 0))
            except BaseException as exc:  # noqa: BLE001
                errors.append(exc)
                return

    threads = [threading.Thread(target=writer, args=(k,)) for k in range(4)]
    r = threading.Thread(target=reader)
    r.start()
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    done.set()
    r.join(timeout=10)
    assert errors == []
    assert names(tmp_path) == ["report.json"]


_WRITER = textwrap.dedent("""
    import sys
    from groundstation.app.atomic import write_json_atomic
    path = sys.argv[1]
    i = 0
    while True:
        i += 1
        sys.stdout.write("s")
        sys.stdout.flush()
        write_json_atomic(path, {"i": i, "rows": list(range(20000 + i))})
""")


def test_a_writer_killed_at_random_moments_never_leaves_a_broken_file(tmp_path):
    path = tmp_path / "report.json"
    for _ in kill_during_writes(_WRITER, path, trials=5, max_writes=20, seed=7):
        data = json.loads(path.read_text())  # must not raise
        assert data["rows"] == list(range(20000 + data["i"]))
    assert all(p.name == "report.json" or p.name.startswith(".report.json.") for p in tmp_path.iterdir())


# --- every whole-file write of the app goes through the helper --------------------------------

STREAMS = {
    ("atomic.py", "AtomicStream.__init__", "mkstemp"): "flight.csv's temporary, appended row by row while flying",
    ("atomic.py", "AtomicStream.commit", "replace"): "flight.csv's rename when the flight is over",
    ("sitl_process.py", "SitlProcess.start", "open"): "the SITL child's output, streamed into its log",
    ("sitl_process.py", "SitlProcess.__init__", "mkstemp"): "the name of that log",
    ("firmware_rig.py", "FirmwareRig._spawn", "open"): "a firmware's or the physics' output, streamed into its log",
    ("atomic.py", "write_atomic", "mkstemp"): "the helper itself",
    ("atomic.py", "write_atomic", "replace"): "the helper itself",
}
"""Writes that are not whole files written at once, and the helper's own calls."""

_MODULE_WRITES = {("os", "replace"), ("os", "rename"), ("tempfile", "mkstemp"), ("np", "save"), ("np", "savez"),
                  ("np", "savez_compressed"), ("json", "dump"), ("pickle", "dump")}
_METHOD_WRITES = {"write_text", "write_bytes", "savefig"}


def _writes(path: Path) -> list[tuple[str, str, int]]:
    """(enclosing class.function, call, line) of every file write in ``path`` that does not happen inside a lambda (the
    ``write_fn`` handed to ``write_atomic``): ``open`` with a writing mode, ``os.replace``,
    ``np.savez``, ``json.dump``, ... and the ``write_text``/``write_bytes``/``savefig`` methods."""
    tree = ast.parse(path.read_text())
    parents = {child: node for node in ast.walk(tree) for child in ast.iter_child_nodes(node)}
    found = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        f = node.func
        if isinstance(f, ast.Name) and f.id == "open":
            mode = node.args[1] if len(node.args) > 1 else next(
                (k.value for k in node.keywords if k.arg == "mode"), None)
            if not (isinstance(mode, ast.Constant) and any(c in mode.value for c in "wax+")):
                continue
            name = "open"
        elif isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name) and (f.value.id, f.attr) in _MODULE_WRITES:
            name = f.attr
        elif isinstance(f, ast.Attribute) and f.attr in _METHOD_WRITES:
            name = f.attr
        else:
            continue
        up, where, in_lambda = parents.get(node), [], False
        while up is not None:
            in_lambda = in_lambda or isinstance(up, ast.Lambda)  # write_atomic(path, lambda f: ...)
            if isinstance(up, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                where.insert(0, up.name)
            up = parents.get(up)
        if not in_lambda:
            found.append((".".join(where), name, node.lineno))
    return sorted(found, key=lambda w: w[2])


@pytest.mark.parametrize("path", sorted((ROOT / "groundstation" / "app").glob("*.py")), ids=lambda p: p.name)
def test_every_whole_file_write_of_the_app_is_atomic(path):
    stray = [w for w in _writes(path) if (path.name, w[0], w[1]) not in STREAMS]
    assert stray == [], f"{path.name} writes a file without groundstation.app.atomic: {stray}"


def test_the_scan_sees_a_plain_write(tmp_path):
    fake = tmp_path / "x.py"
    fake.write_text("import os\nopen(p, 'w').write('x')\nos.replace(a, b)\nfig.savefig(p)\n"
                    "write_atomic(p, lambda f: fig.savefig(f))\nopen(p).read()\nreplace(m, name='x')\n"
                    "Path(p).write_text('x')\njson.dump(d, fh)\n")
    assert [(call, line) for _, call, line in _writes(fake)] == [
        ("open", 2), ("replace", 3), ("savefig", 4), ("write_text", 8), ("dump", 9)]
    fake.write_text("class C:\n    def f(self):\n        open(p, 'a')\n")
    assert _writes(fake) == [("C.f", "open", 3)]
