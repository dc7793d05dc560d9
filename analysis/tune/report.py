"""The tuning report card: consistency, whiteness, identifiability, the .parm file.

- Mean NIS (normalised innovation squared, y^2 / S) is about 1 for a consistent filter;
  its 95 % band is chi-square(N) / N at the 2.5 and 97.5 % points. It diagnoses the
  scale of Q and R together, which the RMSE against truth cannot (the gain depends only
  on their ratios).
- Whiteness: the autocorrelation of the normalised innovations at several lags (95 %
  band +-1.96 / sqrt(N)) and the Ljung-Box statistic over the first ``h`` lags, with its
  p-value (chi-square, h degrees of freedom). An optimal filter's innovations are white.
- Identifiability: a 95 % interval from the likelihood's curvature; a parameter whose
  interval spans more than a factor of 10 is one the log cannot pin down (q_angle
  typically is: the likelihood is flat along it).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from analysis._jit import njit
from analysis.tune.lagged import lagged_sums

LAGS: Final = (1, 2, 5, 10, 20, 50)
LJUNG_BOX_LAGS: Final = 20
NAMES: Final = ("KF_Q_ANGLE", "KF_Q_BIAS", "KF_R")
UNITS: Final = ("deg^2/s", "deg^2/s^3", "deg^2")
UNIDENTIFIABLE_SPAN: Final = 10.0


@dataclass(frozen=True)
class Nis:
    mean: float
    lo: float
    hi: float
    samples: int

    @property
    def consistent(self) -> bool:
        return self.lo <= self.mean <= self.hi

    def as_dict(self) -> dict[str, object]:
        return {
            "mean": self.mean,
            "band_95": [self.lo, self.hi],
            "consistent": self.consistent,
            "samples": self.samples,
        }


@dataclass(frozen=True)
class Whiteness:
    lags: tuple[int, ...]
    autocorrelation: tuple[float, ...]
    band: float
    ljung_box: float
    ljung_box_lags: int
    p_value: float

    @property
    def white(self) -> bool:
        return self.p_value >= 0.05

    def as_dict(self) -> dict[str, object]:
        return {
            "autocorrelation": dict(zip(map(str, self.lags), self.autocorrelation, strict=True)),
            "band_95": self.band,
            "ljung_box_q": self.ljung_box,
            "ljung_box_lags": self.ljung_box_lags,
            "p_value": self.p_value,
            "white": self.white,
        }


def nis(y: NDArray[np.float64], s: NDArray[np.float64], use: NDArray[np.bool_]) -> Nis:
    """Mean NIS over the rows ``use`` and its 95 % chi-square band."""
    total, n = _nis_sum(
        np.ascontiguousarray(y, dtype=np.float64),
        np.ascontiguousarray(s, dtype=np.float64),
        np.ascontiguousarray(use, dtype=np.bool_),
    )
    if n == 0:
        return Nis(math.nan, math.nan, math.nan, 0)
    return Nis(total / n, chi2_quantile(0.025, n) / n, chi2_quantile(0.975, n) / n, n)


@njit
def _nis_sum(y: Any, s: Any, use: Any) -> tuple[float, int]:
    """The sum of y^2 / S over the rows used whose y and S are finite and S > 0, and
    how many: no per-row temporaries of an hour's innovations."""
    acc = 0.0
    n = 0
    for k in range(y.shape[0]):
        yk, sk = y[k], s[k]
        if use[k] and np.isfinite(yk) and np.isfinite(sk) and sk > 0.0:
            acc += yk * yk / sk
            n += 1
    return acc, n


def chi2_quantile(p: float, dof: int) -> float:
    """The chi-square quantile (scipy.special, far lighter to import than scipy.stats)."""
    from scipy.special import gammaincinv

    return float(2.0 * gammaincinv(dof / 2.0, p))


def chi2_survival(x: float, dof: int) -> float:
    """P(chi-square with ``dof`` degrees of freedom > x)."""
    from scipy.special import gammaincc

    return float(gammaincc(dof / 2.0, x / 2.0))


def whiteness(
    y: NDArray[np.float64],
    s: NDArray[np.float64],
    use: NDArray[np.bool_],
    run: NDArray[np.int64],
    lags: Sequence[int] = LAGS,
    h: int = LJUNG_BOX_LAGS,
) -> Whiteness:
    """Autocorrelation of the normalised innovations e = y / sqrt(S) within runs."""
    ok = use & np.isfinite(y) & np.isfinite(s)
    ok &= s > 0
    # e = y / sqrt(S) where counted, else 0, computed in place: an hour's temporaries
    # would be several times the innovations themselves.
    e = np.where(ok, s, 1.0)
    np.sqrt(e, out=e)
    np.divide(y, e, out=e)
    e[~ok] = 0.0
    n = int(np.count_nonzero(ok))
    if n < 2:
        return Whiteness(
            tuple(lags), tuple(math.nan for _ in lags), math.nan, math.nan, h, math.nan
        )
    # e is 0 where not counted: sums over all rows are sums over the rows counted.
    e -= float(np.sum(e)) / n
    e[~ok] = 0.0
    var = float(np.dot(e, e)) / n
    # Each lag once, for the lags shown and the Ljung-Box lags alike.
    counted = np.union1d(np.asarray(lags, dtype=np.int64), np.arange(1, h + 1))
    sums, counts = lagged_sums(e, ok, run, counted)
    with np.errstate(invalid="ignore", divide="ignore"):
        rho = np.where(counts > 0, sums / np.maximum(counts, 1) / var, math.nan)
    ac = tuple(float(v) for v in rho[np.searchsorted(counted, lags)])
    r = rho[np.searchsorted(counted, np.arange(1, h + 1))]
    q = float(n * (n + 2) * np.nansum(r * r / (n - np.arange(1, h + 1))))
    p = chi2_survival(q, h)
    return Whiteness(tuple(lags), ac, 1.96 / math.sqrt(n), q, h, p)


@dataclass(frozen=True)
class Interval:
    """A parameter's estimate and 95 % interval (KF_ units) from the curvature."""

    name: str
    value: float
    lo: float
    hi: float

    @property
    def identifiable(self) -> bool:
        return self.lo > 0 and self.hi / self.lo <= UNIDENTIFIABLE_SPAN

    def as_dict(self) -> dict[str, object]:
        return {
            "value": self.value,
            "ci_95": [self.lo, self.hi],
            "identifiable": self.identifiable,
        }


def intervals(
    values: Sequence[float], hessian: NDArray[np.float64], bounds: NDArray[np.float64]
) -> list[Interval]:
    """95 % intervals of the three parameters from the Hessian of -log L in log space,
    within ``bounds`` (3, 2): the parameters' ranges. A direction of (near) zero or
    negative curvature gives the whole range."""
    try:
        cov = np.linalg.inv(hessian)
        var = np.diag(cov)
    except np.linalg.LinAlgError:
        var = np.full(3, np.inf)
    out = []
    for name, v, s2, (lo, hi) in zip(NAMES, values, var, bounds.tolist(), strict=True):
        if not (math.isfinite(s2) and s2 > 0):
            out.append(Interval(name, v, lo, hi))
            continue
        half = min(1.96 * math.sqrt(s2), 700.0)
        out.append(Interval(name, v, max(lo, v * math.exp(-half)), min(hi, v * math.exp(half))))
    return out


def parm_text(values: dict[str, float], header: Sequence[str] = ()) -> str:
    """A MAVProxy / Mission Planner .parm file: ``NAME VALUE`` lines, ``#`` comments."""
    lines = [f"# {h}" for h in header]
    lines += [f"{name:<16} {value:.6g}" for name, value in values.items()]
    return "\n".join(lines) + "\n"


def param_set_lines(values: dict[str, float]) -> list[str]:
    """The ground station commands that set ``values`` on a robot."""
    return [f"groundstation param set {name} {value:.6g}" for name, value in values.items()]
