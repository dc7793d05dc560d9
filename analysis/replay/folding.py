"""The replay: the robot's filter step folded over a log, and how closely it follows.

Each row of :class:`~analysis.replay.filterlog.FilterLog` is the robot's own step
(:func:`sim_robot.estimator.kf_step`) from the state its restarts say
(:mod:`analysis.replay.restarts`). With the logged parameters the fold reproduces the
logged estimate to float32 precision on every segment (:func:`check_replay`); with
others, it is the re-filtering the robot would have done.
"""

from __future__ import annotations

from collections.abc import Collection, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from analysis._jit import njit
from analysis.replay.filterlog import FilterLog
from analysis.replay.restarts import after_step, restart, steps
from protocol.log.segments import Segment
from sim_robot.estimator import DEG2, kf_step

#: The replay identity the tests hold: max |replayed - logged pitch|, rad.
REPLAY_TOLERANCE_RAD: Final = 1e-6
OUT_KEYS: Final = ("pitch", "bias", "P00", "P01", "P11", "innovation", "S")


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
    lo: int,
    hi: int,
    state: Any,
    out: Any,
) -> None:
    # Rows lo..hi from ``state`` (th, b, P00, P01, P11), left there for the next rows;
    # row k's outputs in out[:, k - lo]. The parameters per row in KF_ units, as the log
    # has them: no SI copies of them.
    th = state[0]
    b = state[1]
    p00 = state[2]
    p01 = state[3]
    p11 = state[4]
    for k in range(lo, hi):
        a = action[k]
        th, b, p00, p01, p11 = restart(a, k, seed, p0, th, b, p00, p01, p11)
        if steps(a):
            th, b, p00, p01, p11, y, s, _, _ = kf_step(
                th,
                b,
                p00,
                p01,
                p11,
                float(u[k]),
                float(z[k]),
                dt,
                qa[k] * DEG2,
                qb[k] * DEG2,
                r[k] * DEG2,
            )
        else:
            y = np.nan
            s = np.nan
        b = after_step(a, k, seed, b)
        i = k - lo
        out[0, i] = th
        out[1, i] = b
        out[2, i] = p00
        out[3, i] = p01
        out[4, i] = p11
        out[5, i] = y
        out[6, i] = s
    state[0] = th
    state[1] = b
    state[2] = p00
    state[3] = p01
    state[4] = p11


#: Rows a fold computes at a time: its outputs for them are 3.5 MB, whatever the log's
#: length.
BLOCK_ROWS: Final = 65536


def fold_blocks(
    fl: FilterLog,
    q_angle: float | NDArray[np.float64] | None = None,
    q_bias: float | NDArray[np.float64] | None = None,
    r: float | NDArray[np.float64] | None = None,
    z: NDArray[np.float64] | None = None,
    block: int = BLOCK_ROWS,
    out: NDArray[np.float64] | None = None,
) -> Iterator[tuple[int, int, NDArray[np.float64]]]:
    """The fold of :func:`fold`, ``block`` rows at a time, its state carried from one
    block to the next: yields (lo, hi, out), out of shape (len(OUT_KEYS), hi - lo) the
    outputs of rows lo..hi, valid until the next block is asked for (into ``out``, shape
    (len(OUT_KEYS), block), when given)."""
    n = len(fl)

    def series(v: float | NDArray[np.float64] | None, logged: NDArray[np.float64]) -> Any:
        if v is None:
            return logged
        a = np.asarray(v, dtype=np.float64)
        return a if a.shape == (n,) else np.broadcast_to(a, (n,))

    qa, qb, rr = series(q_angle, fl.q_angle), series(q_bias, fl.q_bias), series(r, fl.r)
    zz = fl.z if z is None else np.ascontiguousarray(z, dtype=np.float64)
    state = np.zeros(5)
    buf = np.empty((len(OUT_KEYS), max(1, min(block, n)))) if out is None else out
    for lo in range(0, n, block):
        hi = min(n, lo + block)
        _fold(fl.u, zz, fl.dt_s, fl.action, fl.seed, qa, qb, rr, fl.p0, lo, hi, state, buf)
        yield lo, hi, buf[:, : hi - lo]


def fold(
    fl: FilterLog,
    q_angle: float | NDArray[np.float64] | None = None,
    q_bias: float | NDArray[np.float64] | None = None,
    r: float | NDArray[np.float64] | None = None,
    z: NDArray[np.float64] | None = None,
    *,
    keys: Sequence[str] = OUT_KEYS,
    float32: Collection[str] = (),
) -> dict[str, NDArray[Any]]:
    """Run the robot's filter over the log: the logged parameters unless given (KF_
    units; a float for the whole log or shape (n,)), the logged measurement unless
    ``z`` is given. Returns ``keys`` (of OUT_KEYS) -> shape (n,), SI; ``innovation`` and
    ``S`` are NaN on the rows where the fold restarted from the logged state. The keys
    named in ``float32`` are kept as float32 (what a log holds), the others as float64;
    only what is asked for is kept."""
    n = len(fl)
    if tuple(keys) == OUT_KEYS and not float32:
        # Everything in float64: the fold writes its outputs in place, in one pass.
        whole = np.empty((len(OUT_KEYS), n))
        for _block in fold_blocks(fl, q_angle, q_bias, r, z, block=max(n, 1), out=whole):
            pass
        return {k: whole[i] for i, k in enumerate(OUT_KEYS)}
    want = [(OUT_KEYS.index(k), k) for k in keys]
    res: dict[str, NDArray[Any]] = {
        k: np.empty(n, dtype=np.float32 if k in float32 else np.float64) for _i, k in want
    }
    for lo, hi, out in fold_blocks(fl, q_angle, q_bias, r, z):
        for i, k in want:
            res[k][lo:hi] = out[i]
    return res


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


def check_replay(fl: FilterLog, block: int = BLOCK_ROWS) -> ReplayCheck:
    """Replay with the logged parameters and compare with the logged estimate, ``block``
    rows at a time (no whole-log copy of the fold)."""
    segs = fl.segments
    seg_starts = np.asarray([s.start for s in segs], dtype=np.int64)
    nan = float("nan")
    pitch_max = [nan] * len(segs)
    bias_max = [nan] * len(segs)
    overall = nan
    for lo, hi, out in fold_blocks(fl, block=block):
        dp = np.abs(out[0] - fl.seed[0, lo:hi])
        db = np.abs(out[1] - fl.seed[1, lo:hi])
        # np.fmax ignores NaN as np.nanmax does, without a warning for a piece all NaN.
        overall = float(np.fmax(overall, np.fmax.reduce(dp)))
        first = max(0, int(np.searchsorted(seg_starts, lo, side="right")) - 1)
        for j in range(first, len(segs)):
            s = segs[j]
            if s.start >= hi:
                break
            a, b = max(s.start, lo) - lo, min(s.stop, hi) - lo
            if b > a:
                pitch_max[j] = float(np.fmax(pitch_max[j], np.fmax.reduce(dp[a:b])))
                bias_max[j] = float(np.fmax(bias_max[j], np.fmax.reduce(db[a:b])))
    checks = [
        SegmentCheck(
            s,
            pitch_max[j] if s.rows else 0.0,
            bias_max[j] if s.rows else 0.0,
        )
        for j, s in enumerate(segs)
    ]
    return ReplayCheck(
        checks,
        overall if len(fl) else 0.0,
        int(fl.unexplained.shape[0]),
        fl.startup_resets,
        fl.releases,
    )
