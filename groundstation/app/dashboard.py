"""What the terminal shows during a flight: a live ``rich`` dashboard on a TTY, plain lines elsewhere.

The flight loop publishes one :class:`~groundstation.app.status.FlightStatus` per 50 Hz tick
through ``Display.update(status)``, which only stores the reference (O(1), no formatting, no
I/O), so a display can never slow the control loop. Everything else happens in the display's
own thread:

- :class:`LiveDashboard` uses ``rich.live.Live`` with its own refresh thread
  (``REFRESH_HZ`` = 10 frames per second, the issue's minimum) that renders the latest
  snapshot with :func:`render`.
- :class:`PlainProgress` (pipes, CI, ``--no-dashboard``) prints one line per phase change and a
  status line every ``STATUS_EVERY_S`` of vehicle time, from a writer thread.

``render(status)`` is a pure function of the snapshot so tests (and the user guide) can render
it into a recording console. Missing data (``None``: no true force, no map yet, no link yet)
shows as a dash or a short note, never as an error.
"""

from __future__ import annotations

import collections
import math
import threading
import time
from typing import Protocol, Sequence

from rich import box
from rich.console import Console, Group, RenderableType
from rich.live import Live
from rich.panel import Panel
from rich.text import Text

from groundstation.app.runlog import LEGS
from groundstation.app.status import PHASES, FlightStatus, LinkHealth

REFRESH_HZ = 10.0
"""Live dashboard frames per second (the issue asks for at least 10)."""

STATUS_EVERY_S = 5.0
"""Vehicle-time seconds between two status lines of :class:`PlainProgress`."""

PLAIN_POLL_S = 0.1
"""Wall-clock seconds between two wake-ups of PlainProgress's writer thread."""

HEARTBEAT_STALE_S = 1.5
"""Heartbeat age (s) above which the link is shown as stale: 1.5 periods of PX4's 1 Hz HEARTBEAT."""

STATUS_STALE_S = 1.0
"""Wall-clock seconds without a new snapshot after which the dashboard says the loop is quiet."""

SHOWN_STATUSTEXTS = 5
"""How many of the most recent STATUSTEXT lines the dashboard shows."""

BAR_WIDTH = 36
"""Progress bar width in characters."""

DASHBOARD_WIDTH = 84
"""Panel width in characters (fits the rate list of a PX4 stream set in two lines)."""

_DASH = "—"
_AXES = ("N", "E", "D")


class Display(Protocol):
    """What the flight loop talks to (both displays implement it)."""

    def start(self) -> None: ...

    def update(self, status: FlightStatus) -> None: ...

    def stop(self, final: FlightStatus | None = None) -> None: ...


def make_display(enabled: bool, console: Console | None = None) -> "LiveDashboard | PlainProgress":
    """The live dashboard when ``enabled`` and ``console`` is a terminal, plain progress otherwise.

    ``console`` defaults to a new ``rich`` console on stdout.
    """
    console = console if console is not None else Console()
    if enabled and console.is_terminal and not console.is_dumb_terminal:
        return LiveDashboard(console)
    return PlainProgress(console)


# --------------------------------------------------------------------------- formatting helpers


def _num(x: float | None, fmt: str = "+.3f") -> str:
    if x is None or not math.isfinite(x):
        return _DASH
    return format(x, fmt)


def _norm(v: Sequence[float] | None) -> float | None:
    if v is None:
        return None
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


def _vec_cells(v: Sequence[float] | None, fmt: str = "+.3f") -> list[str]:
    if v is None:
        return [_DASH, _DASH, _DASH]
    return [format(x, fmt) for x in v]


def error_of(status: FlightStatus) -> float | None:
    """|p - p_ref| (m): the snapshot's ``error_m``, or computed from position and reference."""
    if status.error_m is not None:
        return status.error_m
    if status.pos_ned_m is None or status.ref_ned_m is None:
        return None
    return _norm(tuple(p - r for p, r in zip(status.pos_ned_m, status.ref_ned_m)))


def _error_style(error_m: float | None, limit_m: float | None) -> str:
    if error_m is None or limit_m is None or limit_m <= 0:
        return "bold"
    if error_m >= 0.8 * limit_m:
        return "bold red"
    if error_m >= 0.5 * limit_m:
        return "bold yellow"
    return "bold green"


def _fmt_duration(s: float) -> str:
    if s < 0:
        s = 0.0
    if s >= 60.0:
        return f"{int(s // 60)}:{s % 60:04.1f}"
    return f"{s:.1f} s"


def leg_summary(status: FlightStatus) -> str:
    """One line with each leg's RMSE and maximum error so far, e.g. for the end of a flight."""
    parts = []
    for leg in LEGS:
        if leg in status.leg_rmse_m:
            mx = status.leg_max_error_m.get(leg)
            parts.append(f"{leg} RMSE {status.leg_rmse_m[leg]:.3f} m (max {_num(mx, '.3f')} m)")
        else:
            parts.append(f"{leg} not flown")
    return ", ".join(parts)


def summary_lines(final: FlightStatus) -> list[str]:
    """The end-of-flight line(s) both displays print."""
    if final.phase == "aborted" or final.abort_reason:
        head = f"Flight ABORTED at t {final.t_s:.2f} s: {final.abort_reason or 'no reason given'}"
    else:
        head = f"Flight {final.phase} at t {final.t_s:.2f} s"
    lines = [f"{head}; {leg_summary(final)}"]
    if final.run_dir:
        lines.append(f"Run directory: {final.run_dir}")
    return lines


# --------------------------------------------------------------------------- the live frame
#
# The frame is a stack of ``Text`` lines in fixed-width columns inside one panel, 80 columns
# wide: plain Text is several times cheaper for rich to lay out than nested tables, and the
# render runs in a thread that shares the interpreter with the 50 Hz loop (bench/dashboard_jitter.py).

_LABEL_W = 16
_CELL_W = 9
_COLUMN_HEAD = Text(" " * _LABEL_W + "".join(f"{a:>{_CELL_W}}" for a in _AXES) + f"{'|·|':>{_CELL_W}}", style="dim")


def _bar(fraction: float, width: int = BAR_WIDTH) -> Text:
    fraction = min(max(fraction, 0.0), 1.0)
    full = int(fraction * width)
    t = Text("━" * full, style="green" if fraction >= 1.0 else "magenta")
    t.append("━" * (width - full), style="grey23")
    return t


def _header(status: FlightStatus, stale_s: float | None) -> Text:
    t = Text()
    t.append("windback ", style="bold cyan")
    t.append(status.mission or "(mission)", style="bold")
    if status.return_mode:
        t.append(" · return ")
        t.append(status.return_mode, style="bold magenta")
    t.append(f" · t {status.t_s:.2f} s ", style="bold")
    if stale_s is not None and stale_s >= STATUS_STALE_S:
        t.append(f" no update for {stale_s:.1f} s ", style="bold red")
    return t


_phase_cache: dict[str, Text] = {}


def _phase_line(phase: str) -> Text:
    cached = _phase_cache.get(phase)
    if cached is not None:
        return cached
    t = Text(f"{'phase':<{_LABEL_W - 7}}")
    idx = PHASES.index(phase) if phase in PHASES else (len(PHASES) if phase == "done" else -1)
    for i, name in enumerate(PHASES):
        if phase == "aborted":
            style, mark = "dim", ""
        elif i < idx:
            style, mark = "green", "✓"
        elif i == idx:
            style, mark = "bold reverse yellow", ""
        else:
            style, mark = "dim", ""
        t.append(f"{mark}{name}" if not mark else f"{mark} {name}", style=style)
        if i < len(PHASES) - 1:
            t.append(" › ", style="dim")
    if phase not in PHASES:
        t.append("   ")
        t.append(phase, style="bold red" if phase == "aborted" else "bold")
    _phase_cache[phase] = t
    return t


def _progress_line(label: str, t_s: float, start_s: float, end_s: float) -> Text:
    t = Text(f"{label:<{_LABEL_W - 7}}")
    span = end_s - start_s
    if span <= 0:
        t.append(_DASH)
        return t
    done = min(max(t_s - start_s, 0.0), span)
    t.append_text(_bar(done / span))
    t.append(f" {100.0 * done / span:3.0f}%  {_fmt_duration(span - done)} left of {_fmt_duration(span)}")
    return t


def _vec_line(label: str, vec: Sequence[float] | None, missing: str, unit: str, norm_style: str = "",
              norm: float | None = None, show_norm: bool = True) -> Text:
    t = Text(f"{label:<{_LABEL_W}}")
    if vec is None:
        t.append(missing, style="dim")
        return t
    t.append("".join(f"{x:>+{_CELL_W}.3f}" for x in vec))
    if show_norm:
        n = _norm(vec) if norm is None else norm
        t.append(f"{_num(n, '.3f'):>{_CELL_W}}", style=norm_style)
    else:
        t.append(" " * _CELL_W)
    t.append(f" {unit}", style="dim")
    return t


def _tracking_lines(status: FlightStatus) -> list[Text]:
    err = None
    if status.pos_ned_m is not None and status.ref_ned_m is not None:
        err = tuple(p - r for p, r in zip(status.pos_ned_m, status.ref_ned_m))
    error_m = error_of(status)
    error = _vec_line("error", err, "no position yet", "m", _error_style(error_m, status.max_tracking_error_m),
                      norm=error_m)
    if status.max_tracking_error_m is not None and err is not None:
        error.append(f"  limit {status.max_tracking_error_m:.2f} m", style="dim")
    rmse = Text(f"{'RMSE':<{_LABEL_W}}")
    for i, leg in enumerate(LEGS):
        if i:
            rmse.append("   ")
        rmse.append(f"{leg} ", style="bold" if leg == status.phase else "")
        rmse.append(f"{_num(status.leg_rmse_m.get(leg), '.3f')} m", style="bold")
        rmse.append(f" (max {_num(status.leg_max_error_m.get(leg), '.3f')})", style="dim")
    return [
        _vec_line("position", status.pos_ned_m, "no position yet", "m", show_norm=False),
        _vec_line("reference", status.ref_ned_m, "no reference yet", "m", show_norm=False),
        error,
        rmse,
    ]


def _force_lines(status: FlightStatus) -> list[Text]:
    rows = [
        _vec_line("fd estimate", status.fd_est_ned_n, "no estimate yet", "N  live (eq. 7)"),
        _vec_line("fd fed forward", status.fd_ff_ned_n, "none: nothing fed forward", "N  recorded (map)"),
        _vec_line("fd true", status.fd_true_ned_n, "not sent by the vehicle (TRUE_FD)", "N  simulator truth"),
    ]
    t = Text(f"{'thrust':<{_LABEL_W}}")
    t.append(f"{_num(status.thrust_n, '.2f')} N", style="bold")
    if status.thrust_norm is not None:
        t.append(f" ({100.0 * status.thrust_norm:.0f} % of max)")
    t.append("   tilt ")
    t.append(f"{_num(status.tilt_deg, '.1f')}°", style="bold")
    t.append("   map ")
    if status.map_samples > 0:
        t.append(f"{status.map_samples} samples", style="bold")
    else:
        t.append("no map yet", style="dim")
    rows.append(t)
    return rows


def _link_lines(link: LinkHealth) -> list[Text]:
    head = Text(f"{'link':<{_LABEL_W}}")
    if link.connected:
        head.append("connected", style="bold green")
    else:
        head.append("no link yet" if link.packets_received == 0 else "DISCONNECTED", style="bold red")
    head.append("  ")
    head.append("ARMED" if link.armed else "disarmed", style="bold red" if link.armed else "dim")
    head.append("  ")
    head.append(link.mode or "mode " + _DASH, style="bold")
    head.append("  heartbeat ")
    age = link.heartbeat_age_s
    if age is None:
        head.append("none yet", style="dim")
    else:
        head.append(f"{age:.1f} s ago", style="bold red" if age > HEARTBEAT_STALE_S else "green")
    total = link.packets_received + link.packets_lost
    loss_pct = 100.0 * link.packets_lost / total if total else 0.0
    lost = Text(f"{'':<{_LABEL_W}}lost ")
    lost.append(f"{link.packets_lost}", style="bold yellow" if link.packets_lost else "bold")
    lost.append(f" of {total} packets ({loss_pct:.2f} %)")
    rates = Text(f"{'rates (Hz)':<{_LABEL_W}}")
    if link.msg_rates_hz:
        # By name, not by rate, so the list does not reshuffle as rates fluctuate; a no-break space
        # keeps each name with its rate when the line wraps.
        rates.append("  ".join(f"{name}\u00a0{hz:.0f}" if hz >= 9.95 else f"{name}\u00a0{hz:.1f}"
                               for name, hz in sorted(link.msg_rates_hz.items())))
    else:
        rates.append("no messages yet", style="dim")
    return [head, lost, rates]


def _message_lines(status: FlightStatus) -> list[Text]:
    lines: list[Text] = []
    for w in status.warnings:
        lines.append(Text(f"⚠ {w}", style="bold yellow"))
    if status.abort_reason:
        lines.append(Text(f"✖ abort: {status.abort_reason}", style="bold red"))
    for s in status.statustexts[-SHOWN_STATUSTEXTS:]:
        lines.append(Text.assemble(("vehicle  ", "dim"), s))
    if not lines:
        lines.append(Text("no safety warnings, no STATUSTEXT from the vehicle", style="dim"))
    return lines


def render(status: FlightStatus, stale_s: float | None = None) -> RenderableType:
    """The dashboard frame for one snapshot (pure: no clock, no I/O).

    ``stale_s`` is the wall-clock time since the snapshot was published, if the caller knows it;
    at ``STATUS_STALE_S`` or more the header says the loop has gone quiet.
    """
    lines: list[Text] = [_phase_line(status.phase)]
    if status.mission_duration_s > 0:
        lines.append(_progress_line("mission", status.t_s, 0.0, status.mission_duration_s))
    else:
        lines.append(Text(f"{'mission':<{_LABEL_W - 7}}{_DASH} no plan yet", style="dim"))
    window = status.phase_window(status.phase)
    if window is not None:
        lines.append(_progress_line(status.phase, status.t_s, window[0], window[1]))
    else:
        lines.append(Text(f"{status.phase:<{_LABEL_W - 7}}{_DASH}", style="dim"))
    lines.append(_COLUMN_HEAD)
    lines.extend(_tracking_lines(status))
    lines.extend(_force_lines(status))
    lines.extend(_link_lines(status.link))
    lines.extend(_message_lines(status))
    subtitle = Text(f" writing {status.run_dir} ", style="dim") if status.run_dir else None
    return Panel(Group(*lines), title=_header(status, stale_s), title_align="left", subtitle=subtitle,
                 subtitle_align="left", box=box.ROUNDED, padding=(0, 1), width=DASHBOARD_WIDTH)


# --------------------------------------------------------------------------- displays


class LiveDashboard:
    """Live ``rich`` view, refreshed ``refresh_hz`` times a second by ``rich.live.Live``'s thread.

    ``update`` only stores the reference; the frame is rendered in Live's refresh thread from the
    latest snapshot. Output printed to stdout/stderr while it runs appears above the view (Live
    redirects it); printing takes the console lock, so the flight loop should not print every tick.
    """

    def __init__(self, console: Console, refresh_hz: float = REFRESH_HZ):
        self.console = console
        self.refresh_hz = refresh_hz
        self._latest: FlightStatus | None = None
        self._seen: FlightStatus | None = None
        self._seen_wall_s = 0.0
        self._live: Live | None = None
        self.frames_rendered = 0

    def start(self) -> None:
        if self._live is not None:
            return
        self._live = Live(console=self.console, get_renderable=self._frame,
                          refresh_per_second=self.refresh_hz, transient=False)
        self._live.start(refresh=True)

    def update(self, status: FlightStatus) -> None:
        self._latest = status

    def stop(self, final: FlightStatus | None = None) -> None:
        if final is not None:
            self._latest = final
        if self._live is not None:
            self._live.stop()  # renders one last frame from the latest snapshot
            self._live = None
        if final is not None:
            for line in summary_lines(final):
                self.console.print(line, soft_wrap=True, highlight=False, markup=False)

    def _frame(self) -> RenderableType:
        """Called by Live's refresh thread: render the latest snapshot."""
        status = self._latest
        if status is None:
            return Text("windback: waiting for the first control tick …", style="dim")
        now = time.monotonic()
        if status is not self._seen:
            self._seen = status
            self._seen_wall_s = now
        self.frames_rendered += 1
        try:
            return render(status, stale_s=now - self._seen_wall_s)
        except Exception as exc:  # a display bug must not take down the view or the flight
            return Text(f"dashboard cannot render this snapshot: {exc!r}", style="bold red")


def status_line(status: FlightStatus) -> str:
    """PlainProgress's periodic line: time, phase, error, running RMSE of the leg, |fd|, map size."""
    leg = status.phase if status.phase in LEGS else None
    parts = [f"t {status.t_s:8.2f} s", f"{status.phase:<8}", f"err {_num(error_of(status), '.3f')} m"]
    if leg is not None:
        parts.append(f"rmse {_num(status.leg_rmse_m.get(leg), '.3f')} m")
    parts.append(f"|fd| {_num(_norm(status.fd_est_ned_n), '.3f')} N")
    if status.fd_ff_ned_n is not None:
        parts.append(f"|ff| {_num(_norm(status.fd_ff_ned_n), '.3f')} N")
    parts.append(f"map {status.map_samples}")
    return "  ".join(parts)


def phase_line(status: FlightStatus) -> str:
    """PlainProgress's line when the phase changes."""
    window = status.phase_window(status.phase)
    plan = f" (planned {window[0]:.1f}-{window[1]:.1f} s)" if window is not None else ""
    return f"t {status.t_s:8.2f} s  phase {status.phase}{plan}"


class PlainProgress:
    """Plain lines for pipes, CI and ``--no-dashboard``.

    ``update`` stores the reference and, on a phase change or every ``status_every_s`` of vehicle
    time, appends it to a queue (O(1), no formatting); a writer thread (or ``stop``) formats and
    prints. New safety warnings and STATUSTEXT lines are printed once each.
    """

    def __init__(self, console: Console, status_every_s: float = STATUS_EVERY_S):
        self.console = console
        self.status_every_s = status_every_s
        self._latest: FlightStatus | None = None
        self._last_phase: str | None = None
        self._next_status_t_s = -math.inf
        self._queue: collections.deque[tuple[str, FlightStatus]] = collections.deque()
        self._printed_msgs: collections.deque[str] = collections.deque(maxlen=64)
        self._msg_source: tuple[tuple[str, ...], tuple[str, ...]] | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()  # one drainer at a time

    def start(self) -> None:
        if self._thread is not None:
            return
        self._thread = threading.Thread(target=self._run, name="plain-progress", daemon=True)
        self._thread.start()

    def update(self, status: FlightStatus) -> None:
        self._latest = status
        if status.phase != self._last_phase:
            self._last_phase = status.phase
            self._next_status_t_s = status.t_s + self.status_every_s
            self._queue.append(("phase", status))
        elif status.t_s >= self._next_status_t_s:
            self._next_status_t_s = status.t_s + self.status_every_s
            self._queue.append(("status", status))

    def stop(self, final: FlightStatus | None = None) -> None:
        if self._thread is not None:
            self._stop.set()
            self._thread.join(timeout=5.0)
            self._thread = None
        if final is not None:
            self.update(final)
        self._drain()
        if final is not None:
            for line in summary_lines(final):
                self._print(line)

    def _run(self) -> None:
        while not self._stop.wait(PLAIN_POLL_S):
            self._drain()

    def _print(self, line: str) -> None:
        self.console.print(line, soft_wrap=True, highlight=False, markup=False)

    def _drain(self) -> None:
        with self._lock:
            while self._queue:
                kind, status = self._queue.popleft()
                self._print(phase_line(status) if kind == "phase" else status_line(status))
            latest = self._latest
            if latest is not None:
                self._print_new_messages(latest)

    def _print_new_messages(self, status: FlightStatus) -> None:
        source = (status.warnings, status.statustexts)
        if source == self._msg_source:
            return
        self._msg_source = source
        for prefix, msgs in (("warning", status.warnings), ("vehicle", status.statustexts)):
            for m in msgs:
                key = f"{prefix}: {m}"
                if key not in self._printed_msgs:
                    self._printed_msgs.append(key)
                    self._print(f"t {status.t_s:8.2f} s  {key}")
