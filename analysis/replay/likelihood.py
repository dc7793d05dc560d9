"""The innovation likelihood of the replay, for many parameter sets at once.

-log L = 1/2 sum (log 2 pi S_k + y_k^2 / S_k) over chosen rows, where y_k and S_k are
the innovation and its variance that the robot's own step returns
(:func:`sim_robot.estimator.kf_step`), folded over the log as the replay does
(:mod:`analysis.replay.folding`, with the same restarts). Tuning evaluates it hundreds of
times over a log, so each pass keeps nothing per row.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import prange
from numpy.typing import NDArray

from analysis._jit import njit, njit_parallel
from analysis.replay.filterlog import FilterLog
from analysis.replay.restarts import after_step, restart, restarts_filter, steps
from sim_robot.estimator import DEG2, kf_step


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
    # bit for bit: from there on S is a constant, its log is taken once, and the
    # covariance the step is given stays as it is (out of the loop's dependency chain).
    steady = False
    log_s = 0.0
    for k in range(u.shape[0]):
        a = action[k]
        if restarts_filter(a):
            steady = False
        th, b, p00, p01, p11 = restart(a, k, seed, p0, th, b, p00, p01, p11)
        if steps(a):
            th, b, n00, n01, n11, y, s, _, _ = kf_step(
                th, b, p00, p01, p11, float(u[k]), float(z[k]), dt, qa, qb, r
            )
            if not steady:
                steady = n00 == p00 and n01 == p01 and n11 == p11
                p00, p01, p11 = n00, n01, n11
                log_s = math.log(s)
            if use[k]:
                acc += log_s + y * y / s
                count += 1
        b = after_step(a, k, seed, b)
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
        fl.p0,
        np.ascontiguousarray(use, dtype=np.bool_),
        qa,
        qb,
        rr,
        out,
    )
    return out
