"""Line plots in Braille characters: the dashboard's rolling plots, as a pure function.

A terminal cell holds a Braille character of 2 x 4 dots, so a plot of ``width`` x
``height`` cells has ``2 width`` x ``4 height`` pixels. :func:`raster` turns series of
(t, y) samples into those pixels: each pixel column spans a slice of time and is lit
from the lowest to the highest value the series takes in it (its samples and the line
between its edges, so that a 200 Hz series and a sparse one both draw as unbroken
lines, and the spikes of a noisy signal stay visible however many samples share a
column). A gap in time longer than ``gap_s`` is left blank, as a lost link should be.
:func:`cells` folds the pixels into characters and says which series owns each cell (a
cell has one colour and shows the dots of the last series drawn there, so the order of
the series is their priority). :func:`points` draws the samples alone, for a noisy
measurement that would otherwise fill its whole band.

Shapes: ``t`` and ``y`` of shape (n,), ``t`` increasing; pixel masks (4 height, 2 width)
with row 0 at the top; cell arrays (height, width).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Final

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]
Mask = npt.NDArray[np.bool_]

BLANK: Final = "\u2800"
#: The Braille bit of the dot at (row 0..3, column 0..1) of a cell (Unicode's dot order).
DOT_BITS: Final = ((0x01, 0x08), (0x02, 0x10), (0x04, 0x20), (0x40, 0x80))
_CHARS: Final = tuple(chr(0x2800 + b) for b in range(256))


def raster(
    t: Array,
    y: Array,
    width: int,
    height: int,
    t_range: tuple[float, float],
    y_range: tuple[float, float],
    gap_s: float = math.inf,
) -> Mask:
    """The pixels (4 height, 2 width) that draw the series ``y(t)``.

    Values outside ``y_range`` are drawn on its edge row; NaNs are skipped."""
    w, h = 2 * width, 4 * height
    mask = np.zeros((h, w), dtype=np.bool_)
    ok = np.isfinite(t) & np.isfinite(y)
    t, y = t[ok], y[ok]
    t0, t1 = t_range
    y0, y1 = y_range
    if len(t) == 0 or w == 0 or h == 0 or not t1 > t0 or not y1 > y0:
        return mask
    bw = (t1 - t0) / w
    # The series at each column edge, where the edge lies within the samples and not in
    # a gap: the line between samples, shared by the two columns either side.
    edges = t0 + bw * np.arange(w + 1)
    ye = np.interp(edges, t, y)
    after = np.searchsorted(t, edges, side="right")
    inside = (edges >= t[0]) & (edges <= t[-1])
    span = np.zeros(w + 1)
    mid = inside & (after > 0) & (after < len(t))
    span[mid] = t[after[mid]] - t[after[mid] - 1]
    valid_e = inside & (span <= gap_s)
    lo = np.full(w, np.inf)
    hi = np.full(w, -np.inf)
    left_ok, right_ok = valid_e[:-1], valid_e[1:]
    lo = np.where(left_ok, np.minimum(lo, ye[:-1]), lo)
    hi = np.where(left_ok, np.maximum(hi, ye[:-1]), hi)
    lo = np.where(right_ok, np.minimum(lo, ye[1:]), lo)
    hi = np.where(right_ok, np.maximum(hi, ye[1:]), hi)
    # The samples themselves, column by column.
    col = np.floor((t - t0) / bw).astype(np.int64)
    keep = (col >= 0) & (col < w)
    col, ys = col[keep], y[keep]
    if len(col):
        # t increases, so the columns do: each run of one column starts where it changes.
        starts = np.concatenate(([0], np.flatnonzero(np.diff(col)) + 1))
        cols = col[starts]
        lo[cols] = np.minimum(lo[cols], np.minimum.reduceat(ys, starts))
        hi[cols] = np.maximum(hi[cols], np.maximum.reduceat(ys, starts))
    lit = np.isfinite(lo)
    scale = h / (y1 - y0)
    top = np.clip(np.floor((y1 - hi) * scale), 0, h - 1)
    bottom = np.clip(np.floor((y1 - lo) * scale), 0, h - 1)
    rows = np.arange(h)[:, None]
    mask[:] = lit[None, :] & (rows >= top[None, :]) & (rows <= bottom[None, :])
    return mask


def bits(mask: Mask) -> npt.NDArray[np.uint8]:
    """The Braille bits (..., height, width) of pixel masks (..., 4 height, 2 width)."""
    *lead, h4, w2 = mask.shape
    cells = mask.reshape(*lead, h4 // 4, 4, w2 // 2, 2)
    out = np.zeros((*lead, h4 // 4, w2 // 2), dtype=np.uint8)
    for dy in range(4):
        for dx in range(2):
            out |= cells[..., dy, :, dx].astype(np.uint8) * np.uint8(DOT_BITS[dy][dx])
    return out


def points(
    t: Array,
    y: Array,
    width: int,
    height: int,
    t_range: tuple[float, float],
    y_range: tuple[float, float],
) -> Mask:
    """The pixels of the samples alone, one dot each (a noisy measurement as a cloud)."""
    w, h = 2 * width, 4 * height
    mask = np.zeros((h, w), dtype=np.bool_)
    t0, t1 = t_range
    y0, y1 = y_range
    if w == 0 or h == 0 or not t1 > t0 or not y1 > y0:
        return mask
    ok = np.isfinite(t) & np.isfinite(y) & (t >= t0) & (t <= t1)
    col = np.minimum(np.floor((t[ok] - t0) / (t1 - t0) * w), w - 1).astype(np.int64)
    row = np.clip(np.floor((y1 - y[ok]) * (h / (y1 - y0))), 0, h - 1).astype(np.int64)
    mask[row, col] = True
    return mask


def cells(masks: Sequence[Mask]) -> tuple[list[str], npt.NDArray[np.int8]]:
    """Characters (one string per row) of the series' masks drawn in order, and the
    index of the series that owns each cell (-1: empty). A cell shows the dots of its
    owner only, so a line drawn later stays readable across a cloud drawn before it."""
    if not masks:
        return [], np.zeros((0, 0), dtype=np.int8)
    every = bits(np.stack(masks))  # (series, height, width)
    lit = every != 0
    # The last series lit in each cell owns it.
    last = len(masks) - 1 - np.argmax(lit[::-1], axis=0)
    owner = np.where(lit.any(axis=0), last, -1).astype(np.int8)
    shown = np.take_along_axis(every, np.maximum(owner, 0)[None], axis=0)[0]
    shown[owner < 0] = 0
    rows = ["".join(_CHARS[v] for v in row) for row in shown.tolist()]
    return rows, owner


def nice_range(lo: float, hi: float, min_span: float) -> tuple[float, float]:
    """A range holding [lo, hi] with some room, at least ``min_span`` wide, its ends on
    a 1-2-5 step (so the axis labels are round numbers)."""
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return -min_span / 2, min_span / 2
    mid, span = (lo + hi) / 2, max(hi - lo, min_span)
    lo, hi = mid - span * 0.6, mid + span * 0.6
    raw = (hi - lo) / 4
    mag = 10 ** math.floor(math.log10(raw))
    step = next(s * mag for s in (1, 2, 5, 10) if s * mag >= raw)
    return math.floor(lo / step) * step, math.ceil(hi / step) * step
