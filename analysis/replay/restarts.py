"""How a replay follows the robot's restarts of its filter.

A replay runs the robot's own filter step (:func:`sim_robot.estimator.kf_step`) row by
row of BALANCE_STATE; what it must decide is what the robot's filter started from at
each row. One word of flags per row says it:

- ``A_RESEED``: the logged posterior (estimate and covariance) takes the place of the
  step. At the first row of a segment (see :mod:`protocol.log.segments`), since the rows
  before it are missing; and at any other row where the logged prior (measurement less
  innovation, and the innovation variance less R) does not follow from the previous
  logged posterior: the state was set from outside (a robot lifted up by hand in the
  simulator, a start-up without a hold), counted as an unexplained restart;
- ``A_RESET``: the first row in STARTUP mode after another mode: the filter restarted as
  at boot (:func:`protocol.robot.filter.boot_state`: angle 0, bias 0, covariance KF_P0 I),
  then the step;
- ``A_SETBIAS``: the row where STARTUP ends in a motor mode (the release): after the
  step, the bias is set to the gyro average of the hold, which that row logs;
- none (``A_STEP``): the previous posterior, then the step.

:func:`find_restarts` reads them from a log; :func:`restart`, :func:`steps` and
:func:`after_step` apply them, inside every fold of the filter over a log: the replay
(:mod:`analysis.replay.folding`), its likelihood (:mod:`analysis.replay.likelihood`) and
the robot's whole estimator over raw sensors (:mod:`analysis.estimator`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from analysis._jit import njit
from sim_robot.estimator import DEG2, kf_boot, kf_predict

A_STEP: Final = 0
A_RESEED: Final = 1
A_RESET: Final = 2
A_SETBIAS: Final = 4

# A logged prior further than this from the step of the previous logged posterior means
# the state was set from outside (rad; float32 rounding of the logged values is ~1e-8).
_PRIOR_JUMP_RAD: Final = 1e-6
_PRIOR_JUMP_REL_P: Final = 1e-3


@njit
def restart(
    a: int, k: int, seed: Any, p0: Any, th: float, b: float, p00: float, p01: float, p11: float
) -> tuple[float, float, float, float, float]:
    """The filter state before row ``k``'s step, by its flags ``a``: the logged posterior
    ``seed[:, k]`` (A_RESEED), the boot state with covariance KF_P0 I, ``p0[k]`` in deg^2
    (A_RESET), or the running state (th, b, p00, p01, p11) it is given. SI units, as
    kf_step, but for ``p0``."""
    if a & A_RESEED:
        # float(): a float32 seed (the log's own values) is read as float64.
        return (
            float(seed[0, k]),
            float(seed[1, k]),
            float(seed[2, k]),
            float(seed[3, k]),
            float(seed[4, k]),
        )
    if a & A_RESET:
        return kf_boot(p0[k] * DEG2)
    return th, b, p00, p01, p11


@njit
def steps(a: int) -> bool:
    """Whether a row with flags ``a`` runs the step (a reseeded row takes the log's)."""
    return (a & A_RESEED) == 0


@njit
def restarts_filter(a: int) -> bool:
    """Whether the filter's state before a row with flags ``a`` is not the running one."""
    return (a & (A_RESEED | A_RESET)) != 0


@njit
def after_step(a: int, k: int, seed: Any, b: float) -> float:
    """The bias after row ``k``: the logged one where the start-up hold released
    (A_SETBIAS), else ``b`` (rad/s)."""
    if a & A_SETBIAS:
        return float(seed[1, k])
    return b


@dataclass(frozen=True)
class Restarts:
    """A log's restarts: ``action`` the A_* flags per row, shape (n,); ``unexplained``
    the rows where the state was set from outside; the counts of start-up resets and
    releases the log's priors confirm."""

    action: NDArray[np.int8]
    unexplained: NDArray[np.int64]
    startup_resets: int
    releases: int


def find_restarts(
    starts: NDArray[np.bool_],
    reset: NDArray[np.bool_],
    release: NDArray[np.bool_],
    seed: NDArray[np.floating[Any]],
    u: NDArray[np.floating[Any]],
    z: NDArray[np.floating[Any]],
    innovation: NDArray[np.floating[Any]],
    innovation_var: NDArray[np.floating[Any]],
    dt: float,
    q_angle: NDArray[np.float64],
    q_bias: NDArray[np.float64],
    r: NDArray[np.float64],
    p0: NDArray[np.float64],
) -> Restarts:
    """The flags of every row, shape (n,) each: ``starts`` the first rows of segments,
    ``reset`` the entries into STARTUP, ``release`` its ends in a motor mode; ``seed``
    (5, n) the logged posterior, ``u``, ``z`` the filter's inputs, ``innovation`` and
    ``innovation_var`` the logged ones; the step ``dt`` (s) and the parameters per row in
    the KF_ parameters' units (deg^2/s, deg^2/s^3, deg^2, deg^2). A row whose logged prior
    does not follow is an unexplained restart, reseeded from the log."""
    n = u.shape[0]
    action = np.zeros(n, dtype=np.int8)
    action[starts] = A_RESEED
    action[reset] |= A_RESET
    action[release] |= A_SETBIAS
    # The logged prior of each row against the step of the previous row's posterior
    # (or of the restart state after a reset): one compiled pass, no temporaries.
    jump = np.zeros(n, dtype=np.bool_)
    _prior_jumps(
        seed,
        u,
        z,
        innovation,
        innovation_var,
        dt,
        q_angle,
        q_bias,
        r,
        p0,
        reset,
        jump,
    )
    jump &= ~starts
    unexplained = np.flatnonzero(jump)
    action[unexplained] = A_RESEED
    return Restarts(
        action=action,
        unexplained=unexplained.astype(np.int64),
        startup_resets=int(np.count_nonzero(reset & ~jump)),
        releases=int(np.count_nonzero(release & ~jump)),
    )


@njit
def _prior_jumps(
    seed: Any,
    u: Any,
    z: Any,
    y: Any,
    s_var: Any,
    dt: float,
    qa: Any,
    qb: Any,
    r: Any,
    p0: Any,
    reset: Any,
    out: Any,
) -> None:
    # The parameters per row in KF_ units (no SI copies of them); the log's columns as
    # they are stored (float32 or float64), read as float64.
    for k in range(1, u.shape[0]):
        a = A_RESET if reset[k] else A_STEP
        th, b, p00, p01, p11 = restart(
            a,
            k,
            seed,
            p0,
            float(seed[0, k - 1]),
            float(seed[1, k - 1]),
            float(seed[2, k - 1]),
            float(seed[3, k - 1]),
            float(seed[4, k - 1]),
        )
        prior_th, _, prior_p00, _, _ = kf_predict(
            th, b, p00, p01, p11, float(u[k]), dt, qa[k] * DEG2, qb[k] * DEG2
        )
        logged_p00 = float(s_var[k]) - r[k] * DEG2
        d_th = abs(prior_th - (float(z[k]) - float(y[k])))
        d_p = abs(prior_p00 - logged_p00)
        # NaN compares false: a row without a logged prior is not a jump.
        out[k] = d_th > _PRIOR_JUMP_RAD or d_p > _PRIOR_JUMP_REL_P * abs(logged_p00) + 1e-15
