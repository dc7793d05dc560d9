"""Levenberg-Marquardt over the parameters and every window's values at once.

The unknowns of a multiple-shooting fit are a few parameters ``u`` shared by all windows
and each window's own values ``x_w`` (its starting state). A window's residuals depend
on its own values and on the parameters only, so the Gauss-Newton matrix is an arrow:
a small dense block per window (``A_w = J_xw^T J_xw``), its coupling to the parameters
(``B_w = J_xw^T J_uw``) and the parameters' block (``C = sum J_uw^T J_uw``). Each step
eliminates the windows by their Schur complement (``S = C - sum B_w^T A_w^-1 B_w``), solves
for the parameters, then for every window at once: one step costs a handful of
simulations however many windows there are, and the whole problem converges as
Gauss-Newton does (a few steps), where a variable projection refits every window for each
plant tried.

Residuals come already weighted (divided by each channel's noise); ``weights`` (one per
window, 0 or 1) leave windows out. ``prior`` pulls every parameter faintly towards its
start (``prior * u`` as residuals): a direction the log does not determine stays put.
Everything here is arrays: the simulations are the caller's callables.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Arrays = list[NDArray[np.float64]]
#: Steps taken on one Jacobian at most.
REFRESH = 3
#: residuals(u, xs) -> per log, weighted residuals (n_windows, m).
Residuals = Callable[[NDArray[np.float64], Arrays], Arrays]
#: jacobians(u, xs, rs) -> per log, d(predicted)/dx (n_windows, m, k) and
#: d(predicted)/du (n_windows, m, p), weighted as the residuals are.
Jacobians = Callable[[NDArray[np.float64], Arrays, Arrays], tuple[Arrays, Arrays]]


@dataclass(frozen=True)
class Solution:
    """Where :func:`solve_blocks` stopped, with the last Jacobians (at ``u``, ``xs``)."""

    u: NDArray[np.float64]
    xs: Arrays
    residuals: Arrays
    """Per log, the weighted residuals at the answer, windows left out included."""
    jx: Arrays
    ju: Arrays
    cost: float
    iterations: int
    converged: bool


def _cost(
    rs: Arrays, weights: Sequence[NDArray[np.float64]], prior: float, u: NDArray[np.float64]
) -> float:
    total = float(prior**2 * (u @ u))
    for r, w in zip(rs, weights, strict=True):
        total += float(np.sum(w * np.sum(r * r, axis=1)))
    return total


def solve_blocks(
    residuals: Residuals,
    jacobians: Jacobians,
    u0: NDArray[np.float64],
    xs0: Arrays,
    bounds: tuple[NDArray[np.float64], NDArray[np.float64]],
    weights: Sequence[NDArray[np.float64]],
    *,
    prior: float,
    tol: float = 1e-8,
    max_iter: int = 60,
) -> Solution:
    """Minimise ``sum_w weight_w |r_w(u, x_w)|^2 + prior^2 |u|^2`` from ``u0``, ``xs0``
    (``u`` kept within ``bounds``); stops when a step lowers the cost by less than ``tol``
    of it, or after ``max_iter`` Jacobians."""
    lo, hi = bounds
    u = np.clip(np.asarray(u0, dtype=np.float64), lo, hi)
    xs = [x.copy() for x in xs0]
    rs = residuals(u, xs)
    cost = _cost(rs, weights, prior, u)
    lam = 1e-3
    converged = False
    it = 0
    jx, ju = jacobians(u, xs, rs)
    fresh = True
    since = 0
    n = u.size
    while it < max_iter:
        it += 1
        blocks = []
        c = prior**2 * np.eye(n)
        g = -(prior**2) * u
        for i, (r, w) in enumerate(zip(rs, weights, strict=True)):
            jxi = jx[i] * w[:, None, None]
            jui = ju[i] * w[:, None, None]
            ri = r * w[:, None]
            jxt = jxi.transpose(0, 2, 1)
            a = jxt @ jxi
            b = jxt @ jui
            gx = (jxt @ ri[..., None])[..., 0]
            c += np.einsum("wmp,wmq->pq", jui, jui)
            g += np.einsum("wmp,wm->p", jui, ri)
            blocks.append((a, b, gx))
        improved = False
        first = True
        drop = 0.0
        while lam < 1e12:
            s = c + lam * np.diag(np.diag(c))
            rhs = g.copy()
            parts = []
            for a, b, gx in blocks:
                k = a.shape[1]
                tiny = 1e-12 + 1e-12 * np.trace(a, axis1=1, axis2=2)
                ad = a + lam * (a * np.eye(k)[None]) + tiny[:, None, None] * np.eye(k)[None]
                sol = np.linalg.solve(ad, np.concatenate([b, gx[..., None]], axis=2))
                ainv_b, ainv_g = sol[..., :-1], sol[..., -1]
                s -= np.einsum("wkp,wkq->pq", b, ainv_b)
                rhs -= np.einsum("wkp,wk->p", b, ainv_g)
                parts.append((ainv_b, ainv_g))
            try:
                du = np.linalg.solve(s, rhs)
            except np.linalg.LinAlgError:
                du = np.linalg.lstsq(s, rhs, rcond=None)[0]
            u_new = np.clip(u + du, lo, hi)
            du = u_new - u
            xs_new = [x + (ag - ab @ du) for x, (ab, ag) in zip(xs, parts, strict=True)]
            rs_new = residuals(u_new, xs_new)
            new = _cost(rs_new, weights, prior, u_new)
            if np.isfinite(new) and new < cost:
                drop = cost - new
                u, xs, rs, cost = u_new, xs_new, rs_new, new
                lam = max(lam / 4.0, 1e-9)
                improved = True
                break
            if not fresh:
                # A refused step on an old Jacobian: take a new one before damping more.
                break
            first = False
            lam *= 8.0
        small = not improved or drop <= tol * cost
        if small and fresh:
            converged = True
            break
        since += 1
        # A Jacobian changes little from one step to the next near the answer: it is
        # taken again every few steps, after a step that needed more damping, and
        # before the fit is declared converged.
        if small or not improved or not first or since >= REFRESH:
            jx, ju = jacobians(u, xs, rs)
            fresh, since = True, 0
        else:
            fresh = False
    if not fresh:
        jx, ju = jacobians(u, xs, rs)
    return Solution(u, xs, rs, jx, ju, cost, it, converged)


def projected(
    sol: Solution, weights: Sequence[NDArray[np.float64]]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The parameters' Gauss-Newton information with the windows' values eliminated,
    ``S = sum_w Ju~_w^T Ju~_w`` (``Ju~_w``: the parameters' columns with their part along
    the window's own columns removed), and each window's score ``Ju~_w^T r_w``,
    (n_windows_total, p): the pieces of a sandwich (window-robust) covariance."""
    n = sol.u.size
    s = np.zeros((n, n))
    scores = []
    for jx, ju, r, w in zip(sol.jx, sol.ju, sol.residuals, weights, strict=True):
        jxw = jx * w[:, None, None]
        juw = ju * w[:, None, None]
        jxt = jxw.transpose(0, 2, 1)
        a = jxt @ jxw
        k = a.shape[1]
        a = a + (1e-12 + 1e-12 * np.trace(a, axis1=1, axis2=2))[:, None, None] * np.eye(k)[None]
        coef = np.linalg.solve(a, jxt @ juw)
        jp = juw - jxw @ coef
        s += np.einsum("wmp,wmq->pq", jp, jp)
        scores.append(np.einsum("wmp,wm->wp", jp, r * w[:, None]))
    return s, np.concatenate(scores) if scores else np.zeros((0, n))


def fit_windows(
    residuals: Callable[[Arrays], Arrays],
    jacobians: Callable[[Arrays, Arrays], Arrays],
    xs0: Arrays,
    *,
    tol: float = 1e-4,
    max_iter: int = 12,
) -> tuple[Arrays, Arrays]:
    """Every window's own values with the parameters held: Levenberg-Marquardt window by
    window (each window's step kept or refused, and its damping set, by its own
    residual), all windows at once. ``residuals(xs)``, ``jacobians(xs, rs)``: per log,
    (n_windows, m) and d(predicted)/dx (n_windows, m, k). Returns the values and their
    residuals; stops when no window's cost falls by more than ``tol`` of it."""
    xs = [x.copy() for x in xs0]
    rs = residuals(xs)
    lams = [np.full(len(x), 1e-3) for x in xs]
    for _ in range(max_iter):
        jx = jacobians(xs, rs)
        trials = []
        for x, r, j, lam in zip(xs, rs, jx, lams, strict=True):
            jt = j.transpose(0, 2, 1)
            a = jt @ j
            k = a.shape[1]
            tiny = 1e-12 + 1e-12 * np.trace(a, axis1=1, axis2=2)
            eye = np.eye(k)[None]
            ad = a + lam[:, None, None] * (a * eye) + tiny[:, None, None] * eye
            trials.append(x + np.linalg.solve(ad, (jt @ r[..., None]))[..., 0])
        rt = residuals(trials)
        done = True
        for i, (r, t, x) in enumerate(zip(rs, rt, trials, strict=True)):
            c0 = np.sum(r * r, axis=1)
            c1 = np.sum(t * t, axis=1)
            better = np.isfinite(c1) & (c1 < c0)
            xs[i] = np.where(better[:, None], x, xs[i])
            rs[i] = np.where(better[:, None], t, r)
            lams[i] = np.where(better, np.maximum(lams[i] / 4.0, 1e-9), lams[i] * 8.0)
            if np.any(better & (c0 - c1 > tol * c0)):
                done = False
        if done:
            break
    return xs, rs
