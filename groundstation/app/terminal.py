"""The ``rich`` console the ``gcs`` commands print through: the terminal's own width on a TTY;
elsewhere (a pipe, a file, CI) no wrapping and no trailing spaces.

rich lays text out for 80 columns when its output is not a terminal, so piped output broke
lines in the middle of phrases, and its tables pad every line to the table's width. A reader
of a log or a ``grep`` wants whole lines: without a terminal, the console is given the width
of ``COLUMNS`` when that is set (the user's choice), else :data:`NO_TERMINAL_WIDTH`, wide
enough that nothing wraps, and writes through :class:`TrimmedLines`, which drops the spaces
rich leaves at the end of a line.
"""

from __future__ import annotations

import io
import os
import sys
from typing import TextIO

from rich.console import Console

NO_TERMINAL_WIDTH = 1000
"""Columns rich lays out for when the output is not a terminal and ``COLUMNS`` is not set:
more than any line ``gcs`` prints, so no line is wrapped (tables take only the width they need)."""


class TrimmedLines(io.TextIOBase):
    """A text stream that writes to ``out`` line by line, each without trailing white space.

    A line is passed on when its newline arrives; ``flush`` passes on what has come of an
    unfinished line as it is (so nothing written is held back), then flushes ``out``.
    """

    def __init__(self, out: TextIO):
        super().__init__()
        self.out = out
        self._partial = ""

    def writable(self) -> bool:
        return True

    def isatty(self) -> bool:
        return False

    def write(self, text: str) -> int:
        lines = (self._partial + text).split("\n")
        self._partial = lines.pop()
        if lines:
            self.out.write("".join(line.rstrip() + "\n" for line in lines))
        return len(text)

    def flush(self) -> None:
        if self._partial:
            self.out.write(self._partial)
            self._partial = ""
        self.out.flush()


def _columns() -> int | None:
    try:
        n = int(os.environ.get("COLUMNS", ""))
    except ValueError:
        return None
    return n if n > 0 else None


def make_console(file: TextIO | None = None) -> Console:
    """The console for a command's output on ``file`` (default: stdout), see the module docstring."""
    file = file if file is not None else sys.stdout
    try:
        is_tty = file.isatty()
    except (AttributeError, ValueError):
        is_tty = False
    if is_tty:
        return Console(file=file)
    return Console(file=TrimmedLines(file), width=_columns() or NO_TERMINAL_WIDTH)
