"""The replay: the robot's filter step folded over a log, and how closely it follows.

Each row of :class:`~analysis.replay.filterlog.FilterLog` is the robot's own step
(:func:`sim_robot.estimator.kf_step`) from the state its restarts say
(:mod:`analysis.replay.restarts`). With the logged parameters the fold reproduces the
logged estimate to float32 precision on every segment (:func:`check_replay`); with
others, it is the re-filtering the robot would have done.
"""

from __future__ import annotations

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
    out: Any,
) -> None:
    # The parameters per row in KF_ units, as the log has them: no SI copies of them.
    th = 0.0
    b = 0.0
    p00 = 0.0
    p01 = 0.0
    p11 = 0.0
    for k in range(u.shape[0]):
        a = action[k]
        th, b, p00, p01, p11 = restart(a, k, seed, p0, th, b, p00, p01, p11)
        if steps(a):
            th, b, p00, p01, p11, y, s, _, _ = kf_step(
                th, b, p00, p01, p11, u[k], z[k], dt, qa[k] * DEG2, qb[k] * DEG2, r[k] * DEG2
            )
        else:
            y = np.nan
            s = np.nan
        b = after_step(a, k, seed, b)
        out[0, k] = th
        out[1, k] = b
        out[2, k] = p00
        out[3, k] = p01
        out[4, k] = p11
        out[5, k] = y
        out[6, k] = s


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
        if v is None:
            return logged
        return np.ascontiguousarray(np.broadcast_to(np.asarray(v, dtype=np.float64), (n,)))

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
        fl.p0,
        out,
    )
    return {k: out[i] for i, k in enumerate(OUT_KEYS)}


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
