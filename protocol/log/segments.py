"""Telemetry segments: where a log's robot time runs on without a break.

A segment ends where samples are missing (a *gap*: the robot time jumps by more than
1.5 periods; a link lost them or the recorder did) or where the robot time goes back
(a *restart*: the robot rebooted and its clock began again) or repeats (a duplicated
frame). Within a segment every row follows the previous one by one period, so a replay
can run the filter straight through it; at a segment's start it restarts from the
logged state and covariance.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

Boundary = Literal["start", "gap", "restart", "repeat"]
GAP_FACTOR = 1.5


@dataclass(frozen=True)
class Segment:
    """Rows ``start`` .. ``stop`` - 1 of a table, robot time ``t0_s`` .. ``t1_s``.

    ``begins_with`` says why a segment begins there; ``missing`` counts the samples
    lost in the gap before it (0 unless a gap)."""

    start: int
    stop: int
    t0_s: float
    t1_s: float
    begins_with: Boundary
    missing: int = 0

    @property
    def rows(self) -> int:
        return self.stop - self.start

    @property
    def duration_s(self) -> float:
        return self.t1_s - self.t0_s


def nominal_period_us(time_us: ArrayLike, params: Mapping[str, float] | None = None) -> float:
    """The sample period (us): 1 / LOOP_RATE (or TEL_STATE_HZ when set) from the
    parameters, else the median step of ``time_us``."""
    if params:
        tel = float(params.get("TEL_STATE_HZ", 0.0) or 0.0)
        rate = tel if tel > 0 else float(params.get("LOOP_RATE", 0.0) or 0.0)
        if rate > 0:
            return 1e6 / rate
    t = np.asarray(time_us, dtype=np.int64)
    d = np.diff(t)
    d = d[d > 0]
    return float(np.median(d, overwrite_input=True)) if d.size else 0.0


def row_period_us(time_us: ArrayLike, params: Mapping[str, float] | None = None) -> float:
    """The period the rows themselves come at (us): the whole number of the robot's loop
    ticks (1 / LOOP_RATE) nearest the lower quartile of their steps; without LOOP_RATE,
    that quartile itself. The robot's on-board log holds every tick whatever TEL_STATE_HZ
    says, and a recording holds what the line granted, which no parameter says; the
    lower quartile is a step between two rows both kept unless a link lost three rows
    in four. None or one row: :func:`nominal_period_us`."""
    t = np.asarray(time_us, dtype=np.int64)
    d = np.diff(t)
    d = d[d > 0]
    if not d.size:
        return nominal_period_us(t, params)
    q = float(np.quantile(d, 0.25, overwrite_input=True))  # d is this function's own
    rate = float((params or {}).get("LOOP_RATE", 0.0) or 0.0)
    if rate <= 0:
        return q
    loop_us = 1e6 / rate
    return loop_us * max(1, round(q / loop_us))


def find_segments(
    time_us: ArrayLike, period_us: float, gap_factor: float = GAP_FACTOR
) -> list[Segment]:
    """Split rows with robot times ``time_us`` (shape (n,), us) into segments."""
    t = np.asarray(time_us, dtype=np.int64)
    n = t.shape[0]
    if n == 0:
        return []
    d = np.diff(t)
    limit = gap_factor * period_us if period_us > 0 else np.inf
    cut = np.flatnonzero((d <= 0) | (d > limit)) + 1
    starts = np.concatenate([[0], cut])
    stops = np.concatenate([cut, [n]])
    out = []
    for a, b in zip(starts.tolist(), stops.tolist(), strict=True):
        kind: Boundary = "start"
        missing = 0
        if a > 0:
            step = int(t[a] - t[a - 1])
            if step < 0:
                kind = "restart"
            elif step == 0:
                kind = "repeat"
            else:
                kind = "gap"
                missing = max(0, round(step / period_us) - 1) if period_us > 0 else 0
        out.append(Segment(a, b, t[a] * 1e-6, t[b - 1] * 1e-6, kind, missing))
    return out


def segment_starts(segments: list[Segment], n: int) -> NDArray[np.bool_]:
    """A mask, shape (n,), true at the first row of every segment."""
    mask = np.zeros(n, dtype=np.bool_)
    for s in segments:
        mask[s.start] = True
    return mask


def epochs(time_us: ArrayLike) -> NDArray[np.int64]:
    """A number per row that grows by one wherever the robot time goes back (a restart):
    rows of one boot share it."""
    t = np.asarray(time_us, dtype=np.int64)
    out = np.zeros(t.shape[0], dtype=np.int64)
    if t.shape[0] > 1:
        out[1:] = np.cumsum(np.diff(t) < 0)
    return out


def never_back(t: NDArray[np.int64]) -> bool:
    """Whether the times ``t`` never go back (one boot), a block at a time."""
    for lo in range(0, t.shape[0], 1 << 16):
        hi = min(t.shape[0], lo + (1 << 16) + 1)
        if bool(np.any(t[lo + 1 : hi] < t[lo : hi - 1])):
            return False
    return True


def same_rows(time_a: ArrayLike, time_b: ArrayLike) -> bool:
    """Whether :func:`match_rows` matches each row of A with B's row of the same number:
    the same times on both sides, always rising (an on-board log's tables, written a
    row of each a tick). Checked a block at a time, without the searches' arrays."""
    ta, tb = np.asarray(time_a), np.asarray(time_b)
    if ta.shape != tb.shape or not np.array_equal(ta, tb):
        return False
    for lo in range(0, ta.shape[0], 1 << 16):
        hi = min(ta.shape[0], lo + (1 << 16) + 1)
        if bool(np.any(ta[lo + 1 : hi] <= ta[lo : hi - 1])):
            return False
    return True


def match_rows(time_a: ArrayLike, time_b: ArrayLike) -> NDArray[np.int64]:
    """For each row of table A, the row of table B with the same robot time in the same
    boot (see :func:`epochs`), or -1. Both tables in file order, shape (n_a,) out."""
    ta = np.asarray(time_a, dtype=np.int64)
    tb = np.asarray(time_b, dtype=np.int64)
    out = np.full(ta.shape[0], -1, dtype=np.int64)
    if ta.size == 0 or tb.size == 0:
        return out
    if same_rows(ta, tb):
        out[:] = np.arange(ta.shape[0])
        return out
    if never_back(ta) and never_back(tb):
        # One boot on both sides (the common case): the times are the keys, already in
        # order; a search without the keys' copies.
        at = np.searchsorted(tb, ta)
        np.minimum(at, tb.shape[0] - 1, out=at)
        hit = tb[at] == ta
        out[hit] = at[hit]
        return out
    ea, eb = epochs(ta), epochs(tb)
    # One key per (boot, time): boots far apart on one axis, then a sorted search.
    span = int(max(ta.max(), tb.max()) - min(ta.min(), tb.min())) + 1
    base = int(min(ta.min(), tb.min()))
    ka = ea * span + (ta - base)
    kb = eb * span + (tb - base)
    order = np.argsort(kb, kind="stable")
    sorted_b = kb[order]
    idx = np.clip(np.searchsorted(sorted_b, ka), 0, sorted_b.shape[0] - 1)
    hit = sorted_b[idx] == ka
    out[hit] = order[idx[hit]]
    return out
