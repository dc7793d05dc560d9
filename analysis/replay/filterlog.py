"""A log's filter, ready to replay: the robot's inputs, state and parameters per row.

:func:`filter_log` takes from a log's BALANCE_STATE rows what the robot's filter saw
(the gyro rate and the accelerometer angle), what it logged (its posterior, innovation
and variance, mode), the parameters in force at each row and where the filter restarted
(:mod:`analysis.replay.restarts`).

The parameters (KF_Q_ANGLE, KF_Q_BIAS, KF_R, KF_P0) are the log's, changed where a
PARAM_VALUE comes in the log (in file order: the robot logs the echo before the first
tick that uses the new value, and a recorder receives them in that order). The step is
1 / LOOP_RATE, as on the robot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from analysis.errors import MissingDataError
from analysis.load import Log, Table
from analysis.replay.batches import (
    BATCH_TABLE,
    Decimation,
    decimation,
    loop_period_us,
    param_series_by_carrier,
    with_batches,
)
from analysis.replay.restarts import A_RESET, find_restarts
from protocol.log.segments import Segment, find_segments, nominal_period_us, segment_starts
from protocol.messages import BalanceMode
from protocol.robot.filter import FILTER_DEFAULTS, FILTER_PARAMS
from protocol.robot.modes import MOTOR_MODE_VALUES


@dataclass
class FilterLog:
    """The filter's side of a log's BALANCE_STATE rows, shape (n,) each, SI units: the
    filter's inputs ``u`` (gyro rate) and ``z`` (accelerometer angle), and what a replay
    needs of the rest (the logged innovations only say where the filter restarted).

    ``seed`` (5, n): the logged posterior (pitch rad, bias rad/s, P00, P01, P11).
    ``q_angle``, ``q_bias``, ``r``, ``p0``: the parameters in force per row, in the
    KF_ parameters' units (deg^2/s, deg^2/s^3, deg^2, deg^2). ``action``: A_* flags.

    What the log holds, it holds in the log's own precision: the logged state as float32
    where the log's columns are (:func:`analysis.load.streamed.load_streamed`), a
    parameter that never changes as one value seen at every row (a read-only view), the
    mode and flags in the smallest integer that holds them; every computation reads them
    as float64 (int64), so the results are those of float64 columns.
    """

    time_us: NDArray[np.int64]
    u: NDArray[np.floating[Any]]
    z: NDArray[np.floating[Any]]
    dt_s: float
    seed: NDArray[np.floating[Any]]
    mode: NDArray[np.integer[Any]]
    flags: NDArray[np.integer[Any]]
    q_angle: NDArray[np.float64]
    q_bias: NDArray[np.float64]
    r: NDArray[np.float64]
    p0: NDArray[np.float64]
    action: NDArray[np.int8]
    segments: list[Segment]
    unexplained: NDArray[np.int64]
    """Rows where the filter state was set from outside (reseeded from the log)."""
    startup_resets: int
    releases: int
    log_time_ns: NDArray[np.int64] | None = None
    """Each row's log time and sequence (its carrier's: BALANCE_STATE, or the batch)."""
    sequence: NDArray[np.int64] | None = None
    decimation: Decimation | None = None
    """BALANCE_STATE against the loop, and how much the batches filled in."""
    from_batches: bool = False
    """Whether the rows are BALANCE_STATE's joined with BALANCE_FILTER_INPUTS'."""

    def __len__(self) -> int:
        return int(self.u.shape[0])


def param_series(
    log: Log, table: Table, names: tuple[str, ...], restarts: tuple[int, ...] = ()
) -> dict[str, NDArray[np.float64]]:
    """Each parameter's value in force at every row of ``table``, shape (n,).

    A PARAM_VALUE applies from the first row after it in the file (by MCAP sequence,
    or by log time when the writer left no sequence). At a robot restart (rows
    ``restarts``) the values go back to those at the start of the log: a robot boots
    with its stored parameters, which are what the log began with unless they were
    saved in between. A parameter that keeps one value is that value seen at every row (a
    read-only view, no memory per row)."""
    n = len(table)
    start = {name: log.params.get(name, FILTER_DEFAULTS.get(name, math.nan)) for name in names}
    seq = table.sequence
    by_sequence = n > 1 and bool(np.all(seq[1:] > seq[:-1])) and int(seq[0]) > 0
    events: list[tuple[int, int, int, str, float]] = []
    for c in log.param_changes:
        if c.name not in start:
            continue
        if by_sequence:
            at = int(np.searchsorted(seq, c.sequence, side="right"))
        else:
            at = int(np.searchsorted(table.log_time_ns, c.log_time_ns, side="left"))
        events.append((at, 1, len(events), c.name, c.value))
    for at in restarts:
        events.extend((at, 0, 0, name, v) for name, v in start.items())
    changed = {name for _at, _p, _o, name, value in events if value != start[name]}
    out = {
        name: np.full(n, v) if name in changed else np.broadcast_to(np.float64(v), (n,))
        for name, v in start.items()
    }
    # At one row a restart comes first, then the changes logged after it, in file order.
    for at, _prio, _order, name, value in sorted(events):
        if name in changed:
            out[name][at:] = value
    return out


#: The BALANCE_STATE fields a replay reads.
FILTER_FIELDS: Final = (
    "time_usec",
    "accel_pitch",
    "gyro_rate",
    "pitch",
    "gyro_bias",
    "cov_angle",
    "cov_angle_bias",
    "cov_bias",
    "innovation",
    "innovation_var",
    "mode",
    "flags",
)


def _float(a: NDArray[Any]) -> NDArray[np.floating[Any]]:
    """A float column as it is stored (float32 or float64), contiguous."""
    return np.ascontiguousarray(a, dtype=a.dtype if a.dtype.kind == "f" else np.float64)


def _small_int(a: NDArray[Any]) -> NDArray[np.integer[Any]]:
    """An integer column in the smallest signed type that holds its values."""
    a = np.asarray(a, dtype=np.int64)
    if a.size == 0:
        return a
    lo, hi = int(a.min()), int(a.max())
    for t in (np.int8, np.int16, np.int32):
        info = np.iinfo(t)
        if info.min <= lo and hi <= info.max:
            return a.astype(t)
    return a


def filter_log(log: Log, *, consume: bool = False) -> FilterLog:
    """Prepare the replay of ``log``'s BALANCE_STATE rows.

    With ``consume`` the columns the replay takes are taken out of the log's table as
    they are converted, so the log and its replay are not held side by side (for a log
    read for this replay alone).

    Raises MissingDataError for a log without BALANCE_STATE or without the filter's
    inputs (the accelerometer angle and the gyro rate) and state."""
    table = log.table("BALANCE_STATE")
    batches = log.tables.get(BATCH_TABLE)
    dec = None
    if "time_usec" in table.columns and len(table) > 1:
        dec = decimation(table, batches, log.params)
    joined = False
    if dec is not None and dec.decimated and batches is not None and len(batches):
        loop_us = loop_period_us(log.params, np.asarray(table.columns["time_usec"]))
        table = with_batches(table, batches, loop_us)
        joined = True
    cols = table.columns
    missing = [f for f in FILTER_FIELDS if f not in cols and f != "flags"]
    if not missing:
        missing = [
            f for f in ("accel_pitch", "gyro_rate", "pitch", "cov_angle") if np.isnan(cols[f]).all()
        ]
    if missing:
        raise MissingDataError(
            f"{log.path}: BALANCE_STATE lacks the filter's inputs and state"
            f" ({', '.join(missing)}): nothing to replay"
        )

    def take(name: str) -> NDArray[Any]:
        return cols.pop(name) if consume else cols[name]

    t = np.asarray(take("time_usec"), dtype=np.int64)
    period_us = loop_us if joined else nominal_period_us(t, log.params)
    rate = float(log.params.get("LOOP_RATE", 0.0) or 0.0)
    dt = 1.0 / rate if rate > 0 else period_us * 1e-6
    segs = find_segments(t, period_us)
    restarts = tuple(sg.start for sg in segs if sg.begins_with == "restart")
    n = len(table)
    seed_fields = ("pitch", "gyro_bias", "cov_angle", "cov_angle_bias", "cov_bias")
    # The logged state in the log's precision: float32 where every column of it is.
    narrow = all(cols[f].dtype == np.float32 for f in seed_fields)
    seed = np.empty((5, n), dtype=np.float32 if narrow else np.float64)
    for i, f in enumerate(seed_fields):
        seed[i] = take(f)
    u, z, y, s_var = (
        _float(take(f)) for f in ("gyro_rate", "accel_pitch", "innovation", "innovation_var")
    )
    mode = _small_int(take("mode"))
    flags = _small_int(take("flags") if "flags" in cols else np.zeros(n, dtype=np.int64))
    if joined:
        start = {k: log.params.get(k, FILTER_DEFAULTS.get(k, math.nan)) for k in FILTER_PARAMS}
        changes = [(c.sequence, c.name, c.value) for c in log.param_changes]
        ps = param_series_by_carrier(start, changes, table.sequence)
    else:
        ps = param_series(log, table, FILTER_PARAMS, restarts)

    starts = segment_starts(segs, n)
    prev_mode = np.concatenate([[-1], mode[:-1]])
    startup = int(BalanceMode.STARTUP)
    reset = (mode == startup) & (prev_mode != startup) & ~starts
    release = (prev_mode == startup) & np.isin(mode, MOTOR_MODE_VALUES) & ~starts
    del prev_mode
    found = find_restarts(
        starts,
        reset,
        release,
        seed,
        u,
        z,
        y,
        s_var,
        dt,
        ps["KF_Q_ANGLE"],
        ps["KF_Q_BIAS"],
        ps["KF_R"],
        ps["KF_P0"],
    )
    return FilterLog(
        time_us=t,
        u=u,
        z=z,
        dt_s=dt,
        seed=seed,
        mode=mode,
        flags=flags,
        q_angle=ps["KF_Q_ANGLE"],
        q_bias=ps["KF_Q_BIAS"],
        r=ps["KF_R"],
        p0=ps["KF_P0"],
        action=found.action,
        segments=segs,
        unexplained=found.unexplained,
        startup_resets=found.startup_resets,
        releases=found.releases,
        log_time_ns=table.log_time_ns,
        sequence=table.sequence,
        decimation=dec,
        from_batches=joined,
    )


def filter_inputs(
    gyro_rate_rad_s: NDArray[np.float64],
    accel_pitch_rad: NDArray[np.float64],
    dt_s: float,
    q_angle: float,
    q_bias: float,
    r: float,
    p0: float,
) -> FilterLog:
    """The filter's inputs alone, as a log of one segment from the boot state: the gyro
    rate (rad/s) and the accelerometer angle (rad) per sample, shape (n,), one step
    ``dt_s`` (s) and the parameters (KF_ units: deg^2/s, deg^2/s^3, deg^2, deg^2). The
    logged state it lacks is NaN, so its replay is the robot's filter from boot."""
    u = np.ascontiguousarray(gyro_rate_rad_s, dtype=np.float64)
    z = np.ascontiguousarray(accel_pitch_rad, dtype=np.float64)
    if u.ndim != 1 or u.shape != z.shape:
        raise ValueError(f"gyro and accel arrays must have one shape (n,): {u.shape}, {z.shape}")
    n = u.shape[0]
    action = np.zeros(n, dtype=np.int8)
    action[:1] = A_RESET
    return FilterLog(
        time_us=np.round(np.arange(n) * dt_s * 1e6).astype(np.int64),
        u=u,
        z=z,
        dt_s=dt_s,
        seed=np.full((5, n), np.nan),
        mode=np.zeros(n, dtype=np.int64),
        flags=np.zeros(n, dtype=np.int64),
        q_angle=np.full(n, float(q_angle)),
        q_bias=np.full(n, float(q_bias)),
        r=np.full(n, float(r)),
        p0=np.full(n, float(p0)),
        action=action,
        segments=[Segment(0, n, 0.0, (n - 1) * dt_s if n else 0.0, "start")],
        unexplained=np.zeros(0, dtype=np.int64),
        startup_resets=0,
        releases=0,
    )
