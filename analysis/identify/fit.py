"""The gray-box fit: the plant's parameters and every window's state by least squares.

The unknowns are the fitted parameters, in log space (``value = start * exp(u)``, so
they stay positive and their intervals are relative), and each window's free values
(:data:`analysis.identify.shooting.N_WINDOW_STATE`). The residuals are the differences
between the logged and the predicted sensors, each channel divided by its noise level;
the levels are estimated from the residuals of a first fit and the fit is repeated with
them (the noise of a real robot's sensors is not in its log). scipy's trust-region
least squares (``trf``) solves it with the Jacobian's sparsity given: a window's rows
depend on its own values and on the parameters only, so a Jacobian costs a handful of
simulations of the whole log.

The parameters' covariance is the inverse of the Gauss-Newton information with the
windows' values eliminated (a Schur complement, window by window), scaled by the
residuals' variance. Its eigenvectors are the combinations of parameters the log
determines (a small variance) and those it does not.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from analysis.errors import BadValueError, MissingDataError
from analysis.identify.data import IdentData
from analysis.identify.shooting import N_CHANNELS, N_WINDOW_STATE, predict
from protocol.params import from_values
from sim_robot.layout import STATE_DTYPE, pack_params
from sim_robot.params import PARAM_SPECS, RobotParams

#: Default window length (s).
WINDOW_S: Final = 0.25
#: The held-out share of each log's free rows (its end), for validation.
HOLDOUT: Final = 0.25
#: Channel names, in the order of :data:`~analysis.identify.shooting.N_CHANNELS`.
CHANNELS: Final = ("gyro", "wheel angle", "accel forward", "accel up")
_SPECS: Final = {s.name: s for s in PARAM_SPECS}


@dataclass(frozen=True)
class Problem:
    """The windows of every log and what is fitted, ready for :func:`solve`."""

    data: Sequence[IdentData]
    fit: tuple[str, ...]
    base: RobotParams
    """The plant as the fit starts from it: the first log's parameters, the fixed values."""
    length: int
    starts: list[NDArray[np.int64]]
    """Per log, the first row of each training window."""
    measured: list[NDArray[np.float64]]
    """Per log, the logged sensors of each window, (n_windows, length, N_CHANNELS)."""
    x0: list[NDArray[np.float64]]
    """Per log, each window's starting values, (n_windows, N_WINDOW_STATE)."""

    @property
    def n_windows(self) -> int:
        return sum(len(s) for s in self.starts)


def known_values(params: Mapping[str, float]) -> dict[str, float]:
    """The log's parameters that this plant has (a log of another version may have more)."""
    return {k: v for k, v in params.items() if k in _SPECS}


def windows(data: IdentData, length: int, holdout: float) -> NDArray[np.int64]:
    """First rows of the training windows: ``length`` free, contiguous rows each, from the
    first ``1 - holdout`` of the log's free rows."""
    free = np.flatnonzero(data.free)
    if free.size == 0:
        return np.zeros(0, dtype=np.int64)
    cut = free[min(free.size - 1, int(free.size * (1.0 - holdout)))]
    ok = data.free & np.concatenate([[True], data.contiguous[1:]])
    starts: list[int] = []
    k = int(free[0])
    while k + length <= cut:
        run = ok[k + 1 : k + length]
        if data.free[k] and run.all():
            starts.append(k)
            k += length
        else:
            k += 1
    return np.asarray(starts, dtype=np.int64)


def holdout_start_s(data: IdentData, holdout: float = HOLDOUT) -> float:
    """Time (s, robot time) from which the log is held out of the fit."""
    free = np.flatnonzero(data.free)
    if free.size == 0:
        return float(data.time_s[-1])
    return float(data.time_s[free[min(free.size - 1, int(free.size * (1.0 - holdout)))]])


def build(
    data: Sequence[IdentData],
    fit: Sequence[str],
    fixed: Mapping[str, float],
    *,
    window_s: float = WINDOW_S,
    holdout: float = HOLDOUT,
) -> Problem:
    """The fitting problem of ``data``: ``fit`` free, ``fixed`` held at their values."""
    first = data[0]
    values = known_values(first.params)
    values.update(fixed)
    values["MOT_MODEL"] = 0.0  # the logged torques are the applied ones
    values["SIM_NOISE"] = 0.0
    base = from_values(RobotParams, values)
    length = max(4, round(window_s / first.dt_s))
    starts, measured, x0s = [], [], []
    for d in data:
        st = windows(d, length, holdout)
        starts.append(st)
        rows = st[:, None] + np.arange(length)[None, :]
        meas = np.stack(
            [d.gyro_rad_s[rows], d.wheel_rad[rows], d.acc_x_m_s2[rows], d.acc_z_m_s2[rows]],
            axis=-1,
        )
        measured.append(meas)
        r = base.sim_r_m
        th0 = d.pitch_rad[st]
        x0 = np.stack(
            [
                th0,
                d.gyro_rad_s[st] - d.bias_rad_s[st],
                r * (d.wheel_rad[st] + th0),
                d.velocity_m_s[st],
                d.bias_rad_s[st],
            ],
            axis=-1,
        )
        x0s.append(x0)
    problem = Problem(data, tuple(fit), base, length, starts, measured, x0s)
    if problem.n_windows < 4:
        raise MissingDataError(
            f"{first.path}: {problem.n_windows} windows of {length * first.dt_s:g} s with the"
            " motors on: identification needs a log of the robot balancing (several seconds)"
        )
    return problem


def plant_of(problem: Problem, u: NDArray[np.float64]) -> RobotParams:
    """The plant at log-space offsets ``u`` of the fitted parameters."""
    values = {
        name: _spec_value(name, problem.base) * math.exp(float(v))
        for name, v in zip(problem.fit, u, strict=True)
    }
    return from_values(RobotParams, values, base=problem.base)


def _spec_value(name: str, params: RobotParams) -> float:
    from protocol.params import to_values

    return float(to_values(params)[name])


def bounds_of(problem: Problem) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Log-space bounds of the fitted parameters: their declared ranges."""
    lo, hi = [], []
    for name in problem.fit:
        spec = _SPECS[name]
        v = _spec_value(name, problem.base)
        lo.append(math.log(max(spec.minimum, 1e-9) / v) + 1e-9)
        hi.append(math.log(spec.maximum / v) - 1e-9)
    return np.asarray(lo), np.asarray(hi)


class Windows:
    """The windows' predictions at a plant, and their free values fitted to the log.

    :meth:`project` is the inner problem of the variable projection: for a plant, each
    window's free values by Gauss-Newton (a window's prediction is close to linear in
    them), all windows at once; it leaves the weighted residuals and the windows'
    Jacobians, from which :meth:`projected_jacobian` gives the parameters' Jacobian with
    the windows' values eliminated.
    """

    def __init__(self, problem: Problem, sigma: NDArray[np.float64]) -> None:
        self.p = problem
        self.sigma = sigma
        self.st = np.zeros(1, STATE_DTYPE)
        self.x0 = [x.copy() for x in problem.x0]
        self.jn: list[NDArray[np.float64]] = []
        self.res: list[NDArray[np.float64]] = []

    def record(self, u: NDArray[np.float64]) -> NDArray[np.void]:
        """The plant's parameter record at log-space offsets ``u``: ideal actuators, and
        one RK4 step per control period (the windows are smooth; the integrator's
        substeps only buy accuracy the fit does not need)."""
        prm = pack_params(plant_of(self.p, u))
        prm[0]["n_sub"] = 1.0
        prm[0]["h"] = prm[0]["dt"]
        return prm

    def weighted(
        self, prm: NDArray[np.void], i: int, x0: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Weighted residuals (logged - predicted) / sigma of log ``i``'s windows from
        ``x0``: (n_windows, length * N_CHANNELS)."""
        d = self.p.data[i]
        out = np.empty_like(self.p.measured[i])
        predict(prm, self.st, self.p.starts[i], self.p.length, x0, d.tq_l_nm, d.tq_r_nm, out)
        r = (self.p.measured[i] - out) / self.sigma
        return r.reshape(r.shape[0], -1)

    def project(self, u: NDArray[np.float64], iterations: int = 3) -> NDArray[np.float64]:
        """Fit every window's values at the plant ``u``; the weighted residuals, flat."""
        prm = self.record(u)
        self.jn, self.res = [], []
        for i in range(len(self.p.data)):
            x0 = self.x0[i]
            for _ in range(iterations):
                r, jn = self._window_jacobian(prm, i, x0)
                a = np.einsum("wrk,wrl->wkl", jn, jn)
                g = np.einsum("wrk,wr->wk", jn, r)
                a += (
                    np.eye(N_WINDOW_STATE)[None]
                    * (1e-12 + 1e-9 * np.trace(a, axis1=1, axis2=2))[:, None, None]
                )
                # r = measured - predicted: predicted grows with jn, so the step is +.
                x0 = x0 + np.linalg.solve(a, g[..., None])[..., 0]
            self.x0[i] = x0
            r, jn = self._window_jacobian(prm, i, x0)
            self.res.append(r)
            self.jn.append(jn)
        return np.concatenate([r.ravel() for r in self.res])

    def _window_jacobian(
        self, prm: NDArray[np.void], i: int, x0: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Residuals and d(predicted)/d(x0) of every window, by forward differences (one
        simulation per free value, every window perturbed at once)."""
        r = self.weighted(prm, i, x0)
        jn = np.empty((r.shape[0], r.shape[1], N_WINDOW_STATE))
        for k, step in enumerate(_STATE_STEPS):
            x1 = x0.copy()
            x1[:, k] += step
            jn[:, :, k] = (r - self.weighted(prm, i, x1)) / step
        return r, jn

    def projected_jacobian(self, u: NDArray[np.float64]) -> NDArray[np.float64]:
        """d(residuals)/du with the windows' values re-fitted (to first order): each
        parameter's column with its part along the windows' columns removed."""
        cols = []
        for j in range(len(self.p.fit)):
            step = 1e-5
            u1 = u.copy()
            u1[j] += step
            prm = self.record(u1)
            col = []
            for i in range(len(self.p.data)):
                dr = (self.weighted(prm, i, self.x0[i]) - self.res[i]) / step
                jn = self.jn[i]
                a = np.einsum("wrk,wrl->wkl", jn, jn)
                b = np.einsum("wrk,wr->wk", jn, dr)
                coef = np.linalg.solve(a + 1e-12 * np.eye(N_WINDOW_STATE)[None], b[..., None])
                col.append((dr - np.einsum("wrk,wk->wr", jn, coef[..., 0])).ravel())
            cols.append(np.concatenate(col))
        return np.stack(cols, axis=1)


_STATE_STEPS: Final = (1e-6, 1e-5, 1e-6, 1e-5, 1e-6)


@dataclass(frozen=True)
class Fit:
    """The answer of :func:`solve`."""

    problem: Problem
    u: NDArray[np.float64]
    """Log-space offsets of the fitted parameters from their starting values."""
    values: dict[str, float]
    """The fitted parameters' estimates (MAVLink names, declared units)."""
    cov_log: NDArray[np.float64]
    """Covariance of ``log(value)``, (n_fit, n_fit); inf on the diagonal where the log
    does not determine a direction at all."""
    info_log: NDArray[np.float64]
    """Information matrix in log space (the inverse of ``cov_log`` where it exists)."""
    sigma: NDArray[np.float64]
    """Noise level of each channel, estimated from the residuals."""
    rms: NDArray[np.float64]
    """RMS residual of each channel (its units)."""
    samples: int
    evaluations: int
    plant: RobotParams
    window_states: list[NDArray[np.float64]]
    """Per log, each window's fitted values, (n_windows, N_WINDOW_STATE)."""


def solve(problem: Problem, sigma0: NDArray[np.float64] | None = None) -> Fit:
    """Fit ``problem`` (see the module docstring); twice, the second time with each
    channel weighted by the noise level the first fit's residuals show."""
    from scipy.optimize import least_squares

    if not problem.fit:
        raise BadValueError("nothing to fit: every parameter is fixed")
    sigma = np.asarray(sigma0 if sigma0 is not None else _default_sigma(problem), dtype=float)
    lo, hi = bounds_of(problem)
    u = np.zeros(len(problem.fit))
    evaluations = 0
    win = Windows(problem, sigma)
    x0_kept = win.x0
    for _round in range(2):
        win = Windows(problem, sigma)
        if _round:
            win.x0 = x0_kept
        last: dict[str, Any] = {}

        def fun(v: NDArray[np.float64], w: Windows = win, keep: dict[str, Any] = last) -> Any:
            keep["u"] = v.copy()
            return w.project(v)

        def jac(v: NDArray[np.float64], w: Windows = win, keep: dict[str, Any] = last) -> Any:
            seen = keep.get("u")
            if seen is None or not np.array_equal(seen, v):
                w.project(v)
                keep["u"] = v.copy()
            return w.projected_jacobian(v)

        res = least_squares(
            fun, u, jac=jac, bounds=(lo, hi), method="trf", x_scale=1.0,
            xtol=1e-8, ftol=1e-10, gtol=1e-10, max_nfev=60,
        )  # fmt: skip
        evaluations += int(res.nfev) + int(res.njev or 0)
        u = res.x
        win.project(u)
        x0_kept = win.x0
        raw = np.concatenate(
            [
                (r.reshape(r.shape[0], -1, N_CHANNELS) * sigma).reshape(-1, N_CHANNELS)
                for r in win.res
            ]
        )
        rms = np.sqrt(np.mean(raw**2, axis=0))
        sigma = np.maximum(rms, 1e-9)
    # The answer's Jacobian and residuals under the final weights.
    win = Windows(problem, sigma)
    win.x0 = x0_kept
    r = win.project(u)
    jp = win.projected_jacobian(u)
    n_free = len(u) + problem.n_windows * N_WINDOW_STATE
    s2 = float(r @ r) / max(1, r.size - n_free)
    info = jp.T @ jp / s2
    cov = _covariance(info)
    plant = plant_of(problem, u)
    values = {name: _spec_value(name, plant) for name in problem.fit}
    return Fit(
        problem=problem,
        u=u,
        values=values,
        cov_log=cov,
        info_log=info,
        sigma=sigma,
        rms=rms,
        samples=int(r.size // N_CHANNELS),
        evaluations=evaluations,
        plant=plant,
        window_states=x0_kept,
    )


def _default_sigma(problem: Problem) -> NDArray[np.float64]:
    p = problem.base
    cpr = float(p.sim_enc_cpr)
    return np.array([0.003, 2.0 * math.pi / cpr / math.sqrt(12.0) + 1e-5, 0.066, 0.066])


def _covariance(info: NDArray[np.float64]) -> NDArray[np.float64]:
    """The inverse of ``info`` through its eigen-decomposition; a direction with no
    information has an infinite variance (the diagonal of every parameter in it)."""
    lam, vec = np.linalg.eigh(info)
    top = max(float(lam.max()), 1e-300)
    good = lam > top * 1e-12
    inv = np.where(good, 1.0 / np.where(good, lam, 1.0), 0.0)
    cov = (vec * inv) @ vec.T
    lost = vec[:, ~good]
    if lost.size:
        touched = np.any(np.abs(lost) > 1e-3, axis=1)
        for i in np.flatnonzero(touched):
            cov[i, i] = math.inf
    return np.asarray(cov)
