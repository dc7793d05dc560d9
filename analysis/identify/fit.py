"""The gray-box fit: the plant's parameters and every window's state by least squares.

The unknowns are the fitted parameters, in log space (``value = start * exp(u)``, so
they stay positive and their intervals are relative; those whose natural value may be 0,
:data:`LINEAR`, as ``start + scale * u``), and each window's free values
(:data:`analysis.identify.shooting.N_WINDOW_STATE`). The residuals are the differences
between the logged and the predicted sensors, each channel divided by its noise level;
the levels are estimated from the residuals of a first fit and the fit is repeated with
them (the noise of a real robot's sensors is not in its log). The windows' values are
fitted inside, for each plant tried (:class:`Windows`, a variable projection: a window's
rows depend on its own values and on the parameters only), and the parameters outside by
scipy's least squares.

The parameters' covariance is the inverse of the Gauss-Newton information with the
windows' values eliminated (the variable projection's Jacobian), scaled by the
residuals' variance and by their correlation time (:func:`correlation_time`).
Its eigenvectors are the combinations of parameters the log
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
from protocol.params import from_values, to_values
from sim_robot.layout import STATE_DTYPE, pack_params
from sim_robot.params import PARAM_SPECS, RobotParams

#: Default window length (s).
WINDOW_S: Final = 0.25
#: The held-out share of each log's free rows (its end), for validation.
HOLDOUT: Final = 0.25
#: Channel names, in the order of :data:`~analysis.identify.shooting.N_CHANNELS`.
CHANNELS: Final = ("gyro", "wheel angle", "accel forward", "accel up")
_SPECS: Final = {s.name: s for s in PARAM_SPECS}
#: Parameters fitted on a linear scale (their natural value may be 0), with the step of
#: one unit of the fit's coordinate; every other one is fitted in log space.
LINEAR: Final = {"SIM_FRIC_V": 0.01, "SIM_FRIC_C": 0.01, "SIM_IMU_PITCH": 1.0}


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
    for name in fit:
        # A fitted parameter starts from the controller's model of it (the user's best
        # guess), else its declared default: never from the plant a simulator's log
        # carries, which is the answer.
        model = "MDL_" + name.removeprefix("SIM_")
        values[name] = (
            values.get(model, _SPECS[name].default) if model in _SPECS else (_SPECS[name].default)
        )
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


def start_value(name: str, params: RobotParams) -> float:
    """Where the fit of ``name`` starts: its value in ``params``; a body inertia of 0 (a
    uniform rod, SIM_JB's default) as the rod's own M_b L^2 / 3."""
    v = float(to_values(params)[name])
    if name == "SIM_JB" and v <= 0.0:
        return params.sim_mb_kg * params.sim_l_m**2 / 3.0
    return v


def value_at(name: str, start: float, u: float) -> float:
    """The value of ``name`` at fit coordinate ``u`` from ``start``."""
    scale = LINEAR.get(name)
    return start + scale * u if scale is not None else start * math.exp(u)


def plant_of(problem: Problem, u: NDArray[np.float64]) -> RobotParams:
    """The plant at fit coordinates ``u`` of the fitted parameters (each within its
    declared range)."""
    values = {}
    for name, v in zip(problem.fit, u, strict=True):
        spec = _SPECS[name]
        x = value_at(name, start_value(name, problem.base), float(v))
        values[name] = min(max(x, spec.minimum), spec.maximum)
    return from_values(RobotParams, values, base=problem.base)


def bounds_of(problem: Problem) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Bounds of the fit coordinates: the parameters' declared ranges."""
    lo, hi = [], []
    for name in problem.fit:
        spec = _SPECS[name]
        v = start_value(name, problem.base)
        scale = LINEAR.get(name)
        if scale is not None:
            lo.append((spec.minimum - v) / scale)
            hi.append((spec.maximum - v) / scale)
        else:
            lo.append(math.log(max(spec.minimum, 1e-6 * v, 1e-12) / v) + 1e-9)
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

    def __init__(
        self,
        problem: Problem,
        sigma: NDArray[np.float64],
        substeps: int | None = None,
        *,
        trim: bool = False,
    ) -> None:
        self.p = problem
        self.sigma = sigma
        self.substeps = substeps if substeps is not None else substeps_for(problem)
        self.trim = trim
        self.st = np.zeros(max(len(st) for st in problem.starts), STATE_DTYPE)
        self.x0 = [x.copy() for x in problem.x0]
        self.jn: list[NDArray[np.float64]] = []
        self.res: list[NDArray[np.float64]] = []
        self.keep: list[NDArray[np.bool_]] = []
        self.sims = 0

    def record(self, u: NDArray[np.float64]) -> NDArray[np.void]:
        """The plant's parameter record at log-space offsets ``u``: ideal actuators, and
        one RK4 step per control period (the windows are smooth; the integrator's
        substeps only buy accuracy the fit does not need)."""
        prm = pack_params(plant_of(self.p, u))
        if self.substeps is not None:
            prm[0]["n_sub"] = float(self.substeps)
            prm[0]["h"] = prm[0]["dt"] / self.substeps
        # The logged torques are the motors' after their deadband: none again here.
        prm[0]["mot_db"] = 0.0
        return prm

    def weighted(
        self, prm: NDArray[np.void], i: int, x0: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Weighted residuals (logged - predicted) / sigma of log ``i``'s windows from
        ``x0``: (n_windows, length * N_CHANNELS)."""
        d = self.p.data[i]
        self.sims += 1
        out = np.empty_like(self.p.measured[i])
        predict(prm, self.st, self.p.starts[i], self.p.length, x0, d.tq_l_nm, d.tq_r_nm, out)
        r = (self.p.measured[i] - out) / self.sigma
        return r.reshape(r.shape[0], -1)

    def project(self, u: NDArray[np.float64], iterations: int | None = None) -> NDArray[np.float64]:
        """Fit every window's values at the plant ``u``; the weighted residuals, flat.

        Gauss-Newton, all windows at once, from the last plant's answer (at first the
        log's starting values), until no window's residual falls by a part in 1e4 (at
        most ``iterations`` steps). A step is kept only where it lowers its window's
        residual (else a quarter of it, else none): a window whose start the
        linearisation misjudges cannot throw its values far off. With ``trim``, windows
        the plant cannot follow at all (residuals beyond :data:`OUTLIER` times the median
        window's) weigh nothing: an event the plant does not model (a knock, a wheel off
        the ground) is not fitted.
        """
        prm = self.record(u)
        n_it = iterations if iterations is not None else 6
        self.jn, self.res = [], []
        for i in range(len(self.p.data)):
            x0 = self.x0[i]
            r = self.weighted(prm, i, x0)
            # One Jacobian of the windows per call: the steps after the first reuse it (a
            # window's prediction is close to linear in its values).
            r, jn = self._window_jacobian(prm, i, x0, r)
            jt = jn.transpose(0, 2, 1)
            a = jt @ jn
            damp = 1e-12 + 1e-9 * np.trace(a, axis1=1, axis2=2)
            a += np.eye(N_WINDOW_STATE)[None] * damp[:, None, None]
            for _ in range(n_it):
                g = (jt @ r[..., None])[..., 0]
                # r = measured - predicted and jn = d(predicted): the step is +.
                step = np.linalg.solve(a, g[..., None])[..., 0]
                cost0 = np.sum(r * r, axis=1)
                cost = cost0
                for frac in (1.0, 0.25):
                    trial = x0 + frac * step
                    rt = self.weighted(prm, i, trial)
                    better = np.sum(rt * rt, axis=1) < cost
                    x0 = np.where(better[:, None], trial, x0)
                    r = np.where(better[:, None], rt, r)
                    cost = np.sum(r * r, axis=1)
                    if better.all():
                        break
                    step = np.where(better[:, None], 0.0, step)
                # Converged where no window's residual still falls by a part in 1e4.
                if np.all(cost0 - cost <= 1e-4 * cost0 + 1e-12):
                    break
            self.x0[i] = x0
            self.res.append(r * self.weights(i, r)[:, None])
            self.jn.append(jn)
        return np.concatenate([r.ravel() for r in self.res])

    def weights(self, i: int, r: NDArray[np.float64]) -> NDArray[np.float64]:
        """1 for each window of log ``i`` the plant follows, 0 for an outlier (with
        ``trim``; else every window counts); the outliers are chosen once, at the first
        plant seen, and kept."""
        if not self.trim:
            return np.ones(r.shape[0])
        if i >= len(self.keep):
            cost = np.sqrt(np.mean(r * r, axis=1))
            self.keep.append(cost <= OUTLIER * max(float(np.median(cost)), 1e-12))
        return self.keep[i].astype(np.float64)

    def _window_jacobian(
        self, prm: NDArray[np.void], i: int, x0: NDArray[np.float64], r: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Residuals ``r`` at ``x0`` and d(predicted)/d(x0) of every window, by forward
        differences (one simulation per free value, every window perturbed at once)."""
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
                wts = self.weights(i, self.res[i])[:, None]
                dr = (self.weighted(prm, i, self.x0[i]) * wts - self.res[i]) / step
                jn = self.jn[i] * wts[:, :, None]
                jt = jn.transpose(0, 2, 1)
                a = jt @ jn
                b = (jt @ dr[..., None])[..., 0]
                coef = np.linalg.solve(a + 1e-12 * np.eye(N_WINDOW_STATE)[None], b[..., None])
                col.append((dr - (jn @ coef)[..., 0]).ravel())
            cols.append(np.concatenate(col))
        return np.stack(cols, axis=1)


def substeps_for(problem: Problem) -> int:
    """RK4 steps per control period in the fit: one, or two where the drivetrain's
    friction is in play (its Coulomb part, linear only near standstill, is stiff there)."""
    base = problem.base
    fric = base.sim_fric_v > 0.0 or base.sim_fric_c_nm > 0.0
    fric = fric or any(n in ("SIM_FRIC_V", "SIM_FRIC_C") for n in problem.fit)
    return 2 if fric else 1


_STATE_STEPS: Final = (1e-6, 1e-5, 1e-6, 1e-5, 1e-6)
#: Weight of a faint pull of every fit coordinate towards its start (one unit of ``u``
#: costs as much as one sample's residual at its noise level): a direction the log does
#: not determine stays where it started instead of wandering, and the solver's steps stay
#: well posed; every direction the log determines is not moved by it.
PRIOR: Final = 1.0
#: A window whose RMS residual is beyond this many times the median window's is an
#: outlier.
OUTLIER: Final = 10.0


@dataclass(frozen=True)
class Fit:
    """The answer of :func:`solve`."""

    problem: Problem
    u: NDArray[np.float64]
    """Log-space offsets of the fitted parameters from their starting values."""
    values: dict[str, float]
    """The fitted parameters' estimates (MAVLink names, declared units)."""
    cov_u: NDArray[np.float64]
    """Covariance of the fit coordinates ``u`` (log(value), or value / scale for
    :data:`LINEAR`), (n_fit, n_fit); inf on the diagonal where the log does not determine
    a direction at all."""
    info_u: NDArray[np.float64]
    """Information matrix of ``u`` (the inverse of ``cov_u`` where it exists)."""
    sigma: NDArray[np.float64]
    """Noise level of each channel, estimated from the residuals."""
    rms: NDArray[np.float64]
    """RMS residual of each channel (its units)."""
    samples: int
    evaluations: int
    plant: RobotParams
    dropped: int
    """Windows left out: the plant could not follow them (outliers)."""
    window_states: list[NDArray[np.float64]]
    """Per log, each window's fitted values, (n_windows, N_WINDOW_STATE)."""
    status: list[tuple[int, int]]
    """Per round, the solver's status (scipy's: 0 out of evaluations) and evaluations."""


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
    kept: list[NDArray[np.bool_]] = []
    status: list[tuple[int, int]] = []
    for _round in range(2):
        # The second round weighs each channel by its noise and leaves out the windows
        # the first round's plant cannot follow.
        win = Windows(problem, sigma, trim=_round > 0)
        if _round:
            win.x0 = x0_kept
        last: dict[str, Any] = {}

        def fun(v: NDArray[np.float64], w: Windows = win, keep: dict[str, Any] = last) -> Any:
            keep["u"] = v.copy()
            return np.concatenate([w.project(v), PRIOR * v])

        def jac(v: NDArray[np.float64], w: Windows = win, keep: dict[str, Any] = last) -> Any:
            seen = keep.get("u")
            if seen is None or not np.array_equal(seen, v):
                w.project(v)
                keep["u"] = v.copy()
            return np.vstack([w.projected_jacobian(v), PRIOR * np.eye(v.size)])

        # The first round only finds the noise levels and the outliers: coarsely.
        tol = 1e-8 if _round else 1e-4
        # Levenberg-Marquardt: its damping walks the narrow valleys of correlated
        # parameters (mass against centre-of-mass height) where a trust region's
        # dogleg crawls; the ranges are kept by the plant (plant_of clips into them).
        res = least_squares(
            fun, np.clip(u, lo, hi), jac=jac, method="lm", x_scale="jac",
            xtol=tol, ftol=tol * 1e-2, gtol=tol * 1e-2, max_nfev=100,
        )  # fmt: skip
        evaluations += win.sims
        status.append((int(res.status), int(res.nfev)))
        u = np.clip(res.x, lo, hi)
        win.project(u)
        x0_kept = win.x0
        kept = win.keep
        raw = np.concatenate(
            [
                (r.reshape(r.shape[0], -1, N_CHANNELS) * sigma)[_kept(win, i)].reshape(
                    -1, N_CHANNELS
                )
                for i, r in enumerate(win.res)
            ]
        )
        rms = np.sqrt(np.mean(raw**2, axis=0))
        new_sigma = np.maximum(rms, 1e-9)
        same = bool(np.all(np.abs(np.log(new_sigma / sigma)) < 0.2))
        sigma = new_sigma
        if _round == 0 and same and not _any_outlier(win, sigma):
            # The first round's weights were the noise already, and every window is
            # one the plant follows: a second round would find the same answer.
            kept = [np.ones(len(s), dtype=bool) for s in problem.starts]
            break
    # The answer's Jacobian and residuals under the final weights.
    win = Windows(problem, sigma, trim=True)
    win.x0 = x0_kept
    win.keep = kept
    r = win.project(u)
    jp = win.projected_jacobian(u)
    n_used = sum(int(k.sum()) for k in win.keep)
    n_free = len(u) + n_used * N_WINDOW_STATE
    s2 = float(r @ r) / max(1, n_used * problem.length * N_CHANNELS - n_free)
    # Residuals that are not white (a model a little off, the encoders' quantisation)
    # carry fewer independent samples than they number: the information shrinks by
    # their correlation time (Bartlett's factor, 1 + 2 sum of the autocorrelations).
    inflation = correlation_time(win)
    info = jp.T @ jp / (s2 * inflation)
    cov = _covariance(info)
    plant = plant_of(problem, u)
    values = {name: float(to_values(plant)[name]) for name in problem.fit}
    return Fit(
        problem=problem,
        u=u,
        values=values,
        cov_u=cov,
        info_u=info,
        sigma=sigma,
        rms=rms,
        samples=n_used * problem.length,
        dropped=problem.n_windows - n_used,
        evaluations=evaluations,
        plant=plant,
        window_states=x0_kept,
        status=status,
    )


def _any_outlier(win: Windows, sigma: NDArray[np.float64]) -> bool:
    """Whether a window's residuals (at the noise ``sigma``) are beyond :data:`OUTLIER`
    times the median window's."""
    for r in win.res:
        raw = r.reshape(r.shape[0], -1, N_CHANNELS) * win.sigma / sigma
        cost = np.sqrt(np.mean(raw.reshape(r.shape[0], -1) ** 2, axis=1))
        if np.any(cost > OUTLIER * max(float(np.median(cost)), 1e-12)):
            return True
    return False


def correlation_time(win: Windows, lags: int = 10) -> float:
    """Bartlett's factor ``1 + 2 sum_k rho_k`` (k = 1 .. ``lags``) of the weighted
    residuals within the kept windows, the largest over the channels (at least 1)."""
    worst = 1.0
    for c in range(N_CHANNELS):
        num = np.zeros(lags + 1)
        for i, r in enumerate(win.res):
            e = r.reshape(r.shape[0], -1, N_CHANNELS)[_kept(win, i), :, c]
            if e.size == 0:
                continue
            for k in range(lags + 1):
                num[k] += float(np.sum(e[:, k:] * e[:, : e.shape[1] - k]))
        if num[0] <= 0.0:
            continue
        rho = num[1:] / num[0]
        worst = max(worst, 1.0 + 2.0 * float(np.sum(np.clip(rho, 0.0, None))))
    return worst


def _kept(win: Windows, i: int) -> NDArray[np.bool_]:
    return win.keep[i] if win.trim and i < len(win.keep) else np.ones(len(win.x0[i]), dtype=bool)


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
