"""Autocovariance least squares (Odelson, Rajamani and Rawlings, 2006): Q and R from the
innovations of a filter whose gain is not the optimal one.

For the filter x-_k = A x+_{k-1} + B u_k, x+_k = x-_k + L y_k with a steady gain L, the
innovations y_k = z_k - H x-_k have autocovariances

    C_0 = H P H' + R,   C_j = H Abar^j P H' - H Abar^(j-1) A L R   (j >= 1),
    P = Abar P Abar' + Q_d + A L R L' A',   Abar = A (I - L H),

linear in (q_angle, q_bias, R) since Q_d = diag(q_angle, q_bias) dt. The empirical
autocovariances of the logged run's innovations at lags 0 .. N-1 are fitted by
non-negative least squares: one pass over the log, no optimisation. It is the tuner's
starting point and its cross-check.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from analysis._jit import njit
from analysis.tune.lagged import lagged_sums
from protocol.robot.filter import DEG2, P0, boot_state
from sim_robot.estimator import kf_step


@dataclass(frozen=True)
class AlsResult:
    """(q_angle, q_bias, r) in KF_ units (0 where the data ask for none), the lags
    used, the empirical and fitted autocovariances (rad^2), and the pairs counted."""

    params: tuple[float, float, float]
    lags: int
    empirical: NDArray[np.float64]
    fitted: NDArray[np.float64]
    pairs: int


def steady_gain(dt: float, q_angle: float, q_bias: float, r: float) -> NDArray[np.float64]:
    """The filter's steady-state gain (2,) for KF_-unit noises, by iterating the Riccati
    recursion of kf_step to convergence."""
    qa, qb, rr = q_angle * DEG2, q_bias * DEG2, r * DEG2
    # The limit does not depend on the start: the boot state.
    _, _, p00, p01, p11 = boot_state(P0 * DEG2)
    k0, k1 = _steady_gain(dt, p00, p01, p11, qa, qb, rr)
    return np.array([k0, k1])


@njit
def _steady_gain(
    dt: float, p00: float, p01: float, p11: float, qa: float, qb: float, rr: float
) -> tuple[float, float]:
    # The robot's own step on a zero state: its covariance and gains do not see the data.
    k0 = k1 = 0.0
    for _ in range(200000):
        _, _, p00, p01, p11, _, _, n0, n1 = kf_step(
            0.0, 0.0, p00, p01, p11, 0.0, 0.0, dt, qa, qb, rr
        )
        if abs(n0 - k0) < 1e-15 and abs(n1 - k1) < 1e-15:
            break
        k0, k1 = n0, n1
    return k0, k1


def _lyapunov(a: NDArray[np.float64], q: NDArray[np.float64]) -> NDArray[np.float64]:
    """X with X = A X A' + Q, for a 2 x 2 stable A (vec(X) = (I - A kron A)^-1 vec(Q))."""
    x = np.linalg.solve(np.eye(4) - np.kron(a, a), q.reshape(4))
    return np.asarray(x.reshape(2, 2), dtype=np.float64)


def empirical_autocov(
    y: NDArray[np.float64], use: NDArray[np.bool_], run: NDArray[np.int64], lags: int
) -> tuple[NDArray[np.float64], int]:
    """C_j = mean of y_k y_{k+j} over pairs in the same run with both rows used."""
    sums, counts = lagged_sums(y, use, run, np.arange(lags))
    return sums / np.maximum(counts, 1), int(counts[0]) if lags else 0


def als(
    y: NDArray[np.float64],
    use: NDArray[np.bool_],
    run: NDArray[np.int64],
    dt: float,
    gain: NDArray[np.float64],
    lags: int = 15,
) -> AlsResult:
    """Fit (q_angle, q_bias, R) to the innovations ``y`` (rad, shape (n,)) of a filter
    with steady gain ``gain`` (2,) and step ``dt`` (s); ``use`` marks the rows to count,
    ``run`` numbers the stretches the filter ran through without a restart."""
    from scipy.optimize import nnls

    emp, pairs = empirical_autocov(y, use, run, lags)
    a = np.array([[1.0, -dt], [0.0, 1.0]])
    h = np.array([[1.0, 0.0]])
    lv = gain.reshape(2, 1)
    abar = a @ (np.eye(2) - lv @ h)
    al = a @ lv
    sources = [
        np.array([[dt, 0.0], [0.0, 0.0]]),
        np.array([[0.0, 0.0], [0.0, dt]]),
        al @ al.T,
    ]
    powers = [np.linalg.matrix_power(abar, j) for j in range(lags)]
    cols = []
    for i, src in enumerate(sources):
        p = _lyapunov(abar, src)
        col = np.array([float((h @ powers[j] @ p @ h.T)[0, 0]) for j in range(lags)])
        if i == 2:
            col[0] += 1.0
            for j in range(1, lags):
                col[j] -= float((h @ powers[j - 1] @ al)[0, 0])
        cols.append(col)
    m = np.column_stack(cols)
    # Lags weigh alike: scale rows by the zero-lag variance so the fit is well conditioned.
    scale = 1.0 / max(abs(emp[0]), 1e-30)
    x, _ = nnls(m * scale, emp * scale)
    return AlsResult(
        params=(float(x[0] / DEG2), float(x[1] / DEG2), float(x[2] / DEG2)),
        lags=lags,
        empirical=emp,
        fitted=m @ x,
        pairs=pairs,
    )
