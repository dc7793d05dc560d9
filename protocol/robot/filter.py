"""The robot's tilt filter as the contract states it: its parameters, defaults and boot state.

The filter (the paper's discrete Kalman filter, eqs. (1)-(5); the robot's step is
:func:`sim_robot.estimator.kf_step`) is tuned by the KF_ parameters in the paper's units
(degrees): KF_Q_ANGLE deg^2/s, KF_Q_BIAS deg^2/s^3, KF_R deg^2, KF_P0 deg^2. It runs,
and BALANCE_STATE reports its estimate and covariance, in SI: rad, rad/s, rad^2,
rad^2/s, rad^2/s^2 (scaled by :data:`DEG2`, which leaves the gains unchanged).

It starts at boot, and again each time the robot enters STARTUP, from
:func:`boot_state`: angle 0, bias 0, covariance KF_P0 times the identity. An analysis
that replays a log restarts it there too.
"""

from __future__ import annotations

import math
from typing import Final

from protocol.robot.params import CONTRACT_SPECS

DEG2: Final = (math.pi / 180.0) ** 2
"""deg^2 -> rad^2."""

#: The parameters the filter's estimate depends on (KF_ units).
FILTER_PARAMS: Final = ("KF_Q_ANGLE", "KF_Q_BIAS", "KF_R", "KF_P0")

#: Their declared defaults (the paper's Q = diag(0.001, 0.004), R = 0.15, P0 = I), KF_ units.
FILTER_DEFAULTS: Final[dict[str, float]] = {
    s.name: s.default for s in CONTRACT_SPECS if s.name in FILTER_PARAMS
}
Q_ANGLE: Final = FILTER_DEFAULTS["KF_Q_ANGLE"]
"""KF_Q_ANGLE's default, deg^2/s."""
Q_BIAS: Final = FILTER_DEFAULTS["KF_Q_BIAS"]
"""KF_Q_BIAS's default, deg^2/s^3."""
R: Final = FILTER_DEFAULTS["KF_R"]
"""KF_R's default, deg^2."""
P0: Final = FILTER_DEFAULTS["KF_P0"]
"""KF_P0's default, deg^2."""


def boot_state(p0_si: float) -> tuple[float, float, float, float, float]:
    """The filter's state at boot and at each restart, from KF_P0 in SI (``KF_P0 * DEG2``):
    (angle rad, bias rad/s, P00 rad^2, P01 rad^2/s, P11 rad^2/s^2) = (0, 0, p0, 0, p0).

    Plain Python, so compiled code can compile it too (``njit(boot_state)``)."""
    return 0.0, 0.0, p0_si, 0.0, p0_si
