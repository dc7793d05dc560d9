"""BALANCE_STATE decimated, BALANCE_FILTER_INPUTS beside it: every tick again.

On a link that cannot carry BALANCE_STATE at the loop rate the robot sends it slower and
sends BALANCE_FILTER_INPUTS, ten ticks of the filter's input and measurement a message
(:mod:`sim_robot.filter_batch`). :func:`with_batches` joins the two into one row per
tick, in robot time: a tick with a BALANCE_STATE is that row; a tick only a batch
carries has the batch's gyro rate, accelerometer angle and mode, and no logged state
(NaN), so the replay steps through it and is compared with the log where BALANCE_STATE
is. A run of ticks begins where its first BALANCE_STATE is (the state and covariance a
replay starts from): the ticks before it, after a lost batch or at the start, cannot be
replayed and are left out, as a gap.

Each row keeps the sequence of the message that carried it: the robot sends a batch
before the PARAM_VALUE echo of a change, so a parameter applies to the rows whose
carrier came after it (:func:`param_series_by_carrier`).

:func:`decimation` says how a log's BALANCE_STATE compares with the loop, for the
analyser's plain words when the batches are missing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from protocol.log import Table
from protocol.log.segments import find_segments

BATCH_TABLE = "BALANCE_FILTER_INPUTS"
#: Fields of BALANCE_STATE a tick carried only by a batch lacks (NaN).
_STATE_ONLY = (
    "pitch",
    "gyro_bias",
    "cov_angle",
    "cov_angle_bias",
    "cov_bias",
    "innovation",
    "innovation_var",
)


@dataclass(frozen=True)
class Decimation:
    """BALANCE_STATE against the loop: its rate and the loop's (Hz), and the share of
    the loop's ticks the log has the filter's inputs of (BALANCE_STATE and batches)."""

    state_hz: float
    loop_hz: float
    covered: float
    batches: int

    @property
    def decimated(self) -> bool:
        return self.state_hz < 0.67 * self.loop_hz


def loop_period_us(params: dict[str, float], time_us: NDArray[np.int64]) -> float:
    """1 / LOOP_RATE (us), else the smallest common step of ``time_us``."""
    rate = float(params.get("LOOP_RATE", 0.0) or 0.0)
    if rate > 0:
        return 1e6 / rate
    d = np.diff(time_us)
    d = d[d > 0]
    return float(d.min()) if d.size else 0.0


def decimation(state: Table, batches: Table | None, params: dict[str, float]) -> Decimation:
    """How much of the loop a log's BALANCE_STATE (and batches) carry."""
    t = np.asarray(state.columns["time_usec"], dtype=np.int64)
    period = loop_period_us(params, t)
    loop_hz = 1e6 / period if period > 0 else math.nan
    d = np.diff(t)
    d = d[d > 0]
    state_hz = 1e6 / float(np.median(d)) if d.size else loop_hz
    nb = 0 if batches is None else len(batches)
    span = float(t[-1] - t[0]) if t.size > 1 else 0.0
    ticks = span / period + 1 if period > 0 and span > 0 else float(t.size)
    have = t.size
    if batches is not None and nb:
        have = np.union1d(_batch_times(batches, period), t).size
    return Decimation(state_hz, loop_hz, min(1.0, have / ticks) if ticks else 0.0, nb)


def _batch_times(batches: Table, period_us: float) -> NDArray[np.int64]:
    t0 = np.asarray(batches.columns["time_usec"], dtype=np.int64)
    count = np.asarray(batches.columns["count"], dtype=np.int64)
    k = np.concatenate([np.arange(c) for c in count.tolist()]) if t0.size else np.zeros(0)
    base = np.repeat(t0, count)
    return (base + np.round(k * period_us)).astype(np.int64)


def _batch_values(batches: Table, name: str) -> NDArray[np.float64]:
    count = np.asarray(batches.columns["count"], dtype=np.int64)
    out: list[float] = []
    for row, c in zip(batches.columns[name].tolist(), count.tolist(), strict=True):
        vals = list(row)[:c] if isinstance(row, list | tuple) else [math.nan] * c
        out.extend(math.nan if v is None else float(v) for v in vals)
    return np.asarray(out, dtype=np.float64)


def with_batches(state: Table, batches: Table, period_us: float) -> Table:
    """One row per tick the log has the filter's inputs of, BALANCE_STATE's columns
    (NaN where only a batch has the tick), in robot time; ``sequence`` and
    ``log_time_ns`` are each row's carrier's. Only the rows of the last boot-long run
    of time are joined: a log whose robot restarted keeps its BALANCE_STATE as it is."""
    st = np.asarray(state.columns["time_usec"], dtype=np.int64)
    bt = _batch_times(batches, period_us)
    if bt.size == 0 or st.size == 0 or np.any(np.diff(st) < 0):
        return state
    count = np.asarray(batches.columns["count"], dtype=np.int64)
    b_seq = np.repeat(batches.sequence, count)
    b_lt = np.repeat(batches.log_time_ns, count)
    b_mode = np.repeat(np.asarray(batches.columns["mode"], dtype=np.int64), count)
    bu = _batch_values(batches, "gyro_rate")
    bz = _batch_values(batches, "accel_pitch")
    # Ticks a batch has and no BALANCE_STATE row has (a duplicate batch once).
    only, first = np.unique(bt[~np.isin(bt, st)], return_index=True)
    idx = np.flatnonzero(~np.isin(bt, st))[first]
    t = np.concatenate([st, only])
    order = np.argsort(t, kind="stable")
    t = t[order]
    n_state = st.size
    is_state = order < n_state
    cols: dict[str, NDArray[np.float64] | NDArray[np.int64]] = {}
    for name, col in state.columns.items():
        col = np.asarray(col)
        if col.dtype == object:
            continue
        if name == "time_usec":
            continue
        fill: NDArray[np.float64] | NDArray[np.int64]
        if name == "gyro_rate":
            fill = bu[idx]
        elif name == "accel_pitch":
            fill = bz[idx]
        elif name == "mode":
            fill = b_mode[idx]
        elif col.dtype.kind in "iu":
            fill = np.zeros(only.size, dtype=np.int64)
        else:
            fill = np.full(only.size, np.nan)
        cols[name] = np.concatenate([col, fill.astype(col.dtype)])[order]
    cols["time_usec"] = t
    # Flags (the accelerometer's compensation) carry over from the last BALANCE_STATE.
    if "flags" in cols:
        last = np.maximum.accumulate(np.where(is_state, np.arange(t.size), -1))
        cols["flags"] = np.where(last >= 0, cols["flags"][np.maximum(last, 0)], 0)
    seq = np.concatenate([state.sequence, b_seq[idx]])[order]
    lt = np.concatenate([state.log_time_ns, b_lt[idx]])[order]
    keep = _from_first_state(t, is_state, period_us)
    return Table(
        state.name,
        {k: v[keep] for k, v in cols.items()},
        lt[keep],
        seq[keep],
        clock=state.clock,
        topic=state.topic,
    )


def _from_first_state(
    t: NDArray[np.int64], is_state: NDArray[np.bool_], period_us: float
) -> NDArray[np.bool_]:
    """Each run of ticks from its first BALANCE_STATE on (a replay starts there)."""
    keep = np.zeros(t.size, dtype=np.bool_)
    for seg in find_segments(t, period_us):
        hits = np.flatnonzero(is_state[seg.start : seg.stop])
        if hits.size:
            keep[seg.start + int(hits[0]) : seg.stop] = True
    return keep


def param_series_by_carrier(
    start: dict[str, float], changes: list[tuple[int, str, float]], sequence: NDArray[np.int64]
) -> dict[str, NDArray[np.float64]]:
    """Each parameter's value per row: the last change (sequence, name, value) whose
    sequence comes before the row's carrier's, else its value at the start."""
    out: dict[str, NDArray[np.float64]] = {}
    for name, v0 in start.items():
        mine = sorted((s, v) for s, n, v in changes if n == name)
        seqs = np.asarray([s for s, _ in mine], dtype=np.int64)
        vals = np.asarray([v0] + [v for _, v in mine], dtype=np.float64)
        out[name] = vals[np.searchsorted(seqs, sequence, side="left")]
    return out
