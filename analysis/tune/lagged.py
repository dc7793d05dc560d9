"""Sums of a series' products with itself at several lags, within runs: what the
autocovariance least squares fit (:mod:`analysis.tune.als`) and the whiteness of the
report card (:mod:`analysis.tune.report`) both count.

A pair (k, k + j) counts where both rows are used and both lie in the same run (the
filter did not restart between them). One pass per lag over the series, nothing per
row: an hour's temporaries of products and masks would be several times the series.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from analysis._jit import njit


@njit
def _lagged_sums(y: Any, use: Any, run: Any, lags: Any, sums: Any, counts: Any) -> None:
    n = y.shape[0]
    for i in range(lags.shape[0]):
        j = lags[i]
        acc = 0.0
        c = 0
        for k in range(max(n - j, 0)):
            if use[k] and use[k + j] and run[k] == run[k + j]:
                acc += y[k] * y[k + j]
                c += 1
        sums[i] = acc
        counts[i] = c


def lagged_sums(
    y: NDArray[np.floating[Any]],
    use: NDArray[np.bool_],
    run: NDArray[np.integer[Any]],
    lags: ArrayLike,
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """For each lag j of ``lags``: the sum of y_k y_{k+j} over the pairs counted (see
    the module's docstring), and how many pairs; shape (len(lags),) each. ``y``, ``use``
    and ``run`` have one shape (n,)."""
    lag = np.ascontiguousarray(lags, dtype=np.int64)
    if lag.size and int(lag.min()) < 0:
        raise ValueError(f"lags are counted forward: {lag.tolist()}")
    sums = np.zeros(lag.shape[0])
    counts = np.zeros(lag.shape[0], dtype=np.int64)
    _lagged_sums(
        np.ascontiguousarray(y, dtype=np.float64),
        np.ascontiguousarray(use, dtype=np.bool_),
        np.ascontiguousarray(run),
        lag,
        sums,
        counts,
    )
    return sums, counts
