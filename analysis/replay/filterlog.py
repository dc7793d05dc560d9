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
from typing import Final

import numpy as np
from numpy.typing import NDArray

from analysis.errors import MissingDataError
from analysis.load import Log, Table
from analysis.replay.restarts import A_RESET, find_restarts
from protocol.log.segments import Segment, find_segments, nominal_period_us, segment_starts
from protocol.messages import BalanceMode
from protocol.robot.filter import FILTER_DEFAULTS, FILTER_PARAMS
from protocol.robot.modes import MOTOR_MODE_VALUES


@dataclass
class FilterLog:
    """The filter's side of a log's BALANCE_STATE rows, shape (n,) each, SI units.

    ``seed`` (5, n): the logged posterior (pitch rad, bias rad/s, P00, P01, P11).
    ``q_angle``, ``q_bias``, ``r``, ``p0``: the parameters in force per row, in the
    KF_ parameters' units (deg^2/s, deg^2/s^3, deg^2, deg^2). ``action``: A_* flags.
    """

    time_us: NDArray[np.int64]
    u: NDArray[np.float64]
    z: NDArray[np.float64]
    dt_s: float
    seed: NDArray[np.float64]
    innovation: NDArray[np.float64]
    innovation_var: NDArray[np.float64]
    mode: NDArray[np.int64]
    flags: NDArray[np.int64]
    q_angle: NDArray[np.float64]
    q_bias: NDArray[np.float64]
    r: NDArray[np.float64]
    p0: NDArray[np.float64]
    action: NDArray[np.int64]
    segments: list[Segment]
    unexplained: NDArray[np.int64]
    """Rows where the filter state was set from outside (reseeded from the log)."""
    startup_resets: int
    releases: int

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
    saved in between."""
    n = len(table)
    start = {name: log.params.get(name, FILTER_DEFAULTS.get(name, math.nan)) for name in names}
    out = {name: np.full(n, v) for name, v in start.items()}
    seq = table.sequence
    by_sequence = n > 1 and bool(np.all(seq[1:] > seq[:-1])) and int(seq[0]) > 0
    events: list[tuple[int, int, int, str, float]] = []
    for c in log.param_changes:
        if c.name not in out:
            continue
        if by_sequence:
            at = int(np.searchsorted(seq, c.sequence, side="right"))
        else:
            at = int(np.searchsorted(table.log_time_ns, c.log_time_ns, side="left"))
        events.append((at, 1, len(events), c.name, c.value))
    for at in restarts:
        events.extend((at, 0, 0, name, v) for name, v in start.items())
    # At one row a restart comes first, then the changes logged after it, in file order.
    for at, _prio, _order, name, value in sorted(events):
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


def filter_log(log: Log) -> FilterLog:
    """Prepare the replay of ``log``'s BALANCE_STATE rows.

    Raises MissingDataError for a log without BALANCE_STATE or without the filter's
    inputs (the accelerometer angle and the gyro rate) and state."""
    table = log.table("BALANCE_STATE")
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
    t = np.asarray(cols["time_usec"], dtype=np.int64)
    period_us = nominal_period_us(t, log.params)
    rate = float(log.params.get("LOOP_RATE", 0.0) or 0.0)
    dt = 1.0 / rate if rate > 0 else period_us * 1e-6
    segs = find_segments(t, period_us)
    restarts = tuple(sg.start for sg in segs if sg.begins_with == "restart")
    n = len(table)
    seed = np.vstack(
        [
            cols["pitch"],
            cols["gyro_bias"],
            cols["cov_angle"],
            cols["cov_angle_bias"],
            cols["cov_bias"],
        ]
    ).astype(np.float64)
    u = np.ascontiguousarray(cols["gyro_rate"], dtype=np.float64)
    z = np.ascontiguousarray(cols["accel_pitch"], dtype=np.float64)
    y = np.asarray(cols["innovation"], dtype=np.float64)
    s_var = np.asarray(cols["innovation_var"], dtype=np.float64)
    mode = np.asarray(cols["mode"], dtype=np.int64)
    flags = np.asarray(cols.get("flags", np.zeros(n, dtype=np.int64)), dtype=np.int64)
    ps = param_series(log, table, FILTER_PARAMS, restarts)

    starts = segment_starts(segs, n)
    prev_mode = np.concatenate([[-1], mode[:-1]])
    startup = int(BalanceMode.STARTUP)
    reset = (mode == startup) & (prev_mode != startup) & ~starts
    release = (prev_mode == startup) & np.isin(mode, MOTOR_MODE_VALUES) & ~starts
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
        seed=np.ascontiguousarray(seed),
        innovation=y,
        innovation_var=s_var,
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
    action = np.zeros(n, dtype=np.int64)
    action[:1] = A_RESET
    nan = np.full(n, np.nan)
    return FilterLog(
        time_us=np.round(np.arange(n) * dt_s * 1e6).astype(np.int64),
        u=u,
        z=z,
        dt_s=dt_s,
        seed=np.full((5, n), np.nan),
        innovation=nan,
        innovation_var=nan,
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
