"""The dashboard's widgets: they show a snapshot, a history window or the remote, and
compute nothing the telemetry model does not give them (scaling and layout aside).

- :class:`Plot`: a rolling Braille line plot of several series over the last seconds,
  with a y axis that keeps its range until the data leaves it (or shrinks well inside);
- :class:`RobotPanel`: mode, armed, pitch, position, yaw, torques, loop and link, one
  line each in order of importance, as many as the panel's height holds;
- :class:`Messages`: the robot's STATUSTEXTs, newest at the bottom;
- :class:`RemotePanel`: the remote's sticks, speed and turn rate and its dead-man;
- :class:`TopBar`, :class:`KeysBar`: one line each.

The text panels are :class:`LinesView` widgets: lines of (text, style) parts turned
straight into strips, because a panel that changes every frame would otherwise spend
most of the display's time in text layout it does not need; and only the rows that
changed are painted again.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np
import numpy.typing as npt
from rich.segment import Segment
from rich.style import Style
from textual.geometry import Region
from textual.strip import Strip
from textual.widget import Widget

from groundstation.dashboard import braille
from groundstation.dashboard.transmitter import RemoteView
from groundstation.telemetry import Snapshot

Array = npt.NDArray[np.float64]
Mask = npt.NDArray[np.bool_]

# The palette: one colour per quantity, the same in the plots and the panels.
FILTERED: Final = "#5ad1ff"
RAW: Final = "#6e7681"
REFERENCE: Final = "#f2b45a"
POSITION: Final = "#7ee787"
TRUTH: Final = "#c297ff"
DIM: Final = "#484f58"
GOOD: Final = "#3fb950"
WARN: Final = "#d29922"
BAD: Final = "#f85149"
LABEL: Final = "#8b949e"
TEXT: Final = "#c9d1d9"
ZERO_LINE: Final = "#30363d"
INK: Final = "#0d1117"  # text on a coloured badge
MANUAL_BLUE: Final = "#58a6ff"

MODE_COLOURS: Final = {
    "IDLE": LABEL,
    "STARTUP": WARN,
    "BALANCE": GOOD,
    "DRIVE": "#39c5cf",
    "GOTO": "#39c5cf",
    "PITCH": "#d2a8ff",
    "MANUAL": MANUAL_BLUE,
    "MISSION": REFERENCE,
    "RTL": REFERENCE,
    "FALLEN": BAD,
}
SEVERITY_COLOURS: Final = {
    "EMERGENCY": BAD,
    "ALERT": BAD,
    "CRITICAL": BAD,
    "ERROR": BAD,
    "WARNING": WARN,
    "NOTICE": MANUAL_BLUE,
    "INFO": LABEL,
    "DEBUG": DIM,
}


@functools.lru_cache(maxsize=256)
def style(colour: str, *, bold: bool = False, bg: str | None = None) -> Style:
    """A text style (made once: the panels ask for the same few every frame)."""
    return Style(color=colour, bold=bold, bgcolor=bg)


TEXT_STYLE: Final = style(TEXT)
_TEXT = TEXT_STYLE
_LABEL = style(LABEL)
_BOLD = style(TEXT, bold=True)
_DIM = style(DIM)


def num(value: float | None, fmt: str, unit: str = "") -> str:
    """``value`` formatted, or ``-`` when not known."""
    return "-" if value is None else f"{value:{fmt}}{unit}"


def changed_rows(old: Sequence[object], new: Sequence[object], width: int) -> list[Region] | None:
    """The rows of ``new`` that differ from ``old`` (None if the number of rows changed).

    Only those are painted again: most of a panel stays the same from one frame to the
    next, and painting is most of what the display costs."""
    if len(old) != len(new):
        return None
    return [Region(0, y, width, 1) for y, (a, b) in enumerate(zip(old, new, strict=True)) if a != b]


def refresh_changed(
    widget: Widget, old: Sequence[object], new: Sequence[object], *, layout: bool = False
) -> None:
    """Paint again the rows of ``widget`` that changed from ``old`` to ``new``; all of it
    (with a new ``layout`` if asked) when the number of rows changed."""
    changed = changed_rows(old, new, widget.size.width)
    if changed is None:
        widget.refresh(layout=layout)
    elif changed:
        widget.refresh(*changed)


class Line:
    """One line of a panel: parts of text, each with its style."""

    __slots__ = ("parts",)

    def __init__(self, *parts: tuple[str, Style]):
        self.parts = list(parts)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Line) and self.parts == other.parts

    __hash__ = None  # type: ignore[assignment]

    def add(self, text: str, st: Style = _TEXT) -> Line:
        self.parts.append((text, st))
        return self

    @property
    def plain(self) -> str:
        return "".join(t for t, _ in self.parts)

    def strip(self, width: int) -> Strip:
        return Strip([Segment(t, s) for t, s in self.parts]).adjust_cell_length(width)


class LinesView(Widget):
    """A panel of :class:`Line` s, as many as its height holds, the first ones first."""

    DEFAULT_CSS = """
    LinesView { height: auto; }
    """

    def __init__(self, title: str, id: str | None = None):
        super().__init__(id=id)
        self.border_title = f"[b]{title}[/b]"
        self.lines: list[Line] = []

    def set_lines(self, lines: list[Line]) -> None:
        old, self.lines = self.lines, lines
        refresh_changed(self, old, lines, layout=True)  # a new height needs a new layout

    @property
    def text(self) -> str:
        """What the panel says, for the tests and the summary."""
        return "\n".join(line.plain for line in self.lines)

    def get_content_height(self, container: object, viewport: object, width: int) -> int:
        return max(1, len(self.lines))

    def render_line(self, y: int) -> Strip:
        width = self.size.width
        if 0 <= y < len(self.lines):
            return self.lines[y].strip(width)
        return Strip.blank(width)


@dataclass(frozen=True)
class Series:
    """One line of a plot: its name in the legend, its colour, and whether it is drawn
    as a line or as a cloud of its samples (a noisy measurement)."""

    name: str
    colour: str
    cloud: bool = False


class Plot(Widget):
    """A Braille line plot of ``series`` (drawn in that order, the last on top) over the
    last ``span_s`` s of robot time.

    ``min_span`` is the narrowest y range shown (so that noise around zero does not fill
    the plot); ``fmt`` formats the axis labels.
    """

    DEFAULT_CSS = """
    Plot { height: 1fr; }
    """

    #: Columns for the y-axis labels, the tick included.
    GUTTER: Final = 8
    #: Seconds without a sample that are left blank (the link dropped).
    GAP_S: Final = 0.25

    def __init__(
        self,
        title: str,
        unit: str,
        series: Sequence[Series],
        *,
        min_span: float,
        fmt: str,
        id: str | None = None,
    ):
        super().__init__(id=id)
        self.series = list(series)
        self.min_span = min_span
        self.fmt = fmt
        legend = "  ".join(
            f"[{s.colour}]{'⠶⠶' if s.cloud else '━━'}[/] {s.name}" for s in reversed(self.series)
        )
        self.border_title = f"[b]{title}[/b] [{LABEL}]{unit}[/]   {legend}"
        self.y_range: tuple[float, float] | None = None
        self._t: Array = np.zeros(0)
        self._ys: list[Array] = [np.zeros(0) for _ in self.series]
        self._span_s = 10.0
        self._lines: list[Strip] = []
        self._drawn_for: tuple[int, int] | None = None
        self._styles = [style(ZERO_LINE)] + [style(s.colour) for s in self.series]
        self._zero: tuple[tuple[int, int, tuple[float, float]], Mask] | None = None

    def show(self, t: Array, ys: Sequence[Array], span_s: float) -> None:
        """New data: ``t`` (s, relative to the newest sample, shape (n,)), one ``y`` of
        the same shape per series."""
        self._t, self._ys, self._span_s = t, list(ys), span_s
        old = self._lines
        self._draw()
        refresh_changed(self, old, self._lines)

    def _fit_range(self) -> tuple[float, float]:
        finite = [y[np.isfinite(y)] for y in self._ys]
        finite = [y for y in finite if len(y)]
        if not finite:
            return self.y_range or braille.nice_range(0.0, 0.0, self.min_span)
        lo = min(float(y.min()) for y in finite)
        hi = max(float(y.max()) for y in finite)
        current = self.y_range
        if current is not None:
            c_lo, c_hi = current
            inside = c_lo <= lo and hi <= c_hi
            # Keep the axis still while the data stays inside and fills a fair part of it.
            if inside and (hi - lo) >= 0.3 * (c_hi - c_lo):
                return current
            if inside and (c_hi - c_lo) <= self.min_span * 1.5:
                return current
        return braille.nice_range(lo, hi, self.min_span)

    def _draw(self) -> None:
        width, height = self.size.width, self.size.height
        self._drawn_for = (width, height)
        self._lines = []
        if width <= self.GUTTER + 2 or height < 2:
            self._lines = [Strip.blank(width) for _ in range(height)]
            return
        axis_row = height >= 5
        ph = height - 1 if axis_row else height
        pw = width - self.GUTTER
        self.y_range = y_range = self._fit_range()
        lo, hi = y_range
        t_range = (-self._span_s, 0.0)
        masks = [self._zero_line(pw, ph, y_range)]
        for s, y in zip(self.series, self._ys, strict=True):
            if s.cloud:
                masks.append(braille.points(self._t, y, pw, ph, t_range, y_range))
            else:
                masks.append(braille.raster(self._t, y, pw, ph, t_range, y_range, self.GAP_S))
        rows, owner = braille.cells(masks)
        labels = self._labels(ph, lo, hi)
        for r in range(ph):
            segs = [
                Segment(labels.get(r, "").rjust(self.GUTTER - 2) + " ", _LABEL),
                Segment("┤" if r in labels else "│", _DIM),
            ]
            text, who = rows[r], owner[r]
            # Runs of cells drawn by the same series: one segment each.
            starts = [0, *(np.flatnonzero(who[1:] != who[:-1]) + 1).tolist()]
            owners = who[starts].tolist()
            for a, b, w in zip(starts, [*starts[1:], len(who)], owners, strict=True):
                segs.append(Segment(text[a:b], self._styles[w] if w >= 0 else None))
            self._lines.append(Strip(segs, width))
        if axis_row:
            self._lines.append(self._time_axis(pw))

    def _zero_line(self, pw: int, ph: int, y_range: tuple[float, float]) -> Mask:
        """The pixels of y = 0 (none if out of range), kept while the axis stays."""
        key = (pw, ph, y_range)
        if self._zero is None or self._zero[0] != key:
            lo, hi = y_range
            t_range = (-self._span_s, 0.0)
            ends = np.array(t_range)
            mask = (
                braille.raster(ends, np.zeros(2), pw, ph, t_range, y_range)
                if lo < 0.0 < hi
                else np.zeros((4 * ph, 2 * pw), dtype=np.bool_)
            )
            self._zero = (key, mask)
        return self._zero[1]

    def _labels(self, rows: int, lo: float, hi: float) -> dict[int, str]:
        """Axis labels by row: the top, the bottom and zero."""
        out = {0: f"{hi:{self.fmt}}", rows - 1: f"{lo:{self.fmt}}"}
        if lo < 0.0 < hi:
            z = int(hi / (hi - lo) * rows * 4) // 4
            if 0 < z < rows - 1:
                out[z] = "0"
        return out

    def _time_axis(self, pw: int) -> Strip:
        """``-10 s`` under the left edge, ``now`` under the right, a tick each second."""
        span = self._span_s
        line = [" "] * pw
        for k in range(int(span) + 1):
            line[min(pw - 1, round((span - k) / span * (pw - 1)))] = "╵"
        left, mid, right = f"-{span:g} s", f"-{span / 2:g} s", "now"
        line[1 : 1 + len(left)] = left
        m0 = pw // 2 - len(mid) // 2
        line[m0 : m0 + len(mid)] = mid
        line[pw - len(right) :] = right
        segs = [
            Segment(" " * (self.GUTTER - 1) + "└", _DIM),
            Segment("".join(line)[:pw], _LABEL),
        ]
        return Strip(segs, self.GUTTER + pw)

    def render_line(self, y: int) -> Strip:
        if self._drawn_for != (self.size.width, self.size.height):
            self._draw()  # resized since the last frame
        if 0 <= y < len(self._lines):
            return self._lines[y]
        return Strip.blank(self.size.width)


# -- the robot panel --------------------------------------------------------------------------

#: Torque shown as a full bar (N m per wheel): half the realistic motors' peak per wheel
#: (4.6 N m), so that balancing torques show; beyond it the bar turns red.
TORQUE_BAR_NM: Final = 2.3


def bar(value: float | None, full: float, width: int) -> list[tuple[str, Style]]:
    """A bar from the centre, right for positive, left for negative, ``full`` at the end
    (red beyond it)."""
    half = width // 2
    if value is None:
        return [(" " * (2 * half + 1), _TEXT)]
    n = min(half, round(abs(value) / full * half))
    fill = style(BAD if abs(value) > full else FILTERED)
    if value >= 0:
        return [(" " * half + "│", _DIM), ("━" * n, fill), (" " * (half - n), _TEXT)]
    return [(" " * (half - n), _TEXT), ("━" * n, fill), ("│" + " " * half, _DIM)]


def _row(label: str, *parts: tuple[str, Style]) -> Line:
    return Line((f"{label:<9}", _LABEL), *parts)


def mode_line(s: Snapshot) -> Line:
    mode = s.mode or "?"
    line = Line((f" {mode} ", style(INK, bold=True, bg=MODE_COLOURS.get(mode, LABEL))))
    if s.armed is None:
        line.add("  armed ?", _LABEL)
    elif s.armed:
        line.add("  ● motors on", style(BAD, bold=True))
    else:
        line.add("  ○ motors off", _LABEL)
    # The flags worth a look: a warning (saturated, ground station lost) or what it does.
    for flag in s.flags:
        if flag not in ("MOTORS_ON", "ACCEL_COMPENSATED"):
            colour = LABEL if flag == "TURNING" else WARN
            line.add("  " + flag.lower().replace("_", " "), style(colour, bold=colour == WARN))
    return line


def robot_lines(s: Snapshot) -> list[Line]:
    """The robot panel's lines for ``s``, the most important first."""
    ref = style(REFERENCE)
    lines = [
        mode_line(s),
        _row(
            "pitch",
            (num(s.pitch_deg, "+6.2f", "°"), style(FILTERED, bold=True)),
            ("  filtered", _LABEL),
        ),
        _row(
            "",
            (num(s.accel_pitch_deg, "+6.2f", "°"), style(TEXT)),
            ("  raw    ", _LABEL),
            (num(s.pitch_ref_deg, "+.2f", "°"), ref),
            (" ref", _LABEL),
        ),
    ]
    if s.truth_pitch_deg is not None:
        lines.append(
            _row("", (f"{s.truth_pitch_deg:+6.2f}°", style(TRUTH)), ("  true (simulator)", _LABEL))
        )
    lines += [
        _row(
            "position",
            (num(s.x_m, "+6.3f", " m"), style(POSITION, bold=True)),
            ("  ref ", _LABEL),
            (num(s.x_ref_m, "+.3f", " m"), ref),
        ),
        _row("speed", (num(s.velocity_m_s, "+6.2f", " m/s"), _TEXT)),
        _row(
            "yaw",
            (num(s.yaw_deg, "+6.1f", "°"), _BOLD),
            ("   ref ", _LABEL),
            (num(s.yaw_ref_deg, "+.1f", "°"), ref),
        ),
    ]
    for side, value in (("L", s.torque_left_nm), ("R", s.torque_right_nm)):
        row = _row("torque" if side == "L" else "", (f"{side} {num(value, '+5.2f')} ", _TEXT))
        row.parts += bar(value, TORQUE_BAR_NM, 14)
        lines.append(row)
    if s.loop is not None:
        lp = s.loop
        late = lp.period_err_p99_us > 1000 or lp.overruns > 0
        lines.append(
            _row(
                "loop",
                (f"{lp.rate_hz:.0f} Hz", _TEXT),
                # The period's error, p99 over the last second, and the ticks overrun.
                ("  p99 ", _LABEL),
                (f"{lp.period_err_p99_us / 1000:.2f} ms", style(WARN) if late else _TEXT),
                (f", {lp.overruns} late" if lp.overruns else "", style(WARN)),
            )
        )
    else:
        lines.append(_row("loop", ("-", _LABEL)))
    link = s.link
    if link.heartbeat_age_s is None:
        state = ("○ no heartbeat yet", style(WARN))
    elif link.up:
        state = ("● up", style(GOOD, bold=True))
    else:
        state = (f"● DOWN {link.heartbeat_age_s:.0f} s", style(BAD, bold=True))
    pct = link.loss_percent
    loss = style(BAD) if pct > 5 else style(WARN) if pct > 0.5 else _TEXT
    lines.append(_row("link", state, ("  loss ", _LABEL), (f"{link.loss_percent:.1f} %", loss)))
    state_hz = link.rates_hz.get("BALANCE_STATE", 0.0)
    lines.append(
        _row(
            "",
            (f"{sum(link.rates_hz.values()):.0f}", _TEXT),
            (" msg/s, state ", _LABEL),
            (f"{state_hz:.0f} Hz", _TEXT),
        )
    )
    if s.line is not None and s.line.rate_bps is not None:
        use = s.line.use_percent or 0.0
        slowed = [st for st in s.line.streams if st.granted_hz < st.asked_hz - 1e-6]
        lines.append(
            _row(
                "line",
                (f"{s.line.rate_bps:.0f} B/s", _TEXT),
                ("  used ", _LABEL),
                (f"{use:.0f} %", style(WARN) if use > 95 else _TEXT),
                (f", {len(slowed)} streams slowed" if slowed else "", style(WARN)),
            )
        )
        for st in slowed[:2]:
            lines.append(
                _row("", (f"{st.name} {st.granted_hz:.3g} of {st.asked_hz:.3g} Hz", _LABEL))
            )
    if link.signing_rejects or link.bad_crc:
        rejects = f"{link.signing_rejects} refused by signing, {link.bad_crc} bad"
        lines.append(_row("", (rejects, style(WARN))))
    if s.battery_v is not None:
        lines.append(_row("battery", (f"{s.battery_v:.1f} V", _TEXT)))
    if s.restarts:
        lines.append(_row("restarts", (f"{s.restarts} (robot clock went back)", style(WARN))))
    return lines


class RobotPanel(LinesView):
    """The snapshot's values, one line each in order of importance; the lines that do
    not fit the panel's height are left out from the bottom."""

    def __init__(self, id: str | None = None):
        super().__init__("robot", id=id)
        self.lines = [Line(("waiting for telemetry", _LABEL))]

    def show(self, snap: Snapshot) -> None:
        self.set_lines(robot_lines(snap))


class Messages(LinesView):
    """The robot's STATUSTEXTs, newest at the bottom, as many as fit; a long one wraps
    under its own start, coloured by its severity."""

    #: Columns of the time stamp before each message.
    STAMP: Final = 9

    def __init__(self, id: str | None = None):
        super().__init__("messages", id=id)
        self.lines = [Line(("no messages from the robot yet", _DIM))]
        self._texts: list[tuple[float, str, str]] = []
        self._wrapped: tuple[int, list[Line]] | None = None

    def show(self, snap: Snapshot) -> None:
        texts = [(t.time, t.severity, t.text) for t in snap.texts]
        if texts == self._texts:
            return
        self._texts = texts
        self._wrapped = None
        self.lines = [Line((t, _TEXT)) for _, _, t in texts]  # for .text
        self.refresh()

    def _wrap(self, width: int) -> list[Line]:
        if self._wrapped is not None and self._wrapped[0] == width:
            return self._wrapped[1]
        out: list[Line] = []
        room = max(8, width - self.STAMP)
        for t, severity, text in self._texts:
            colour = SEVERITY_COLOURS.get(severity, LABEL)
            urgent = colour in (BAD, WARN)
            st = style(TEXT if colour == LABEL else colour, bold=urgent)
            stamp = time.strftime("%H:%M:%S ", time.localtime(t))
            for k, piece in enumerate(wrap(text, room)):
                out.append(Line((stamp if k == 0 else " " * self.STAMP, _DIM), (piece, st)))
        self._wrapped = (width, out)
        return out

    def render_line(self, y: int) -> Strip:
        width, height = self.size.width, self.size.height
        if not self._texts:
            return super().render_line(y)
        shown = self._wrap(width)[-height:] if height else []
        if 0 <= y < len(shown):
            return shown[y].strip(width)
        return Strip.blank(width)


def wrap(text: str, width: int) -> list[str]:
    """``text`` in pieces of at most ``width`` characters, broken at spaces if it can."""
    pieces: list[str] = []
    while len(text) > width:
        cut = text.rfind(" ", 0, width + 1)
        cut = cut if cut > 0 else width
        pieces.append(text[:cut])
        text = text[cut:].lstrip(" ")
    pieces.append(text)
    return pieces


# -- the remote -------------------------------------------------------------------------------

#: Modes in which the robot takes the sticks.
DRIVABLE: Final = frozenset({"BALANCE", "DRIVE", "GOTO", "PITCH", "MANUAL"})


def remote_lines(v: RemoteView, mode: str | None, note: Line | None) -> list[Line]:
    """The remote panel's lines: the state and its dead-man, the two sticks with what
    they ask for, the settings and their keys, then a warning and the last command."""
    n = round(v.hold_left_s / v.hold_s * 10) if v.hold_s > 0 else 0
    if v.sticks.centred:
        head = Line((" HOLDING ", style(INK, bold=True, bg=GOOD)), ("  sticks centred", _LABEL))
    else:
        head = Line(
            (" DRIVING ", style(INK, bold=True, bg=MANUAL_BLUE)),
            ("  dead-man ", _LABEL),
            ("■" * n, style(WARN)),
            ("□" * (10 - n), _DIM),
            (f" {v.hold_left_s:.1f} s", _LABEL),
        )
    x, r = v.sticks.x, v.sticks.r
    speed = f"  {abs(v.drive_m_s):.2f} m/s" if x else ""
    rate = f" {abs(v.turn_deg_s):.0f}°/s" if r else ""
    drive = Line(("back ", _LABEL), *bar(x, 1.0, 14), (" fwd  ", _LABEL), (speed, _BOLD))
    # Yaw left is positive: drawn towards the left.
    turn = Line(("left ", _LABEL), *bar(-r, 1.0, 14), (" right", _LABEL), (rate, _BOLD))
    settings = Line(
        ("speed ", _LABEL),
        (f"{v.speed_m_s:.2f} m/s", _BOLD),
        (" +/-  turn ", _LABEL),
        (f"{v.turn_rate_deg_s:.0f}°/s", _BOLD),
        (" [/]", _LABEL),
    )
    lines = [head, drive, turn, settings]
    if v.error:
        lines.append(Line((f"link: {v.error}", style(BAD))))
    elif mode is not None and mode not in DRIVABLE:
        lines.append(Line((f"robot {mode}: press b to balance", style(WARN, bold=True))))
    if note is not None:
        lines.append(note)
    return lines


class RemotePanel(LinesView):
    """The remote: the sticks, the speed and turn rate settings, the dead-man, and the
    outcome of the last command key."""

    def __init__(self, id: str | None = None):
        super().__init__("remote", id=id)
        self.note: Line | None = None
        self.view: RemoteView | None = None

    def show(self, view: RemoteView, mode: str | None) -> None:
        self.view = view
        self.set_lines(remote_lines(view, mode, self.note))


# -- one-line bars ----------------------------------------------------------------------------


class TopBar(LinesView):
    """The robot's address, the link in one word, and how the display keeps up."""

    DEFAULT_CSS = """
    TopBar { height: 1; }
    """

    def __init__(self, id: str | None = None):
        super().__init__("", id=id)

    def show(self, url: str, snap: Snapshot, display_hz: float, lag_s: float | None) -> None:
        line = Line((" balancebot ", style(INK, bold=True, bg=FILTERED)), (f"  {url}  ", _LABEL))
        link = snap.link
        if link.heartbeat_age_s is None:
            line.add("○ waiting for the robot", style(WARN))
        elif link.up:
            line.add("● link up", style(GOOD))
        else:
            line.add(f"● link DOWN {link.heartbeat_age_s:.0f} s", style(BAD, bold=True))
        if snap.boot_s is not None:
            line.add("   robot time ", _LABEL).add(f"{snap.boot_s:.1f} s", _TEXT)
        line.add("   display ", _LABEL).add(f"{display_hz:.0f} Hz", _TEXT)
        if lag_s is not None:
            # How old the newest sample shown is: the display is never behind the link.
            line.add(", lag ", _LABEL)
            line.add(f"{lag_s * 1000:.0f} ms", style(WARN) if lag_s > 0.25 else _TEXT)
        self.set_lines([line])


class KeysBar(LinesView):
    """The keys, in one line."""

    DEFAULT_CSS = """
    KeysBar { height: 1; }
    """

    def __init__(self, keys: Iterable[tuple[str, str]], id: str | None = None):
        super().__init__("", id=id)
        line = Line((" ", _TEXT))
        for key, what in keys:
            line.add(f" {key} ", style(INK, bold=True, bg=LABEL)).add(f" {what} ", _LABEL)
        self.lines = [line]
