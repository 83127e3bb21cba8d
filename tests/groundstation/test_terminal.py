"""The commands' console: real width on a terminal; piped, whole lines without trailing spaces."""

from __future__ import annotations

import io

from rich.table import Table

from groundstation.app.terminal import NO_TERMINAL_WIDTH, TrimmedLines, make_console

LONG = ("map: the record is moved to the return's speed with rotor drag 0.122 1/s (vehicle EKF2_MCOEF), "
        "a line well over eighty columns")


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_piped_output_is_not_wrapped_and_has_no_trailing_spaces(monkeypatch):
    monkeypatch.delenv("COLUMNS", raising=False)
    out = io.StringIO()
    console = make_console(out)
    assert console.width == NO_TERMINAL_WIDTH and not console.is_terminal
    console.print(LONG)
    table = Table(title="short · table")
    table.add_column("leg")
    table.add_column("RMSE (m)", justify="right")
    table.add_row("outbound", "0.0081")
    table.add_row("(no leg flown)", "")
    console.print(table)
    lines = out.getvalue().splitlines()
    assert lines[0] == LONG
    assert [line for line in lines if line != line.rstrip()] == []
    assert any("(no leg flown)" in line for line in lines)


def test_columns_is_the_width_when_given_and_a_terminal_keeps_its_own(monkeypatch):
    monkeypatch.setenv("COLUMNS", "120")
    assert make_console(io.StringIO()).width == 120
    assert make_console(_Tty()).is_terminal


def test_an_unfinished_line_is_passed_on_at_flush_not_lost():
    out = io.StringIO()
    trimmed = TrimmedLines(out)
    trimmed.write("a  \nb")
    assert out.getvalue() == "a\n"
    trimmed.flush()
    trimmed.write("c  \n")
    assert out.getvalue() == "a\nbc\n"
