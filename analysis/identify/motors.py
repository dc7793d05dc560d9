"""The motors' constants from where the controller's demand was clipped.

BALANCE_STATE logs both the torque the controller asked for (``torque_demand_*``) and
the torque the motors gave (``torque_*``). Where they differ the motors were at a limit:
the driver's current limit (``MOT_IMAX``) or the supply against the back-EMF, which
grows with the wheel's speed relative to the body (design notes section 3). The
simulator's own motor model (:func:`sim_robot.motors.wheel_torque`) predicts the torque
given at each tick from the demand and the wheel's speed over the period (from the
encoders); the constants are fitted to the logged torques by least squares. A log whose
demand never reached a limit shows nothing of them: the fit is not attempted.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from analysis._jit import njit
from analysis.identify.data import IdentData
from protocol.params import from_values, to_values
from sim_robot.layout import pack_params
from sim_robot.motors import wheel_torque
from sim_robot.params import PARAM_SPECS, RobotParams

#: The motors' constants a fit may adjust.
MOTOR: Final = ("MOT_KT", "MOT_RA", "MOT_IMAX")
#: A demand this far (N m) from the torque given was clipped.
CLIPPED_NM: Final = 1e-3
#: Fewest clipped ticks worth a fit.
MIN_CLIPPED: Final = 20
_SPECS: Final = {s.name: s for s in PARAM_SPECS}


@njit
def _given(prm: Any, demand: Any, w0: Any, w1: Any, linear: bool, out: Any) -> None:
    # The torque the plant applies over a period is the mean over its physics steps of
    # the torque at the wheel's speed at each step's start: the speed held at the
    # period's mean (``linear`` False) or varying linearly from w0 to w1 over it.
    p = prm[0]
    n = int(p.n_sub)
    for k in range(demand.shape[0]):
        if not linear:
            out[k] = wheel_torque(p, demand[k], 0.5 * (w0[k] + w1[k]), 1.0)
            continue
        total = 0.0
        for j in range(n):
            total += wheel_torque(p, demand[k], w0[k] + (w1[k] - w0[k]) * (j / n), 1.0)
        out[k] = total / n


@dataclass(frozen=True)
class MotorFit:
    """The motors' constants fitted, in log space, with their covariance."""

    names: tuple[str, ...]
    values: dict[str, float]
    cov_u: NDArray[np.float64]
    info_u: NDArray[np.float64]
    clipped: int
    """Ticks (of each wheel) where the demand was clipped."""
    rms_nm: float


def clipped_rows(data: Sequence[IdentData]) -> int:
    """Ticks of the logs where a wheel's demand was clipped (0 without the demand)."""
    n = 0
    for d in data:
        both = np.abs(d.demand_l_nm - d.tq_l_nm) > CLIPPED_NM
        n += int(np.count_nonzero(both[d.free] & np.isfinite(d.demand_l_nm[d.free])))
    return n


def has_demand(data: Sequence[IdentData]) -> bool:
    return all(bool(np.isfinite(d.demand_l_nm).any()) for d in data)


def fit_motors(
    data: Sequence[IdentData], names: Sequence[str], base: Mapping[str, float]
) -> MotorFit | None:
    """The constants ``names`` (of :data:`MOTOR`) fitted to the logs' clipped torques,
    the others as ``base`` (MAVLink names) has them; None when too few ticks were
    clipped to see them."""
    from scipy.optimize import least_squares

    n_clipped = clipped_rows(data)
    if n_clipped < MIN_CLIPPED or not names:
        return None
    values = {k: v for k, v in base.items() if k in _SPECS}
    for n in names:  # from the declared motor, not the log's (a simulator's is the answer)
        values[n] = _SPECS[n].default
    values["MOT_MODEL"] = 1.0
    values["SIM_MOT_DB"] = 0.0
    start = from_values(RobotParams, values)
    v0 = {n: float(to_values(start)[n]) for n in names}
    rows = []
    for d in data:
        # The wheel's speed at each period's ends, from the encoders' mean speeds over
        # the periods either side (rows k - 1 .. k + 2 contiguous); the period's own
        # mean is their midpoint only where the speed is linear in time.
        rows_n = len(d)
        ok = d.free & np.isfinite(d.demand_l_nm)
        ok[:1] = False
        ok[-2:] = False
        inner = np.arange(1, rows_n - 2)
        ok[1:-2] &= d.contiguous[inner] & d.contiguous[inner + 1] & d.contiguous[inner + 2]
        k = np.flatnonzero(ok)
        wm = np.diff(d.wheel_rad) / d.dt_s
        w0 = 0.5 * (wm[k - 1] + wm[k])
        w1 = 0.5 * (wm[k] + wm[k + 1])
        mean = wm[k]
        rows.append((d.demand_l_nm[k], d.demand_r_nm[k], d.tq_l_nm[k], d.tq_r_nm[k], w0, w1, mean))
    demand = np.concatenate([np.concatenate([r[0], r[1]]) for r in rows])
    given = np.concatenate([np.concatenate([r[2], r[3]]) for r in rows])
    w_start = np.concatenate([np.concatenate([r[4], r[4]]) for r in rows])
    w_end = np.concatenate([np.concatenate([r[5], r[5]]) for r in rows])
    w_mean = np.concatenate([np.concatenate([r[6], r[6]]) for r in rows])
    out = np.empty_like(demand)
    lo = np.array([math.log(_SPECS[n].minimum / v0[n]) for n in names])
    hi = np.array([math.log(_SPECS[n].maximum / v0[n]) for n in names])

    def fitted(linear: bool) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
        a, b = (w_start, w_end) if linear else (w_mean, w_mean)

        def residual(u: NDArray[np.float64]) -> NDArray[np.float64]:
            changes = {n: v0[n] * math.exp(float(x)) for n, x in zip(names, u, strict=True)}
            prm = pack_params(from_values(RobotParams, changes, base=start))
            _given(prm, demand, a, b, linear, out)
            return np.asarray(given - out, dtype=np.float64)

        res = least_squares(residual, np.zeros(len(names)), bounds=(lo, hi), x_scale=0.1)
        r = res.fun
        s2 = float(r @ r) / max(1, 2 * n_clipped - len(names))
        jac = np.asarray(res.jac)
        return np.asarray(res.x), jac.T @ jac / max(s2, 1e-18), float(math.sqrt(np.mean(r**2)))

    # The speed within each period is seen only through the encoders' mean over it:
    # the constants are fitted with it held at that mean and with it linear between the
    # periods' ends; the answer is their midpoint, and the two bracket it (a uniform
    # spread over the bracket, variance (difference / 2)^2 / 3, is added to the
    # statistical one along their difference).
    x_held, info_held, _ = fitted(False)
    x_lin, info_lin, rms = fitted(True)
    x = 0.5 * (x_held + x_lin)
    half = 0.5 * (x_lin - x_held)
    info = 0.5 * (info_held + info_lin)
    try:
        cov = np.linalg.inv(info) + np.outer(half, half) / 3.0
        info = np.linalg.inv(cov)
    except np.linalg.LinAlgError:
        cov = np.full_like(info, math.inf)
    return MotorFit(
        names=tuple(names),
        values={n: v0[n] * math.exp(float(u)) for n, u in zip(names, x, strict=True)},
        cov_u=np.asarray(cov),
        info_u=info,
        clipped=n_clipped,
        rms_nm=rms,
    )
