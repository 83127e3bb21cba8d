"""The live dashboard's frame: one :class:`~groundstation.app.status.FlightStatus` laid out in
fixed columns as a ``rich`` renderable (:func:`render`), pure: no clock, no I/O."""

from __future__ import annotations

from typing import Sequence

from rich.cells import cell_len, set_cell_size
from rich.console import Console, ConsoleOptions, RenderableType, RenderResult
from rich.measure import Measurement
from rich.segment import Segment
from rich.style import Style

from groundstation.app.progress import DASH, error_of, fmt_num, vec_norm
from groundstation.app.runlog import LEGS
from groundstation.app.status import PHASES, FlightStatus, LinkHealth

HEARTBEAT_STALE_S = 1.5
"""Heartbeat age (s) above which the link is shown as stale: 1.5 periods of PX4's 1 Hz HEARTBEAT."""

STATUS_STALE_S = 1.0
"""Wall-clock seconds without a new snapshot after which the dashboard says the loop is quiet."""

MIN_SHOWN_RATE_HZ = 0.05
"""Message types received at less than this (Hz) are not listed (they would all read 0.0)."""

SHOWN_STATUSTEXTS = 5
"""How many of the most recent STATUSTEXT lines the dashboard shows."""

BAR_WIDTH = 36
"""Progress bar width in characters."""

DASHBOARD_WIDTH = 84
"""Panel width in characters (fits the rate list of a PX4 stream set in two lines)."""

_AXES = ("N", "E", "D")


def _fmt_duration(s: float) -> str:
    if s < 0:
        s = 0.0
    if s >= 60.0:
        return f"{int(s // 60)}:{s % 60:04.1f}"
    return f"{s:.1f} s"


# The frame is laid out here, not by rich: each line is a list of (text, Style) runs in fixed
# columns, cropped or padded to the panel's inner width, and yielded as Segments. rich's own
# layout (Panel, Table, Text wrapping) costs several milliseconds per frame in pure Python, and
# the frame is drawn by a thread that shares the interpreter lock with the 50 Hz loop: every
# millisecond spent here is a millisecond the loop may wait (bench/dashboard_jitter.py).

_Run = tuple[str, Style | None]
_Line = list[_Run]

_S = Style.parse
BORDER = _S("cyan")
DIM = _S("dim")
BOLD = _S("bold")
GREEN = _S("green")
BOLD_GREEN = _S("bold green")
BOLD_RED = _S("bold red")
BOLD_YELLOW = _S("bold yellow")
CURRENT_PHASE = _S("bold reverse yellow")
BAR_DONE = _S("magenta")
BAR_FULL = _S("green")
BAR_TODO = _S("grey23")
TITLE = _S("bold cyan")
MODE = _S("bold magenta")

_LABEL_W = 16
_SHORT_W = 9
_CELL_W = 9
_COLUMN_HEAD: _Line = [(" " * _LABEL_W + "".join(f"{a:>{_CELL_W}}" for a in _AXES) + f"{'|·|':>{_CELL_W}}", DIM)]


def _label(text: str, width: int = _LABEL_W, style: Style | None = None) -> _Run:
    return (f"{text:<{width}}", style)


def _bar(fraction: float, width: int = BAR_WIDTH, style: Style | None = None) -> _Line:
    fraction = min(max(fraction, 0.0), 1.0)
    full = int(fraction * width)
    done = style or (BAR_FULL if fraction >= 1.0 else BAR_DONE)
    return [("━" * full, done), ("━" * (width - full), BAR_TODO)]


def _title(status: FlightStatus, stale_s: float | None) -> _Line:
    line: _Line = [(" windback ", TITLE), (status.mission or "(mission)", BOLD)]
    if status.return_mode:
        line += [(" · return ", None), (status.return_mode, MODE)]
    line.append((f" · t {status.t_s:.2f} s ", BOLD))
    if stale_s is not None and stale_s >= STATUS_STALE_S:
        line.append((f" no update for {stale_s:.1f} s ", BOLD_RED))
    return line


_phase_cache: dict[str, _Line] = {}


def _phase_line(phase: str) -> _Line:
    cached = _phase_cache.get(phase)
    if cached is not None:
        return cached
    line: _Line = [_label("phase", _SHORT_W)]
    idx = PHASES.index(phase) if phase in PHASES else (len(PHASES) if phase == "done" else -1)
    for i, name in enumerate(PHASES):
        if phase == "aborted" or i > idx:
            line.append((name, DIM))
        elif i < idx:
            line.append((f"✓ {name}", GREEN))
        else:
            line.append((name, CURRENT_PHASE))
        if i < len(PHASES) - 1:
            line.append((" › ", DIM))
    if phase not in PHASES:
        line += [("   ", None), (phase, BOLD_RED if phase == "aborted" else BOLD)]
    _phase_cache[phase] = line
    return line


def _progress_line(label: str, t_s: float, start_s: float, end_s: float) -> _Line:
    line: _Line = [_label(label, _SHORT_W)]
    span = end_s - start_s
    if span <= 0:
        return line + [(DASH, DIM)]
    done = min(max(t_s - start_s, 0.0), span)
    line += _bar(done / span)
    line.append((f" {100.0 * done / span:3.0f}%  {_fmt_duration(span - done)} left of {_fmt_duration(span)}", None))
    return line


def _abort_lines(status: FlightStatus) -> list[_Line]:
    """After an abort: the mission bar stopped where the abort came, and the abort landing's
    own bar, the height descended so far of the height at the abort."""
    t_abort = status.abort_t_s
    mission: _Line = [_label("mission", _SHORT_W)]
    if status.mission_duration_s > 0:
        done = min(max(t_abort / status.mission_duration_s, 0.0), 1.0)
        mission += _bar(done, style=BOLD_RED)
        mission.append((f" {100.0 * done:3.0f}%  aborted at t {t_abort:.1f} s", BOLD_RED))
    else:
        mission.append((f"aborted at t {t_abort:.1f} s", BOLD_RED))
    landing: _Line = [_label("landing", _SHORT_W)]
    h0, h = status.abort_height_m, status.height_m
    if h0 is not None and h is not None and h0 > 0:
        landing += _bar(1.0 - max(h, 0.0) / h0)
        landing.append((f" {100.0 * (1.0 - min(max(h, 0.0) / h0, 1.0)):3.0f}%  height {max(h, 0.0):.2f} of "
                        f"{h0:.2f} m", None))
    else:
        landing.append((f"{status.t_s - t_abort:.1f} s since the abort", None))
    return [mission, landing]


def _vec_line(label: str, vec: Sequence[float] | None, missing: str, unit: str, norm_style: Style | None = None,
              norm: float | None = None, show_norm: bool = True) -> _Line:
    line: _Line = [_label(label)]
    if vec is None:
        line.append((missing, DIM))
        return line
    line.append(("".join(f"{x:>+{_CELL_W}.3f}" for x in vec), None))
    if show_norm:
        line.append((f"{fmt_num(vec_norm(vec) if norm is None else norm, '.3f'):>{_CELL_W}}", norm_style))
    else:
        line.append((" " * _CELL_W, None))
    line.append((f" {unit}", DIM))
    return line


def _error_style(error_m: float | None, limit_m: float | None) -> Style:
    if error_m is None or limit_m is None or limit_m <= 0:
        return BOLD
    if error_m >= 0.8 * limit_m:
        return BOLD_RED
    if error_m >= 0.5 * limit_m:
        return BOLD_YELLOW
    return BOLD_GREEN


def _tracking_lines(status: FlightStatus) -> list[_Line]:
    err = None
    if status.pos_ned_m is not None and status.ref_ned_m is not None:
        err = tuple(p - r for p, r in zip(status.pos_ned_m, status.ref_ned_m))
    error_m = error_of(status)
    error = _vec_line("error", err, "no position yet", "m", _error_style(error_m, status.max_tracking_error_m),
                      norm=error_m)
    if status.max_tracking_error_m is not None and err is not None:
        error.append((f"  limit {status.max_tracking_error_m:.2f} m", DIM))
    rmse: _Line = [_label("RMSE")]
    for i, leg in enumerate(LEGS):
        if i:
            rmse.append(("   ", None))
        rmse += [(f"{leg} ", BOLD if leg == status.phase else None),
                 (f"{fmt_num(status.leg_rmse_m.get(leg), '.3f')} m", BOLD),
                 (f" (max {fmt_num(status.leg_max_error_m.get(leg), '.3f')})", DIM)]
    return [
        _vec_line("position", status.pos_ned_m, "no position yet", "m", show_norm=False),
        _vec_line("reference", status.ref_ned_m, "no reference yet", "m", show_norm=False),
        error,
        rmse,
    ]


def _force_lines(status: FlightStatus) -> list[_Line]:
    thrust: _Line = [_label("thrust"), (f"{fmt_num(status.thrust_n, '.2f')} N", BOLD)]
    if status.thrust_norm is not None:
        thrust.append((f" ({100.0 * status.thrust_norm:.0f} % of max)", None))
    thrust += [("   tilt ", None), (f"{fmt_num(status.tilt_deg, '.1f')}°", BOLD), ("   map ", None)]
    if status.map_samples > 0:
        thrust.append((f"{status.map_samples} samples", BOLD))
    else:
        thrust.append(("no map yet", DIM))
    # fd is the paper's name; the words say what it is (the units column has room for 27 cells)
    return [
        _vec_line("fd estimate", status.fd_est_ned_n, "disturbance force: no estimate yet",
                  "N  disturbance force, eq. 7"),
        _vec_line("fd fed forward", status.fd_ff_ned_n, "disturbance force: nothing fed forward",
                  "N  disturbance force, map"),
        _vec_line("fd true", status.fd_true_ned_n, "disturbance force: not sent by the vehicle (TRUE_FD)",
                  "N  disturbance force, SITL"),
        thrust,
    ]


def _wrap_items(label: str, items: Sequence[str], width: int) -> list[_Line]:
    """Items separated by two spaces, wrapped into lines of ``width`` with a hanging indent."""
    lines: list[_Line] = []
    current = ""
    for item in items:
        if current and _LABEL_W + len(current) + 2 + len(item) > width:
            lines.append([_label(label if not lines else ""), (current, None)])
            current = item
        else:
            current = f"{current}  {item}" if current else item
    lines.append([_label(label if not lines else ""), (current, None)])
    return lines


def _link_lines(link: LinkHealth, width: int) -> list[_Line]:
    head: _Line = [_label("link")]
    if link.connected:
        head.append(("connected", BOLD_GREEN))
    else:
        head.append(("no link yet" if link.packets_received == 0 else "DISCONNECTED", BOLD_RED))
    head += [("  ", None), ("ARMED", BOLD_RED) if link.armed else ("disarmed", DIM), ("  ", None),
             (link.mode or "mode " + DASH, BOLD), ("  heartbeat ", None)]
    age = link.heartbeat_age_s
    if age is None:
        head.append(("none yet", DIM))
    else:
        head.append((f"{age:.1f} s ago", BOLD_RED if age > HEARTBEAT_STALE_S else GREEN))
    total = link.packets_received + link.packets_lost
    loss_pct = 100.0 * link.packets_lost / total if total else 0.0
    lost: _Line = [_label(""), ("lost ", None), (f"{link.packets_lost}", BOLD_YELLOW if link.packets_lost else BOLD),
                   (f" of {total} packets ({loss_pct:.2f} %)", None)]
    if not link.msg_rates_hz:
        return [head, lost, [_label("rates (Hz)"), ("no messages yet", DIM)]]
    # By name, not by rate, so the list does not reshuffle as the rates fluctuate.
    # Types not heard from lately (rate shown as 0.0, e.g. a COMMAND_ACK long ago) are left out.
    items = [f"{name} {hz:.0f}" if hz >= 9.95 else f"{name} {hz:.1f}"
             for name, hz in sorted(link.msg_rates_hz.items()) if hz >= MIN_SHOWN_RATE_HZ]
    if not items:
        return [head, lost, [_label("rates (Hz)"), ("no messages lately", DIM)]]
    return [head, lost] + _wrap_items("rates (Hz)", items, width)


def _message_lines(status: FlightStatus) -> list[_Line]:
    lines: list[_Line] = [[(f"⚠ {w}", BOLD_YELLOW)] for w in status.warnings]
    if status.abort_reason:
        lines.append([(f"✖ abort: {status.abort_reason}", BOLD_RED)])
    for s in status.statustexts[-SHOWN_STATUSTEXTS:]:
        lines.append([("vehicle  ", DIM), (s, None)])
    if not lines:
        lines.append([("no safety warnings, no STATUSTEXT from the vehicle", DIM)])
    return lines


def _fit(line: _Line, width: int) -> tuple[_Line, int]:
    """Crop ``line`` to ``width`` cells (ending in an ellipsis when cut); return it and its width."""
    used = 0
    out: _Line = []
    for text, style in line:
        n = cell_len(text)
        if used + n <= width:
            out.append((text, style))
            used += n
            continue
        room = width - used - 1
        if room > 0:
            out.append((set_cell_size(text, room), style))
            used += room
        out.append(("…", style))
        return out, used + 1
    return out, used


def _border(left: str, label: _Line, right: str, width: int) -> list[Segment]:
    """``╭─ label ───╮`` (or the bottom edge) of ``width`` cells."""
    label, used = _fit(label, max(width - 4, 0))
    segs = [Segment(left + "─", BORDER)]
    segs += [Segment(text, style) for text, style in label]
    segs.append(Segment("─" * max(width - 3 - used, 0) + right, BORDER))
    return segs


class DashboardFrame:
    """One dashboard frame, a rich renderable; it is laid out when rich renders it (in Live's
    refresh thread during a flight), at most ``DASHBOARD_WIDTH`` cells wide."""

    def __init__(self, status: FlightStatus, stale_s: float | None = None):
        self.status = status
        self.stale_s = stale_s

    def lines(self, inner_w: int) -> list[_Line]:
        status = self.status
        lines: list[_Line] = [_phase_line(status.phase)]
        if status.abort_t_s is not None:
            lines += _abort_lines(status)
        else:
            if status.mission_duration_s > 0:
                lines.append(_progress_line("mission", status.t_s, 0.0, status.mission_duration_s))
            else:
                lines.append([_label("mission", _SHORT_W), (f"{DASH} no plan yet", DIM)])
            window = status.phase_window(status.phase)
            if window is not None:
                lines.append(_progress_line(status.phase, status.t_s, window[0], window[1]))
            else:
                lines.append([_label(status.phase, _SHORT_W), (DASH, DIM)])
        lines.append(_COLUMN_HEAD)
        lines += _tracking_lines(status)
        lines += _force_lines(status)
        for i, text in enumerate(status.response or ()):
            lines.append([_label("response" if i == 0 else ""), (text, None)])
        lines += _link_lines(status.link, inner_w)
        lines += _message_lines(status)
        return lines

    def __rich_console__(self, console: Console, options: ConsoleOptions) -> RenderResult:
        width = min(DASHBOARD_WIDTH, options.max_width)
        inner_w = max(width - 4, 1)
        status = self.status
        segs = _border("╭", _title(status, self.stale_s), "╮", width)
        segs.append(Segment.line())
        left, right = Segment("│ ", BORDER), Segment(" │", BORDER)
        for line in self.lines(inner_w):
            fitted, used = _fit(line, inner_w)
            fitted.append((" " * (inner_w - used), None))
            segs.append(left)
            # Runs of one style become one segment: rich's cost grows with the segment count.
            text, style = fitted[0]
            for next_text, next_style in fitted[1:]:
                if next_style is style:
                    text += next_text
                else:
                    segs.append(Segment(text, style))
                    text, style = next_text, next_style
            segs += [Segment(text, style), right, Segment.line()]
        subtitle: _Line = [(f" writing {status.run_dir} ", DIM)] if status.run_dir else []
        segs += _border("╰", subtitle, "╯", width)
        segs.append(Segment.line())
        return segs

    def __rich_measure__(self, console: Console, options: ConsoleOptions) -> Measurement:
        width = min(DASHBOARD_WIDTH, options.max_width)
        return Measurement(width, width)


def render(status: FlightStatus, stale_s: float | None = None) -> RenderableType:
    """The dashboard frame for one snapshot (pure: no clock, no I/O; laid out when printed).

    ``stale_s`` is the wall-clock time since the snapshot was published, if the caller knows it;
    at ``STATUS_STALE_S`` or more the title says the loop has gone quiet.
    """
    return DashboardFrame(status, stale_s)
