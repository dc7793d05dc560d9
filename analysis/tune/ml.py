"""Innovation maximum likelihood over (q_angle, q_bias, R), on log-parameters.

-log L = 1/2 sum (log 2 pi S_k + y_k^2 / S_k) over the innovations of the robot's filter
run with the candidate parameters. The search works on the logarithms (positivity for
free, and a scale the three parameters share); each gradient is a central difference
whose 7 likelihoods are evaluated in one call on all cores, so L-BFGS costs a few dozen
passes over the log. The Hessian at the optimum gives the curvature: its inverse is
the covariance of the log-parameters when the innovation model holds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

from analysis.replay import FilterLog, negative_log_likelihood
from protocol.robot.params import CONTRACT_SPECS

_H: Final = 1e-3
_SCAN: Final = 13
#: The declared ranges of KF_Q_ANGLE, KF_Q_BIAS and KF_R, shape (3, 2): the answer must
#: be settable.
BOUNDS: Final = np.array(
    [
        [s.minimum, s.maximum]
        for name in ("KF_Q_ANGLE", "KF_Q_BIAS", "KF_R")
        for s in CONTRACT_SPECS
        if s.name == name
    ]
)


@dataclass(frozen=True)
class MlResult:
    """The optimum (KF_ units: q_angle, q_bias, r), -log L there, the samples used and
    the likelihoods evaluated."""

    params: tuple[float, float, float]
    nll: float
    samples: int
    evaluations: int
    converged: bool


def nll_at(fl: FilterLog, use: NDArray[np.bool_], logp: NDArray[np.float64]) -> NDArray[np.float64]:
    """-log L at each row of ``logp`` (shape (m, 3): natural logs of the KF_ values)."""
    p = np.exp(np.atleast_2d(logp))
    return negative_log_likelihood(fl, use, p[:, 0], p[:, 1], p[:, 2])


def _gradient_points(x: NDArray[np.float64]) -> NDArray[np.float64]:
    pts = [x]
    for i in range(3):
        for s in (1.0, -1.0):
            e = x.copy()
            e[i] += s * _H
            pts.append(e)
    return np.asarray(pts)


def hessian(
    fl: FilterLog, use: NDArray[np.bool_], x: NDArray[np.float64], h: float = 0.05
) -> NDArray[np.float64]:
    """Central-difference Hessian of -log L in log-parameters at ``x`` (one batch)."""
    pts = [x]
    pairs = []
    for i in range(3):
        for j in range(i, 3):
            for si, sj in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
                e = x.copy()
                e[i] += si * h
                e[j] += sj * h
                pts.append(e)
            pairs.append((i, j))
    f = nll_at(fl, use, np.asarray(pts))
    out = np.empty((3, 3))
    k = 1
    for i, j in pairs:
        fpp, fpm, fmp, fmm = f[k : k + 4]
        k += 4
        out[i, j] = out[j, i] = (fpp - fpm - fmp + fmm) / (4 * h * h)
    return out


def maximise_likelihood(
    fl: FilterLog,
    use: NDArray[np.bool_],
    start: tuple[float, float, float],
    *,
    max_iterations: int = 60,
) -> MlResult:
    """L-BFGS on -log L from ``start`` (KF_ units, each > 0), within the parameters' ranges."""
    from scipy.optimize import minimize

    evals = 0

    def fun(x: NDArray[np.float64]) -> tuple[float, NDArray[np.float64]]:
        nonlocal evals
        f = nll_at(fl, use, _gradient_points(x))
        evals += 7
        g = np.array([(f[1 + 2 * i] - f[2 + 2 * i]) / (2 * _H) for i in range(3)])
        return float(f[0]), g

    lo, hi = np.log(BOUNDS[:, 0]) + 2 * _H, np.log(BOUNDS[:, 1]) - 2 * _H
    x = np.clip(np.log(np.asarray(start, dtype=np.float64)), lo, hi)
    bounds = list(zip(lo.tolist(), hi.tolist(), strict=True))
    fx = math.inf
    converged = False
    # Along a flat direction the gradient vanishes far from the optimum and L-BFGS stops
    # there: after each descent, scan every parameter over its whole range (one batch)
    # and descend again from a better point if there is one.
    for _ in range(4):
        res = minimize(
            fun,
            x,
            jac=True,
            method="L-BFGS-B",
            bounds=bounds,
            options={"maxiter": max_iterations, "ftol": 1e-12, "gtol": 1e-4},
        )
        x, fx = np.asarray(res.x, dtype=np.float64), float(res.fun)
        converged = bool(res.success)
        pts = []
        for i in range(3):
            for v in np.linspace(lo[i], hi[i], _SCAN):
                e = x.copy()
                e[i] = v
                pts.append(e)
        f = nll_at(fl, use, np.asarray(pts))
        evals += len(pts)
        k = int(np.nanargmin(f))
        if not f[k] < fx - 1e-3:
            break
        x, fx = np.asarray(pts[k]), float(f[k])
    return MlResult(
        params=(math.exp(x[0]), math.exp(x[1]), math.exp(x[2])),
        nll=fx,
        samples=int(np.count_nonzero(use)),
        evaluations=evals,
        converged=converged,
    )
