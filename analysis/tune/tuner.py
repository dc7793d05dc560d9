"""`log tune`: Q and R for the robot's filter from a recorded run, with a report card.

The method (``ml``, the default): autocovariance least squares gives a start in one pass
(:mod:`analysis.tune.als`), innovation maximum likelihood refines it
(:mod:`analysis.tune.ml`). ``als`` stops after the first step; ``grid`` takes the best
point of a log-spaced grid around it. Every method reports the same card
(:mod:`analysis.tune.report`) and the likelihood surface around its answer.

Rows used: every BALANCE_STATE row where the robot is not loose (fallen, or falling over
after a stop: :func:`analysis.refilter.loose_rows`), except the first second after each
restart of the filter from KF_P0 (the transient from the
restart state says little about Q and R). After a gap the fold goes on from the logged
state; the innovations of that row are not counted.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Final, Literal

import numpy as np
from numpy.typing import NDArray

from analysis.errors import BadValueError, MissingDataError
from analysis.load import Log
from analysis.load.streamed import load_streamed
from analysis.refilter import (
    LOG_MESSAGES,
    SEQUENCED,
    error_rows,
    loose_rows,
    rmse_deg,
    settling_starts,
    take_truth,
)
from analysis.replay import FilterLog, filter_log, fold
from analysis.replay.missing import what_is_missing
from analysis.tune import report
from analysis.tune.als import AlsResult, als, steady_gain
from analysis.tune.ml import BOUNDS, hessian, maximise_likelihood, nll_at
from protocol.robot.filter import Q_ANGLE, Q_BIAS, R

Method = Literal["ml", "als", "grid"]
METHODS: Final = ("ml", "als", "grid")
#: The paper's Q and R: the declared defaults (KF_ units).
PAPER: Final = (Q_ANGLE, Q_BIAS, R)
MIN_SAMPLES: Final = 400
_FLOOR: Final = 1e-7
#: What the tuner reads of a fold: the pitch against truth, the innovations.
_USED: Final = ("pitch", "innovation", "S")


@dataclass
class Surface:
    """-log L - min over a (q_bias, R) grid at the answer's q_angle, shape (nb, nr), and
    along q_angle with the others at the answer."""

    q_bias: NDArray[np.float64]
    r: NDArray[np.float64]
    dnll: NDArray[np.float64]
    q_angle: NDArray[np.float64]
    dnll_q_angle: NDArray[np.float64]


@dataclass
class TuneResult:
    """A tuning of one log; values in KF_ units."""

    path: str
    method: str
    params: tuple[float, float, float]
    logged: tuple[float, float, float]
    als: AlsResult
    samples: int
    nll: float
    nll_logged: float
    intervals: list[report.Interval]
    nis: report.Nis
    nis_logged: report.Nis
    whiteness: report.Whiteness
    whiteness_logged: report.Whiteness
    rmse_deg: dict[str, float] = field(default_factory=dict)
    surface: Surface | None = None
    evaluations: int = 0

    @property
    def values(self) -> dict[str, float]:
        return dict(zip(report.NAMES, self.params, strict=True))

    def unidentifiable(self) -> list[str]:
        return [i.name for i in self.intervals if not i.identifiable]

    def parm(self) -> str:
        """The answer as a .parm file."""
        header = [
            f"Kalman filter noise tuned from {self.path} ({self.method}, {self.samples} samples)",
            f"mean NIS {self.nis.mean:.3f} (95 % band {self.nis.lo:.3f} .. {self.nis.hi:.3f})",
        ]
        for name in self.unidentifiable():
            header.append(f"{name} is not identifiable from this log: keep it or check it")
        return report.parm_text(self.values, header)

    def as_dict(self) -> dict[str, Any]:
        return {
            "log": self.path,
            "method": self.method,
            "samples": self.samples,
            "params": {i.name: i.as_dict() for i in self.intervals},
            "logged": dict(zip(report.NAMES, self.logged, strict=True)),
            "als": dict(zip(report.NAMES, self.als.params, strict=True)),
            "log_likelihood_gain": self.nll_logged - self.nll,
            "nis": self.nis.as_dict(),
            "nis_logged": self.nis_logged.as_dict(),
            "whiteness": self.whiteness.as_dict(),
            "whiteness_logged": self.whiteness_logged.as_dict(),
            "pitch_rmse_deg": self.rmse_deg or None,
            "unidentifiable": self.unidentifiable(),
            "param_set": report.param_set_lines(self.values),
        }


def tuning_rows(fl: FilterLog) -> NDArray[np.bool_]:
    """Rows whose innovations the tuner counts (see the module's docstring)."""
    ok: NDArray[np.bool_] = ~loose_rows(fl)
    ok &= np.isfinite(fl.u) & np.isfinite(fl.z)
    settle = max(1, round(1.0 / fl.dt_s))
    for k in settling_starts(fl).tolist():
        ok[k : k + settle] = False
    return ok


def runs(fl: FilterLog) -> NDArray[np.int64]:
    """A number per row, changing wherever the filter restarted."""
    return np.cumsum((fl.action & 3) != 0, dtype=np.int64)


def surface(
    fl: FilterLog,
    use: NDArray[np.bool_],
    at: tuple[float, float, float],
    n: int = 21,
    span: float = 1.5,
) -> Surface:
    """The likelihood around ``at``: a (q_bias, R) grid and a q_angle line (decades)."""
    qa, qb, r = at

    def axis(v: float, i: int, decades: float, count: int) -> NDArray[np.float64]:
        lo = max(float(BOUNDS[i, 0]), v * 10.0**-decades)
        hi = min(float(BOUNDS[i, 1]), v * 10.0**decades)
        return np.logspace(np.log10(lo), np.log10(hi), count)

    gb = axis(qb, 1, span, n)
    gr = axis(r, 2, span, n)
    bb, rr = np.meshgrid(gb, gr, indexing="ij")
    ga = axis(qa, 0, 3.0, 2 * n - 1)
    logp = np.log(
        np.concatenate(
            [
                np.column_stack([np.full(bb.size, qa), bb.ravel(), rr.ravel()]),
                np.column_stack([ga, np.full(ga.size, qb), np.full(ga.size, r)]),
            ]
        )
    )
    f = nll_at(fl, use, logp)
    best = float(np.nanmin(f))
    grid = f[: bb.size].reshape(bb.shape) - best
    line = f[bb.size :] - best
    return Surface(gb, gr, grid, ga, line)


def _grid_search(
    fl: FilterLog, use: NDArray[np.bool_], around: tuple[float, float, float]
) -> tuple[tuple[float, float, float], float, int]:
    axes = [v * np.logspace(-1.5, 1.5, 13) for v in around]
    axes[0] = around[0] * np.logspace(-2.0, 2.0, 9)
    a, b, c = np.meshgrid(*axes, indexing="ij")
    pts = np.column_stack([a.ravel(), b.ravel(), c.ravel()])
    f = nll_at(fl, use, np.log(pts))
    k = int(np.nanargmin(f))
    return (float(pts[k, 0]), float(pts[k, 1]), float(pts[k, 2])), float(f[k]), int(pts.shape[0])


def _diagnostics(
    fl: FilterLog,
    use: NDArray[np.bool_],
    run: NDArray[np.int64],
    params: tuple[float, float, float],
) -> tuple[report.Nis, report.Whiteness, dict[str, NDArray[np.float64]]]:
    est = fold(fl, *params, keys=_USED)
    y, s = est["innovation"], est["S"]
    return report.nis(y, s, use), report.whiteness(y, s, use, run), est


def tune(
    log: Log | str | Path,
    method: str = "ml",
    *,
    with_surface: bool = True,
    progress: Callable[[int, int], None] | None = None,
) -> TuneResult:
    """Estimate (q_angle, q_bias, R) of a log's filter by ``method`` (ml, als, grid).

    Raises BadValueError for an unknown method, MissingDataError for a log without the
    filter's inputs or with too few usable samples."""
    if method not in METHODS:
        raise BadValueError(f"unknown tuning method {method!r}; methods: {', '.join(METHODS)}")
    owned = not isinstance(log, Log)
    if not isinstance(log, Log):
        log = load_streamed(log, LOG_MESSAGES, progress=progress, sequences=SEQUENCED)
    fl = filter_log(log, consume=owned)
    truth = take_truth(log, owned, fl.time_us)
    # Each row's log time and file sequence place a refilter's output; the fits have no
    # use for them (an hour's are 12 MB).
    fl = replace(fl, log_time_ns=None, sequence=None)
    # What follows needs the filter's rows alone: a log given by its path is let go
    # (an hour's columns), so the fits' passes hold no more than the filter's inputs.
    path = log.path
    del log
    use = tuning_rows(fl)
    if int(np.count_nonzero(use)) < MIN_SAMPLES:
        missing = what_is_missing(fl)
        raise MissingDataError(
            f"{path}: only {int(np.count_nonzero(use))} usable filter samples"
            f" (at least {MIN_SAMPLES} needed: 2 s at 200 Hz)"
            + (f": {missing}" if missing else "")
        )
    run = runs(fl)
    logged = (float(np.median(fl.q_angle)), float(np.median(fl.q_bias)), float(np.median(fl.r)))
    base = fold(fl, keys=_USED)
    gain = steady_gain(fl.dt_s, *logged)
    start = als(base["innovation"], use & np.isfinite(base["innovation"]), run, fl.dt_s, gain)
    nis_l = report.nis(base["innovation"], base["S"], use)
    white_l = report.whiteness(base["innovation"], base["S"], use, run)
    rows = error_rows(fl)
    rmse: dict[str, float] = {}
    if truth is not None:
        rmse["logged"] = rmse_deg(base["pitch"], truth, rows)
    del base  # an hour's fold is 17 MB: keep one at a time
    if truth is not None:
        rmse["paper_defaults"] = rmse_deg(fold(fl, *PAPER, keys=("pitch",))["pitch"], truth, rows)
    # ALS may put a parameter at zero (it cannot see it): start that one where it was.
    x0 = tuple(v if v > _FLOOR else p for v, p in zip(start.params, logged, strict=True))
    evaluations = 1
    if method == "als":
        params = (x0[0], x0[1], x0[2])
        nll = float(nll_at(fl, use, np.log([params]))[0])
    elif method == "grid":
        params, nll, evaluations = _grid_search(fl, use, (x0[0], x0[1], x0[2]))
    else:
        ml = maximise_likelihood(fl, use, (x0[0], x0[1], x0[2]))
        params, nll, evaluations = ml.params, ml.nll, ml.evaluations
    hess = hessian(fl, use, np.log(np.asarray(params)))
    nll_logged = float(nll_at(fl, use, np.log([logged]))[0])
    nis_t, white_t, est = _diagnostics(fl, use, run, params)
    if truth is not None:
        rmse["tuned"] = rmse_deg(est["pitch"], truth, rows)
    del est
    result = TuneResult(
        path=path,
        method=method,
        params=params,
        logged=logged,
        als=start,
        samples=int(np.count_nonzero(use)),
        nll=nll,
        nll_logged=nll_logged,
        intervals=report.intervals(params, hess, BOUNDS),
        nis=nis_t,
        nis_logged=nis_l,
        whiteness=white_t,
        whiteness_logged=white_l,
        rmse_deg=rmse,
        evaluations=evaluations,
    )
    if with_surface:
        result.surface = surface(fl, use, params)
    return result


def describe(result: TuneResult) -> list[str]:
    """The report card as text lines, for the terminal."""
    lines = [f"{result.path}: {result.samples} samples, method {result.method}"]
    lines.append(f"{'':<12} {'logged':>11} {'ALS':>11} {'tuned':>11}   95 % interval")
    for i, (iv, lg, a) in enumerate(
        zip(result.intervals, result.logged, result.als.params, strict=True)
    ):
        hi = f"{iv.hi:.3g}"
        flag = "" if iv.identifiable else "   not identifiable"
        lines.append(
            f"{iv.name:<12} {lg:>11.4g} {a:>11.4g} {iv.value:>11.4g}   {iv.lo:.3g} .. {hi}"
            f" {report.UNITS[i]}{flag}"
        )
    lines.append(
        f"log-likelihood gain over the logged parameters: {result.nll_logged - result.nll:.1f}"
    )
    for label, n in (("tuned", result.nis), ("logged", result.nis_logged)):
        verdict = (
            "consistent"
            if n.consistent
            else ("too large: Q, R too small" if n.mean > n.hi else "too small: Q, R too large")
        )
        lines.append(
            f"mean NIS ({label}): {n.mean:.3f}, 95 % band {n.lo:.3f} .. {n.hi:.3f}: {verdict}"
        )
    for label, w in (("tuned", result.whiteness), ("logged", result.whiteness_logged)):
        ac = ", ".join(f"{lag}: {v:+.3f}" for lag, v in zip(w.lags, w.autocorrelation, strict=True))
        lines.append(
            f"innovation autocorrelation ({label}, band +-{w.band:.3f}) {ac};"
            f" Ljung-Box Q({w.ljung_box_lags}) {w.ljung_box:.1f}, p {w.p_value:.3g}"
            f" ({'white' if w.white else 'not white'})"
        )
    if result.rmse_deg:
        lines.append(
            "pitch RMSE against truth: "
            + ", ".join(f"{k.replace('_', ' ')} {v:.4f} deg" for k, v in result.rmse_deg.items())
        )
    for name in result.unidentifiable():
        lines.append(f"{name}: the likelihood is nearly flat along it; this log cannot pin it down")
    return lines
