"""The gray-box fit: the plant's parameters and every window's state by least squares.

The unknowns are the fitted parameters, in log space (``value = start * exp(u)``, so
they stay positive and their intervals are relative; those whose natural value may be 0,
:data:`LINEAR`, as ``start + scale * u``), and each window's free values
(:data:`analysis.identify.shooting.N_WINDOW_STATE`). The residuals are the differences
between the logged and the predicted sensors, each channel divided by its noise level;
the levels are estimated from the residuals of a first, coarse fit (two integrator steps
per control period) and the fit is repeated with them at the plant's own physics rate
(the noise of a real robot's sensors is not in its log; a coarser integrator than the
plant's leaves a bias of a few tenths of a percent, larger than the intervals). Both
are solved for the parameters and all windows at once (:mod:`analysis.identify.lm`:
Levenberg-Marquardt, the windows eliminated by their Schur complement).

The parameters' covariance starts from the inverse of the Gauss-Newton information with
the windows' values eliminated, scaled by the residuals' variance and by their
correlation time (:func:`correlation_time`); it is widened, direction by direction, to
the window-robust (sandwich) estimate wherever the windows' scores scatter more than
that model says (:func:`robust_covariance`): a plant a little off, or noise that is not
white, shows there. Its eigenvectors are the combinations of parameters the log
determines (a small variance) and those it does not.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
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
    demand: bool = False
    """The plant's input is the logged demand through the motors (else the logged
    torques, the motors' own output)."""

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
    demand: bool = False,
    start: Mapping[str, float] | None = None,
    clipped_too: bool = False,
) -> Problem:
    """The fitting problem of ``data``: ``fit`` free, ``fixed`` held at their values.
    ``demand``: the plant is driven by the controller's logged demand through the DC
    motors' model (the motors' constants may then be fitted with the rest), else by the
    logged torques the motors gave. ``start``: where some fitted parameters start
    (a first estimate), instead of the controller's model or the declared default.
    ``clipped_too``: also the held-out windows in which a motor's demand was clipped."""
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
    values.update({k: v for k, v in (start or {}).items() if k in fit})
    values.update(fixed)
    # The logged torques are the applied ones; the demand goes through the motors.
    values["MOT_MODEL"] = 1.0 if demand else 0.0
    values["SIM_NOISE"] = 0.0
    base = from_values(RobotParams, values)
    length = max(4, round(window_s / first.dt_s))
    starts, measured, x0s = [], [], []
    for d in data:
        st = windows(d, length, holdout)
        if clipped_too:
            # The held-out part's windows too where a motor clipped: the motors' limits
            # are seen only there, often at a chirp's fast end.
            from analysis.identify.motors import CLIPPED_NM

            every = windows(d, length, 0.0)
            clipped = np.abs(d.demand_l_nm - d.tq_l_nm) > CLIPPED_NM
            rows = every[:, None] + np.arange(length)[None, :]
            hit = clipped[rows].any(axis=1) if every.size else np.zeros(0, dtype=bool)
            late = every > (st[-1] if st.size else -1)
            st = np.concatenate([st, every[hit & late]])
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
    problem = Problem(data, tuple(fit), base, length, starts, measured, x0s, demand)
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


class Shooting:
    """The windows' weighted residuals and their Jacobians at a plant: the simulations of
    :func:`analysis.identify.lm.solve_blocks` (``substeps`` RK4 steps per control
    period; None: the plant's own physics rate)."""

    def __init__(self, problem: Problem, sigma: NDArray[np.float64], substeps: int | None) -> None:
        self.p = problem
        self.sigma = sigma
        self.substeps = substeps
        self.st = np.zeros(max(len(st) for st in problem.starts), STATE_DTYPE)
        self.sims = 0

    def record(self, u: NDArray[np.float64]) -> NDArray[np.void]:
        """The plant's parameter record at fit coordinates ``u``: ideal actuators when the
        input is the logged torques (the motors' after their limits and deadband)."""
        prm = pack_params(plant_of(self.p, u))
        if self.substeps is not None:
            prm[0]["n_sub"] = float(self.substeps)
            prm[0]["h"] = prm[0]["dt"] / self.substeps
        if not self.p.demand:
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
        left, right = (d.demand_l_nm, d.demand_r_nm) if self.p.demand else (d.tq_l_nm, d.tq_r_nm)
        predict(prm, self.st, self.p.starts[i], self.p.length, x0, left, right, out)
        r = (self.p.measured[i] - out) / self.sigma
        return r.reshape(r.shape[0], -1)

    def residuals(
        self, u: NDArray[np.float64], xs: list[NDArray[np.float64]]
    ) -> list[NDArray[np.float64]]:
        prm = self.record(u)
        return [self.weighted(prm, i, x) for i, x in enumerate(xs)]

    def jacobians(
        self,
        u: NDArray[np.float64],
        xs: list[NDArray[np.float64]],
        rs: list[NDArray[np.float64]],
        *,
        params: bool = True,
    ) -> tuple[list[NDArray[np.float64]], list[NDArray[np.float64]]]:
        """d(predicted)/d(window values) and d(predicted)/du, weighted, by forward
        differences: one simulation per window value (every window perturbed at once)
        and one per parameter."""
        prm = self.record(u)
        jx, ju = [], []
        for i, (x, r) in enumerate(zip(xs, rs, strict=True)):
            j = np.empty((r.shape[0], r.shape[1], N_WINDOW_STATE))
            for k, step in enumerate(_STATE_STEPS):
                x1 = x.copy()
                x1[:, k] += step
                j[:, :, k] = (r - self.weighted(prm, i, x1)) / step
            jx.append(j)
            ju.append(np.empty((r.shape[0], r.shape[1], u.size if params else 0)))
        for k in range(u.size if params else 0):
            u1 = u.copy()
            u1[k] += _PARAM_STEP
            prm = self.record(u1)
            for i, (x, r) in enumerate(zip(xs, rs, strict=True)):
                ju[i][:, :, k] = (r - self.weighted(prm, i, x)) / _PARAM_STEP
        return jx, ju


_STATE_STEPS: Final = (1e-6, 1e-5, 1e-6, 1e-5, 1e-6)
_PARAM_STEP: Final = 1e-5
#: Weight of a faint pull of every fit coordinate towards its start (one unit of ``u``
#: costs as much as one sample's residual at its noise level): a direction the log does
#: not determine stays where it started instead of wandering, and the solver's steps stay
#: well posed; every direction the log determines is not moved by it.
PRIOR: Final = 1.0
#: A window whose RMS residual is beyond this many times the median window's is an
#: outlier.
OUTLIER: Final = 10.0
#: Most fits at the noise levels of the residuals (the first one's are its defaults').
ROUNDS: Final = 3
#: The fit's own resolution (relative, 1 sd) of a parameter fitted in log space.
RESOLUTION: Final = 2.5e-4
#: About how many windows the first, coarse fit uses.
COARSE_WINDOWS: Final = 40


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
    """Per round: converged (1) or out of iterations (0), and the Jacobians taken."""
    inflation: float = 1.0
    """How much wider than the white-noise intervals the reported ones are (the largest
    variance ratio over the directions the log determines)."""


def solve(problem: Problem, sigma0: NDArray[np.float64] | None = None) -> Fit:
    """Fit ``problem`` (see the module docstring): first coarsely, at the default noise
    levels, then at the plant's own physics rate with each channel weighted by the noise
    level the residuals show, the windows the plant cannot follow left out, until the
    levels settle."""
    from analysis.identify.lm import fit_windows, solve_blocks

    if not problem.fit:
        raise BadValueError("nothing to fit: every parameter is fixed")
    sigma = np.asarray(sigma0 if sigma0 is not None else _default_sigma(problem), dtype=float)
    bounds = bounds_of(problem)
    n_res = problem.n_windows * problem.length * N_CHANNELS
    evaluations = 0
    status: list[tuple[int, int]] = []
    # A start near the answer, cheaply: a few of the windows, two integrator steps per
    # control period (a small bias, and noise levels to weigh the channels by).
    every = max(1, problem.n_windows // COARSE_WINDOWS)
    few = replace(
        problem,
        starts=[s[::every] for s in problem.starts],
        measured=[m[::every] for m in problem.measured],
        x0=[x[::every] for x in problem.x0],
    )
    # (The motors' back-EMF is stiff: driven through them, the plant's own rate.)
    ev = Shooting(few, sigma, None if problem.demand else 2)
    ones = [np.ones(len(s)) for s in few.starts]
    sol = solve_blocks(
        ev.residuals, ev.jacobians, np.zeros(len(problem.fit)), few.x0, bounds, ones,
        prior=PRIOR, tol=1e-3, max_iter=25,
    )  # fmt: skip
    evaluations += ev.sims
    status.append((int(sol.converged), sol.iterations))
    u = sol.u
    sigma = np.maximum(np.sqrt(np.mean(_raw(sol.residuals, sigma, ones) ** 2, axis=0)), 1e-9)
    xs = [x.copy() for x in problem.x0]
    for x, fitted in zip(xs, sol.xs, strict=True):
        x[::every] = fitted
    keep = [np.ones(len(s)) for s in problem.starts]
    for rnd in range(ROUNDS):
        ev = Shooting(problem, sigma, None)
        if rnd == 0:
            # Every window's own values at that plant first, the parameters held (a
            # window's values alone are a small problem, nearly linear).
            prm = ev.record(u)

            def res_x(xs: list[NDArray[np.float64]], ev: Shooting = ev, prm: Any = prm) -> Any:
                return [ev.weighted(prm, i, x) for i, x in enumerate(xs)]

            def jac_x(
                xs: list[NDArray[np.float64]], rs: list[NDArray[np.float64]], ev: Shooting = ev,
                u: NDArray[np.float64] = u,
            ) -> Any:  # fmt: skip
                return ev.jacobians(u, xs, rs, params=False)[0]

            xs, _ = fit_windows(res_x, jac_x, xs)
        sol = solve_blocks(
            ev.residuals, ev.jacobians, u, xs, bounds, keep, prior=PRIOR,
            tol=0.01 / n_res, max_iter=60,
        )  # fmt: skip
        evaluations += ev.sims
        status.append((int(sol.converged), sol.iterations))
        u, xs = sol.u, sol.xs
        raw = _raw(sol.residuals, sigma, keep)
        new_sigma = np.maximum(np.sqrt(np.mean(raw**2, axis=0)), 1e-9)
        settled = bool(np.all(np.abs(np.log(new_sigma / sigma)) < 0.2))
        weighed = sigma  # the levels this round's residuals are divided by
        changed = False
        if rnd == 0:
            # The windows the plant cannot follow at all (an event it does not model: a
            # knock, a wheel off the ground) are left out, chosen once.
            out = _inliers(sol.residuals, sigma, new_sigma)
            changed = any(bool(np.any(a != b)) for a, b in zip(out, keep, strict=True))
            keep = out
        sigma = new_sigma
        if settled and not changed:
            break
    from analysis.identify.lm import projected

    s_info, scores = projected(sol, keep)
    n_used = sum(int(k.sum()) for k in keep)
    n_free = len(u) + n_used * N_WINDOW_STATE
    r2 = sum(float(np.sum(k[:, None] * r * r)) for r, k in zip(sol.residuals, keep, strict=True))
    s2 = r2 / max(1, n_used * problem.length * N_CHANNELS - n_free)
    # Residuals that are not white (a model a little off, the encoders' quantisation)
    # carry fewer independent samples than they number: the information shrinks by
    # their correlation time (Bartlett's factor, 1 + 2 sum of the autocorrelations).
    inflation = correlation_time(sol.residuals, keep)
    used = np.concatenate([k > 0 for k in keep])
    cov, info, widened = robust_covariance(s_info / (s2 * inflation), s_info, scores[used])
    # No interval is narrower than the fit's own resolution (its difference steps and
    # its convergence tolerance): a part in RESOLUTION of a parameter fitted in log space.
    for i, name in enumerate(problem.fit):
        if name not in LINEAR and math.isfinite(cov[i, i]):
            cov[i, i] += RESOLUTION**2
    plant = plant_of(problem, u)
    values = {name: float(to_values(plant)[name]) for name in problem.fit}
    return Fit(
        problem=problem,
        u=u,
        values=values,
        cov_u=cov,
        info_u=info,
        sigma=sigma,
        rms=np.sqrt(np.mean(_raw(sol.residuals, weighed, keep) ** 2, axis=0)),
        samples=n_used * problem.length,
        dropped=problem.n_windows - n_used,
        evaluations=evaluations,
        plant=plant,
        window_states=xs,
        status=status,
        inflation=widened,
    )


def _raw(
    rs: Sequence[NDArray[np.float64]],
    sigma: NDArray[np.float64],
    keep: Sequence[NDArray[np.float64]],
) -> NDArray[np.float64]:
    """The kept windows' residuals in each channel's unit, (rows, N_CHANNELS)."""
    parts = [
        (r.reshape(r.shape[0], -1, N_CHANNELS) * sigma)[k > 0].reshape(-1, N_CHANNELS)
        for r, k in zip(rs, keep, strict=True)
    ]
    return np.concatenate(parts)


def _inliers(
    rs: Sequence[NDArray[np.float64]], sigma: NDArray[np.float64], noise: NDArray[np.float64]
) -> list[NDArray[np.float64]]:
    """1 for each window whose RMS residual (at the noise levels ``noise``) is within
    :data:`OUTLIER` times the median window's, else 0."""
    costs = []
    for r in rs:
        raw = r.reshape(r.shape[0], -1, N_CHANNELS) * sigma / noise
        costs.append(np.sqrt(np.mean(raw.reshape(r.shape[0], -1) ** 2, axis=1)))
    median = max(float(np.median(np.concatenate(costs))), 1e-12)
    return [(c <= OUTLIER * median).astype(np.float64) for c in costs]


def correlation_time(
    rs: Sequence[NDArray[np.float64]], keep: Sequence[NDArray[np.float64]], lags: int = 10
) -> float:
    """Bartlett's factor ``1 + 2 sum_k rho_k`` (k = 1 .. ``lags``) of the weighted
    residuals within the kept windows, the largest over the channels (at least 1)."""
    worst = 1.0
    for c in range(N_CHANNELS):
        num = np.zeros(lags + 1)
        for r, k in zip(rs, keep, strict=True):
            e = r.reshape(r.shape[0], -1, N_CHANNELS)[k > 0, :, c]
            if e.size == 0:
                continue
            for lag in range(lags + 1):
                num[lag] += float(np.sum(e[:, lag:] * e[:, : e.shape[1] - lag]))
        if num[0] <= 0.0:
            continue
        rho = num[1:] / num[0]
        worst = max(worst, 1.0 + 2.0 * float(np.sum(np.clip(rho, 0.0, None))))
    return worst


def robust_covariance(
    info: NDArray[np.float64], s_info: NDArray[np.float64], scores: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """The covariance of ``info`` (the model's: white noise, Bartlett's factor), widened
    along each direction where the window-robust (sandwich) estimate
    ``S^-1 (sum_w g_w g_w^T) S^-1`` is wider (``s_info``: S, unscaled; ``scores``: the
    windows' g_w, (n_windows, p)); never narrowed. Returns the covariance, its
    information, and the largest widening (a variance ratio, at least 1)."""
    lam, vec = np.linalg.eigh(0.5 * (info + info.T))
    top = max(float(lam.max()), 1e-300)
    good = lam > top * 1e-12
    vg, lg = vec[:, good], lam[good]
    n_w, p = scores.shape
    widest = 1.0
    if n_w > p + 1:
        # The windows' scores, each counted as one independent sample (a small-sample
        # factor for the parameters estimated from them).
        meat = scores.T @ scores * (n_w / (n_w - p))
        ls, vs = np.linalg.eigh(0.5 * (s_info + s_info.T))
        okay = ls > max(float(ls.max()), 1e-300) * 1e-12
        s_inv = (vs[:, okay] / ls[okay]) @ vs[:, okay].T
        sandwich = s_inv @ meat @ s_inv
        # In the model's whitened coordinates (its covariance is I there), the sandwich's
        # eigenvalues below 1 are raised to 1.
        t = vg * np.sqrt(lg)
        mu, rot = np.linalg.eigh(t.T @ sandwich @ t)
        mu = np.maximum(mu, 1.0)
        widest = float(mu.max())
    else:
        rot, mu = np.eye(lg.size), np.ones(lg.size)
    half = vg / np.sqrt(lg)
    cov = half @ rot @ np.diag(mu) @ rot.T @ half.T
    full = vg * np.sqrt(lg)
    inf_u = full @ rot @ np.diag(1.0 / mu) @ rot.T @ full.T
    lost = vec[:, ~good]
    if lost.size:
        touched = np.any(np.abs(lost) > 1e-3, axis=1)
        for i in np.flatnonzero(touched):
            cov[i, i] = math.inf
    return np.asarray(cov), np.asarray(inf_u), widest


def _default_sigma(problem: Problem) -> NDArray[np.float64]:
    p = problem.base
    cpr = float(p.sim_enc_cpr)
    return np.array([0.003, 2.0 * math.pi / cpr / math.sqrt(12.0) + 1e-5, 0.066, 0.066])
