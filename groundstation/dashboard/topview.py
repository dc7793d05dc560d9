"""The robot from above: the mission's points and legs, the fence, the trail and the
robot, in Braille dots (the dashboard's third plot).

:func:`draw` is pure: a :class:`~groundstation.dashboard.plane.PlaneView` and a size in
cells in, characters, the layer that owns each cell and the labels out. North is up,
east to the right, one scale for both (a Braille dot is about as wide as it is tall:
a cell is twice as tall as wide and holds 2 x 4 dots). The part of the plane shown
holds the start, the plan, the fence and the trail, its edges on round numbers so that
it keeps still while the robot moves inside it.

The layers, drawn in this order (a cell shows the last one lit in it): the fence (its
circles and polygons), the mission's legs (from the start through its points in order;
a return to launch goes back to the start), the trail, the points themselves (each with
its item number beside it, the current one marked), and the robot (a dot and a tick
towards its heading). :class:`TopView` is the widget that shows it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np
import numpy.typing as npt
from rich.segment import Segment
from textual.strip import Strip
from textual.widget import Widget

from groundstation.dashboard import braille
from groundstation.dashboard.plane import PlaneView
from groundstation.dashboard.widgets import (
    BAD,
    DIM,
    FILTERED,
    LABEL,
    POSITION,
    REFERENCE,
    TEXT,
    refresh_changed,
    style,
)

Array = npt.NDArray[np.float64]
Mask = npt.NDArray[np.bool_]

#: The layers in drawing order, and their colours.
LAYERS: Final = ("fence", "legs", "trail", "points", "robot")
COLOURS: Final = (BAD, REFERENCE, POSITION, TEXT, FILTERED)
FENCE, LEGS, TRAIL, POINTS, ROBOT = range(5)
#: The narrowest part of the plane shown (m), so that a robot standing still is a dot
#: in a room, not a blob.
MIN_SPAN_M: Final = 1.0
#: The robot's heading tick (m), at least :data:`TICK_DOTS` dots.
TICK_M: Final = 0.15
TICK_DOTS: Final = 3


@dataclass(frozen=True)
class Frame:
    """The part of the plane shown: the top-left dot's centre and the size of a dot."""

    north_top_m: float
    east_left_m: float
    m_per_dot: float
    rows: int
    cols: int

    def dots(self, north: Array, east: Array) -> tuple[Array, Array]:
        """(row, column) of points (m, any shape), as floats (dot centres are integers)."""
        row = (self.north_top_m - north) / self.m_per_dot
        return row, (east - self.east_left_m) / self.m_per_dot


@dataclass(frozen=True)
class Drawing:
    """One frame of the view: characters (a string per row), the layer owning each
    cell (-1: empty; shape (height, width)), labels by (row, column) with whether each
    is the current item, and the frame in the plane."""

    rows: list[str]
    owner: npt.NDArray[np.int8]
    labels: dict[tuple[int, int], tuple[str, bool]]
    frame: Frame


def frame_for(view: PlaneView, width: int, height: int) -> Frame:
    """The part of the plane ``view`` needs, in ``width`` x ``height`` cells."""
    north: list[float] = [0.0]
    east: list[float] = [0.0]
    for w in view.plan.waypoints:
        north.append(w.north_m)
        east.append(w.east_m)
    for c in view.plan.fence.circles:
        north += [c.north_m - c.radius_m, c.north_m + c.radius_m]
        east += [c.east_m - c.radius_m, c.east_m + c.radius_m]
    for p in view.plan.fence.polygons:
        north += [v[0] for v in p.vertices]
        east += [v[1] for v in p.vertices]
    if view.pose is not None:
        north.append(view.pose.north_m)
        east.append(view.pose.east_m)
    n_all = np.concatenate([np.asarray(north), view.trail_north_m])
    e_all = np.concatenate([np.asarray(east), view.trail_east_m])
    n_lo, n_hi = _extent(float(n_all.min()), float(n_all.max()))
    e_lo, e_hi = _extent(float(e_all.min()), float(e_all.max()))
    rows, cols = 4 * height, 2 * width
    res = max((n_hi - n_lo) / rows, (e_hi - e_lo) / cols)
    n_mid, e_mid = (n_lo + n_hi) / 2, (e_lo + e_hi) / 2
    return Frame(
        north_top_m=n_mid + res * (rows - 1) / 2,
        east_left_m=e_mid - res * (cols - 1) / 2,
        m_per_dot=res,
        rows=rows,
        cols=cols,
    )


def _extent(lo: float, hi: float) -> tuple[float, float]:
    """[lo, hi] (m) with a tenth of its span for room each side, at least MIN_SPAN_M
    wide, its ends rounded outwards to a 1-2-5 step of about a twentieth of the span (so
    that the frame moves only when the robot leaves it by that much)."""
    if not (math.isfinite(lo) and math.isfinite(hi)):
        lo = hi = 0.0
    mid, span = (lo + hi) / 2, max(hi - lo, MIN_SPAN_M)
    lo, hi = mid - 0.6 * span, mid + 0.6 * span
    raw = span / 20
    mag = 10 ** math.floor(math.log10(raw))
    step = next(k * mag for k in (1, 2, 5, 10) if k * mag >= raw)
    return math.floor(lo / step) * step, math.ceil(hi / step) * step


def _plot(mask: Mask, r: Array, c: Array) -> None:
    """Light the dots nearest (``r``, ``c``) that fall inside ``mask``."""
    ri, ci = np.rint(r).astype(np.int64), np.rint(c).astype(np.int64)
    inside = (ri >= 0) & (ri < mask.shape[0]) & (ci >= 0) & (ci < mask.shape[1])
    mask[ri[inside], ci[inside]] = True


def polyline(mask: Mask, frame: Frame, north: Sequence[float], east: Sequence[float]) -> None:
    """Light the dots of the segments through the points (m) in order."""
    r, c = frame.dots(np.asarray(north, dtype=np.float64), np.asarray(east, dtype=np.float64))
    for k in range(len(r) - 1):
        n = int(max(abs(r[k + 1] - r[k]), abs(c[k + 1] - c[k]))) + 2
        _plot(mask, np.linspace(r[k], r[k + 1], n), np.linspace(c[k], c[k + 1], n))
    if len(r) == 1:
        _plot(mask, r, c)


def circle(mask: Mask, frame: Frame, north: float, east: float, radius_m: float) -> None:
    """Light the dots of a circle (m)."""
    n = max(16, int(4 * math.pi * radius_m / frame.m_per_dot))
    phi = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    r, c = frame.dots(north + radius_m * np.cos(phi), east + radius_m * np.sin(phi))
    _plot(mask, r, c)


def _leg_points(view: PlaneView) -> tuple[list[float], list[float]]:
    north, east = [0.0], [0.0]
    for w in view.plan.waypoints:
        north.append(w.north_m)
        east.append(w.east_m)
    return north, east


def draw(view: PlaneView, width: int, height: int) -> Drawing:
    """The view from above of ``view`` in ``width`` x ``height`` cells."""
    frame = frame_for(view, width, height)
    masks = [np.zeros((frame.rows, frame.cols), dtype=np.bool_) for _ in LAYERS]
    fence = view.plan.fence
    for zone in fence.circles:
        circle(masks[FENCE], frame, zone.north_m, zone.east_m, zone.radius_m)
    for p in fence.polygons:
        vertices = [*p.vertices, p.vertices[0]]
        polyline(masks[FENCE], frame, [v[0] for v in vertices], [v[1] for v in vertices])
    north, east = _leg_points(view)
    if len(north) > 1:
        polyline(masks[LEGS], frame, north, east)
    if view.trail_north_m.size:
        r, c = frame.dots(view.trail_north_m, view.trail_east_m)
        _plot(masks[TRAIL], r, c)
        if r.size > 1:
            polyline(masks[TRAIL], frame, view.trail_north_m.tolist(), view.trail_east_m.tolist())
    labels: dict[tuple[int, int], tuple[str, bool]] = {}
    for w in view.plan.waypoints:
        r, c = frame.dots(np.array([w.north_m]), np.array([w.east_m]))
        ri, ci = int(np.rint(r[0])), int(np.rint(c[0]))
        for dr in (-1, 0, 1):
            _plot(masks[POINTS], np.array([ri + dr]), np.array([ci]))
        _plot(masks[POINTS], np.array([ri, ri]), np.array([ci - 1, ci + 1]))
        cell = (ri // 4, ci // 2 + 1)
        if 0 <= cell[0] < height and 0 <= cell[1] < width and not w.home:
            labels.setdefault(cell, (str(w.seq), view.current == w.seq))
    pose = view.pose
    robot_cell: tuple[int, int] | None = None
    if pose is not None:
        r, c = frame.dots(np.array([pose.north_m]), np.array([pose.east_m]))
        ri, ci = int(np.rint(r[0])), int(np.rint(c[0]))
        _plot(masks[ROBOT], np.array([ri, ri, ri + 1, ri + 1]), np.array([ci, ci + 1, ci, ci + 1]))
        tick = max(TICK_M, TICK_DOTS * frame.m_per_dot)
        head_n = pose.north_m + tick * math.cos(pose.yaw_rad)
        head_e = pose.east_m - tick * math.sin(pose.yaw_rad)
        polyline(masks[ROBOT], frame, [pose.north_m, head_n], [pose.east_m, head_e])
        robot_cell = (ri // 4, ci // 2)
    rows, owner = braille.cells(masks)
    if robot_cell is not None:
        labels.pop(robot_cell, None)
    return Drawing(rows, owner, labels, frame)


class TopView(Widget):
    """The robot from above (see the module docstring): :meth:`show` a PlaneView."""

    DEFAULT_CSS = """
    TopView { height: 1fr; }
    """

    def __init__(self, id: str | None = None):
        super().__init__(id=id)
        legend = "  ".join(
            f"[{colour}]{mark}[/] {name}"
            for name, colour, mark in (
                ("path", REFERENCE, "━━"),
                ("fence", BAD, "━━"),
                ("trail", POSITION, "━━"),
                ("robot", FILTERED, "⣿"),
            )
        )
        self.border_title = f"[b]from above[/b] [{LABEL}]north up[/]   {legend}"
        self.view: PlaneView | None = None
        self.drawing: Drawing | None = None
        self._lines: list[Strip] = []
        self._drawn_for: tuple[int, int] | None = None
        self._styles = [style(colour) for colour in COLOURS]
        self._label = style(TEXT, bold=True)
        self._current = style(REFERENCE, bold=True, bg=DIM)

    def show(self, view: PlaneView) -> None:
        self.view = view
        old = self._lines
        self._draw()
        refresh_changed(self, old, self._lines)

    def _draw(self) -> None:
        width, height = self.size.width, self.size.height
        self._drawn_for = (width, height)
        if self.view is None or width < 4 or height < 2:
            self._lines = [Strip.blank(width) for _ in range(height)]
            return
        d = self.drawing = draw(self.view, width, height)
        self.border_subtitle = self._scale(d.frame)
        lines: list[Strip] = []
        for r in range(height):
            text, who = d.rows[r], d.owner[r]
            segs: list[Segment] = []
            c = 0
            while c < width:
                label = d.labels.get((r, c))
                if label is not None:
                    number, current = label
                    number = number[: width - c]
                    segs.append(Segment(number, self._current if current else self._label))
                    c += len(number)
                    continue
                w = int(who[c])
                segs.append(Segment(text[c], self._styles[w] if w >= 0 else None))
                c += 1
            lines.append(Strip(segs, width).simplify())
        self._lines = lines

    def _scale(self, frame: Frame) -> str:
        across, down = frame.m_per_dot * frame.cols, frame.m_per_dot * frame.rows
        view = self.view
        current = ""
        if view is not None and view.current is not None and view.mission_items:
            current = f"  item {view.current} of {view.mission_items}"
        return f"[{LABEL}]{across:.3g} x {down:.3g} m{current}[/]"

    def render_line(self, y: int) -> Strip:
        if self._drawn_for != (self.size.width, self.size.height):
            self._draw()
        if 0 <= y < len(self._lines):
            return self._lines[y]
        return Strip.blank(self.size.width)
