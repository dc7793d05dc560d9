"""The Braille plots, against closed forms (a flat line lights one pixel row, a full
cell is U+28FF) and against a second implementation: a plain pixel-by-pixel loop that
follows the rules of :func:`raster` one sample and one column at a time."""

from __future__ import annotations

import math

import numpy as np
import pytest

from groundstation.dashboard import braille

T_RANGE = (-10.0, 0.0)


def reference_raster(
    t: np.ndarray,
    y: np.ndarray,
    width: int,
    height: int,
    y_range: tuple[float, float],
    gap_s: float,
) -> np.ndarray:
    """The same pixels, column by column: the samples in the column and the line between
    samples at its two edges (unless the edge falls in a gap), lit bottom to top."""
    w, h = 2 * width, 4 * height
    t0, t1 = T_RANGE
    y0, y1 = y_range
    bw = (t1 - t0) / w
    out = np.zeros((h, w), dtype=bool)

    def at(edge: float) -> float | None:
        if edge < t[0] or edge > t[-1]:
            return None
        j = int(np.searchsorted(t, edge, side="right"))
        if 0 < j < len(t):
            if t[j] - t[j - 1] > gap_s:
                return None
            a = (edge - t[j - 1]) / (t[j] - t[j - 1])
            return float(y[j - 1] + a * (y[j] - y[j - 1]))
        return float(y[-1] if j >= len(t) else y[0])

    for c in range(w):
        values = [v for v in (at(t0 + c * bw), at(t0 + (c + 1) * bw)) if v is not None]
        values += [float(v) for tv, v in zip(t, y, strict=True) if math.floor((tv - t0) / bw) == c]
        if not values:
            continue
        top = min(h - 1, max(0, math.floor((y1 - max(values)) * h / (y1 - y0))))
        bottom = min(h - 1, max(0, math.floor((y1 - min(values)) * h / (y1 - y0))))
        out[top : bottom + 1, c] = True
    return out


def test_a_flat_line_lights_one_row_across() -> None:
    t = np.linspace(-10.0, 0.0, 2001)
    mask = braille.raster(t, np.full_like(t, 0.25), 40, 5, T_RANGE, (-1.0, 1.0))
    # y = 0.25 in [-1, 1] on 20 pixel rows: row floor((1 - 0.25) * 10) = 7.
    assert mask.shape == (20, 80)
    assert np.all(mask[7]) and mask.sum() == 80
    rows, owner = braille.cells([mask])
    # Pixel row 7 is the bottom dot row of the second cell row: dots 7 and 8.
    assert rows[1] == chr(0x2800 + 0x40 + 0x80) * 40 and set(rows[0]) == {braille.BLANK}
    assert np.all(owner[1] == 0) and np.all(owner[0] == -1)


def test_a_full_mask_is_all_dots() -> None:
    b = braille.bits(np.ones((8, 6), dtype=bool))
    assert b.shape == (2, 3) and np.all(b == 0xFF)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_raster_matches_a_pixel_by_pixel_loop(seed: int) -> None:
    rng = np.random.default_rng(seed)
    print(f"seed {seed}")
    n = int(rng.integers(2, 400))
    t = np.sort(rng.uniform(-12.0, 1.0, n))
    y = np.cumsum(rng.normal(0.0, 0.3, n))
    if n > 10:
        t[n // 2 :] += 0.5  # a gap in the middle
    y_range = (float(y.min()) - 0.5, float(y.max()) + 0.5)
    fast = braille.raster(t, y, 30, 6, T_RANGE, y_range, gap_s=0.3)
    slow = reference_raster(t, y, 30, 6, y_range, gap_s=0.3)
    assert np.array_equal(fast, slow)


def test_a_gap_is_left_blank_and_points_are_dots() -> None:
    t = np.concatenate([np.linspace(-10, -6, 401), np.linspace(-4, 0, 401)])
    y = np.zeros_like(t)
    mask = braille.raster(t, y, 50, 2, T_RANGE, (-1.0, 1.0), gap_s=0.25)
    lit = mask.any(axis=0)
    # 100 columns of 0.1 s: the gap from -6 to -4 s (columns 40 .. 59) is dark.
    assert lit[:40].all() and not lit[41:59].any() and lit[60:].all()
    ts, ys = np.array([-9.99, -5.0, 0.0]), np.array([0.9, 0.0, -0.9])
    pts = braille.points(ts, ys, 50, 2, T_RANGE, (-1.0, 1.0))
    assert pts.sum() == 3 and pts[0, 0] and pts[4, 50] and pts[7, 99]


def test_later_series_own_their_cells() -> None:
    a = np.zeros((4, 4), dtype=bool)
    a[0, :] = True
    b = np.zeros((4, 4), dtype=bool)
    b[3, 2:] = True
    rows, owner = braille.cells([a, b])
    # Cell 0 shows a's top dots only; cell 1 is b's (its bottom dots), a's hidden there.
    assert rows[0] == chr(0x2800 + 0x01 + 0x08) + chr(0x2800 + 0x40 + 0x80)
    assert owner.tolist() == [[0, 1]]


def _on_a_125_step(a: float, b: float) -> bool:
    """Whether a and b are whole multiples of one 1-2-5 step that cuts [a, b] in 2..12."""

    def whole(v: float) -> bool:
        return abs(v - round(v)) < 1e-9

    steps = (s * 10.0**k for k in range(-6, 6) for s in (1, 2, 5))
    return any(2 <= (b - a) / st <= 12 and whole(a / st) and whole(b / st) for st in steps)


@pytest.mark.parametrize(
    ("lo", "hi", "min_span"), [(-0.3, 0.7, 0.1), (0.0, 0.0, 2.0), (0.49, 0.51, 0.2), (-40, 3, 2)]
)
def test_nice_ranges_hold_the_data_on_round_steps(lo: float, hi: float, min_span: float) -> None:
    a, b = braille.nice_range(lo, hi, min_span)
    assert a <= lo and hi <= b and b - a >= min_span
    assert _on_a_125_step(a, b), (a, b)
