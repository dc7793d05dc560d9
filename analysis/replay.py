"""The robot's Kalman filter folded over a log: exact replay and the kernels of tuning.

The filter step is the robot's own (:func:`sim_robot.estimator.kf_step`); this module
only decides, row by row of BALANCE_STATE, what the robot's filter started from:

- the first row of a segment (see :mod:`analysis.segments`): the logged posterior
  (estimate and covariance), since the rows before it are missing;
- the first row in STARTUP mode after another mode: the filter restarted as at boot
  (angle 0, bias 0, covariance KF_P0 I), then the step;
- the row where STARTUP ends in a motor mode (the release): after the step, the bias is
  set to the gyro average of the hold, which that row logs;
- any other row where the logged prior (measurement less innovation, and the
  innovation variance less R) does not follow from the previous logged posterior: the
  state was set from outside (a robot lifted up by hand in the simulator, a start-up
  without a hold); the logged posterior, counted as an unexplained restart;
- otherwise the previous posterior.

The parameters (KF_Q_ANGLE, KF_Q_BIAS, KF_R, KF_P0) are the log's, changed where a
PARAM_VALUE comes in the log (in file order: the robot logs the echo before the first
tick that uses the new value, and a recorder receives them in that order). The step is
1 / LOOP_RATE, as on the robot. With the logged parameters the fold reproduces the
logged estimate to float32 precision on every segment; with others, it is the
re-filtering the robot would have done.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
from numba import prange
from numpy.typing import NDArray

from analysis._jit import njit, njit_parallel
from analysis.errors import MissingDataError
from analysis.load import Log, Table
from analysis.segments import Segment, find_segments, nominal_period_us, segment_starts
from protocol.messages import BalanceMode
from protocol.robot.filter import FILTER_DEFAULTS, FILTER_PARAMS
from protocol.robot.modes import MOTOR_MODE_VALUES
from sim_robot.estimator import DEG2, kf_boot, kf_step

A_STEP: Final = 0
A_RESEED: Final = 1
A_RESET: Final = 2
A_SETBIAS: Final = 4

#: The replay identity the tests hold: max |replayed - logged pitch|, rad.
REPLAY_TOLERANCE_RAD: Final = 1e-6
# A logged prior further than this from the step of the previous logged posterior means
# the state was set from outside (rad; float32 rounding of the logged values is ~1e-8).
_PRIOR_JUMP_RAD: Final = 1e-6
_PRIOR_JUMP_REL_P: Final = 1e-3
OUT_KEYS: Final = ("pitch", "bias", "P00", "P01", "P11", "innovation", "S")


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

    action = np.zeros(n, dtype=np.int64)
    starts = segment_starts(segs, n)
    action[starts] = A_RESEED
    prev_mode = np.concatenate([[-1], mode[:-1]])
    startup = int(BalanceMode.STARTUP)
    reset = (mode == startup) & (prev_mode != startup) & ~starts
    release = (prev_mode == startup) & np.isin(mode, MOTOR_MODE_VALUES) & ~starts
    action[reset] |= A_RESET
    action[release] |= A_SETBIAS

    # The logged prior of each row against the step of the previous row's posterior
    # (or of the restart state after a reset): one compiled pass, no temporaries.
    jump = np.zeros(n, dtype=np.bool_)
    _prior_jumps(
        seed,
        u,
        z,
        y,
        s_var,
        dt,
        ps["KF_Q_ANGLE"] * DEG2,
        ps["KF_R"] * DEG2,
        ps["KF_P0"] * DEG2,
        reset,
        jump,
    )
    jump &= ~starts
    unexplained = np.flatnonzero(jump)
    action[unexplained] = A_RESEED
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
        action=action,
        segments=segs,
        unexplained=unexplained.astype(np.int64),
        startup_resets=int(np.count_nonzero(reset & ~jump)),
        releases=int(np.count_nonzero(release & ~jump)),
    )


# ---------------------------------------------------------------- kernels
@njit
def _prior_jumps(
    seed: Any,
    u: Any,
    z: Any,
    y: Any,
    s_var: Any,
    dt: float,
    qa: Any,
    r: Any,
    p0: Any,
    reset: Any,
    out: Any,
) -> None:
    for k in range(1, u.shape[0]):
        if reset[k]:
            th, b, p00, p01, p11 = kf_boot(p0[k])
        else:
            th, b = seed[0, k - 1], seed[1, k - 1]
            p00, p01, p11 = seed[2, k - 1], seed[3, k - 1], seed[4, k - 1]
        prior_th = th + dt * (u[k] - b)
        prior_p00 = p00 + dt * (dt * p11 - 2.0 * p01 + qa[k])
        logged_p00 = s_var[k] - r[k]
        d_th = abs(prior_th - (z[k] - y[k]))
        d_p = abs(prior_p00 - logged_p00)
        # NaN compares false: a row without a logged prior is not a jump.
        out[k] = d_th > _PRIOR_JUMP_RAD or d_p > _PRIOR_JUMP_REL_P * abs(logged_p00) + 1e-15


@njit
def _start(
    a: int, k: int, seed: Any, p0: Any, th: float, b: float, p00: float, p01: float, p11: float
) -> tuple[float, float, float, float, float]:
    """The filter state before row ``k``'s step: the logged posterior (A_RESEED), the
    boot state (A_RESET), or the running one."""
    if a & A_RESEED:
        return seed[0, k], seed[1, k], seed[2, k], seed[3, k], seed[4, k]
    if a & A_RESET:
        return kf_boot(p0[k])
    return th, b, p00, p01, p11


@njit
def _fold(
    u: Any,
    z: Any,
    dt: float,
    action: Any,
    seed: Any,
    qa: Any,
    qb: Any,
    r: Any,
    p0: Any,
    out: Any,
) -> None:
    th = 0.0
    b = 0.0
    p00 = 0.0
    p01 = 0.0
    p11 = 0.0
    for k in range(u.shape[0]):
        a = action[k]
        th, b, p00, p01, p11 = _start(a, k, seed, p0, th, b, p00, p01, p11)
        if a & A_RESEED:
            y = np.nan
            s = np.nan
        else:
            th, b, p00, p01, p11, y, s, _, _ = kf_step(
                th, b, p00, p01, p11, u[k], z[k], dt, qa[k], qb[k], r[k]
            )
        if a & A_SETBIAS:
            b = seed[1, k]
        out[0, k] = th
        out[1, k] = b
        out[2, k] = p00
        out[3, k] = p01
        out[4, k] = p11
        out[5, k] = y
        out[6, k] = s


@njit
def _nll_one(
    u: Any,
    z: Any,
    dt: float,
    action: Any,
    seed: Any,
    p0: Any,
    use: Any,
    qa: float,
    qb: float,
    r: float,
) -> tuple[float, int]:
    th = 0.0
    b = 0.0
    p00 = 0.0
    p01 = 0.0
    p11 = 0.0
    acc = 0.0
    count = 0
    # The covariance recursion does not depend on the data and reaches a fixed point,
    # bit for bit: from there on the gains and S are constants, and the step is the
    # same arithmetic as kf_step's on the state alone.
    steady = False
    k0 = k1 = s = log_s = 0.0
    for k in range(u.shape[0]):
        a = action[k]
        if a & (A_RESEED | A_RESET):
            steady = False
        th, b, p00, p01, p11 = _start(a, k, seed, p0, th, b, p00, p01, p11)
        if not a & A_RESEED:
            if steady:
                th = th + dt * (u[k] - b)
                y = z[k] - th
                th = th + k0 * y
                b = b + k1 * y
            else:
                th, b, n00, n01, n11, y, s, k0, k1 = kf_step(
                    th, b, p00, p01, p11, u[k], z[k], dt, qa, qb, r
                )
                steady = n00 == p00 and n01 == p01 and n11 == p11
                p00, p01, p11 = n00, n01, n11
                log_s = math.log(s)
            if use[k]:
                acc += log_s + y * y / s
                count += 1
        if a & A_SETBIAS:
            b = seed[1, k]
    return 0.5 * (acc + count * math.log(2.0 * math.pi)), count


@njit_parallel
def _nll_many(
    u: Any,
    z: Any,
    dt: float,
    action: Any,
    seed: Any,
    p0: Any,
    use: Any,
    qa: Any,
    qb: Any,
    r: Any,
    out: Any,
) -> None:
    for m in prange(qa.shape[0]):
        out[m], _ = _nll_one(u, z, dt, action, seed, p0, use, qa[m], qb[m], r[m])


def fold(
    fl: FilterLog,
    q_angle: float | NDArray[np.float64] | None = None,
    q_bias: float | NDArray[np.float64] | None = None,
    r: float | NDArray[np.float64] | None = None,
    z: NDArray[np.float64] | None = None,
) -> dict[str, NDArray[np.float64]]:
    """Run the robot's filter over the log: the logged parameters unless given (KF_
    units; a float for the whole log or shape (n,)), the logged measurement unless
    ``z`` is given. Returns OUT_KEYS -> shape (n,), SI; ``innovation`` and ``S`` are
    NaN on the rows where the fold restarted from the logged state."""
    n = len(fl)

    def series(v: float | NDArray[np.float64] | None, logged: NDArray[np.float64]) -> Any:
        arr = logged if v is None else np.broadcast_to(np.asarray(v, dtype=np.float64), (n,))
        return np.ascontiguousarray(arr * DEG2)

    out = np.empty((len(OUT_KEYS), n))
    _fold(
        fl.u,
        fl.z if z is None else np.ascontiguousarray(z, dtype=np.float64),
        fl.dt_s,
        fl.action,
        fl.seed,
        series(q_angle, fl.q_angle),
        series(q_bias, fl.q_bias),
        series(r, fl.r),
        np.ascontiguousarray(fl.p0 * DEG2),
        out,
    )
    return {k: out[i] for i, k in enumerate(OUT_KEYS)}


def negative_log_likelihood(
    fl: FilterLog,
    use: NDArray[np.bool_],
    q_angle: NDArray[np.float64],
    q_bias: NDArray[np.float64],
    r: NDArray[np.float64],
) -> NDArray[np.float64]:
    """-log L of the innovations on the rows ``use`` for each parameter set (KF_ units,
    shape (m,) each), computed for all sets at once on all cores. Shape (m,)."""
    qa = np.ascontiguousarray(np.atleast_1d(q_angle) * DEG2, dtype=np.float64)
    qb = np.ascontiguousarray(np.atleast_1d(q_bias) * DEG2, dtype=np.float64)
    rr = np.ascontiguousarray(np.atleast_1d(r) * DEG2, dtype=np.float64)
    out = np.empty(qa.shape[0])
    _nll_many(
        fl.u,
        fl.z,
        fl.dt_s,
        fl.action,
        fl.seed,
        np.ascontiguousarray(fl.p0 * DEG2),
        np.ascontiguousarray(use, dtype=np.bool_),
        qa,
        qb,
        rr,
        out,
    )
    return out


@dataclass(frozen=True)
class SegmentCheck:
    segment: Segment
    max_pitch_diff_rad: float
    max_bias_diff_rad_s: float


@dataclass(frozen=True)
class ReplayCheck:
    """How closely the replay with the logged parameters follows the logged estimate."""

    segments: list[SegmentCheck]
    max_pitch_diff_rad: float
    unexplained_restarts: int
    startup_resets: int
    releases: int

    @property
    def exact(self) -> bool:
        return self.max_pitch_diff_rad <= REPLAY_TOLERANCE_RAD


def check_replay(fl: FilterLog) -> ReplayCheck:
    """Replay with the logged parameters and compare with the logged estimate."""
    out = fold(fl)
    dp = np.abs(out["pitch"] - fl.seed[0])
    db = np.abs(out["bias"] - fl.seed[1])
    checks = [
        SegmentCheck(
            s,
            float(np.nanmax(dp[s.start : s.stop])) if s.rows else 0.0,
            float(np.nanmax(db[s.start : s.stop])) if s.rows else 0.0,
        )
        for s in fl.segments
    ]
    return ReplayCheck(
        checks,
        float(np.nanmax(dp)) if dp.size else 0.0,
        int(fl.unexplained.shape[0]),
        fl.startup_resets,
        fl.releases,
    )
