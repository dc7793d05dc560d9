"""The robot's whole estimator over logged raw sensors: re-filtering with KF_COMP changed.

With KF_COMP the measurement itself changes: the robot removes its own acceleration
(encoders, the gyro's lever arm) from the accelerometer before taking the angle, using
its running estimate. So a re-filtering with KF_COMP switched runs the robot's own
:func:`sim_robot.estimator.estimate` over BALANCE_SENSORS (which the on-board log holds
at the loop rate), with the replay's restarts (:mod:`analysis.replay.restarts`). At a
segment start the estimator's memory of past samples starts afresh, as at boot.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from analysis._jit import njit
from analysis.errors import MissingDataError
from analysis.load import Log
from analysis.replay import OUT_KEYS, FilterLog
from analysis.replay.restarts import after_step, restart, steps
from sim_robot.estimator import DEG2, estimate


@njit
def _run(
    st: Any,
    prm: Any,
    sens: Any,
    action: Any,
    seed: Any,
    qa: Any,
    qb: Any,
    r: Any,
    p0: Any,
    out: Any,
) -> None:
    s = st[0]
    p = prm[0]
    for k in range(sens.shape[1]):
        a = action[k]
        p.q_angle = qa[k]
        p.q_bias = qb[k]
        p.r_meas = r[k]
        th, b, q00, q01, q11 = restart(a, k, seed, p0, s.kf_th, s.kf_b, s.p00, s.p01, s.p11)
        s.kf_th, s.kf_b, s.p00, s.p01, s.p11 = th, b, q00, q01, q11
        if not steps(a):
            # A segment starts afresh: the estimator's memory of past samples too.
            s.n_prev = 0.0
        s.acc_x = sens[0, k]
        s.acc_z = sens[1, k]
        s.gyr_p = sens[2, k]
        s.gyr_y = sens[3, k]
        s.enc_l = np.int64(sens[4, k])
        s.enc_r = np.int64(sens[5, k])
        estimate(s, p)
        if not steps(a):
            # The step from the posterior before this row cannot be run: keep the logged
            # posterior for this row, the estimator having seen its sensors.
            s.kf_th, s.kf_b, s.p00, s.p01, s.p11 = th, b, q00, q01, q11
            s.innov = np.nan
            s.innov_s = np.nan
        s.kf_b = after_step(a, k, seed, s.kf_b)
        s.enc_l_prev = s.enc_l
        s.enc_r_prev = s.enc_r
        out[0, k] = s.kf_th
        out[1, k] = s.kf_b
        out[2, k] = s.p00
        out[3, k] = s.p01
        out[4, k] = s.p11
        out[5, k] = s.innov
        out[6, k] = s.innov_s
        out[7, k] = s.z_acc


def sensors_at(log: Log, time_us: NDArray[np.int64]) -> NDArray[np.float64]:
    """BALANCE_SENSORS at each BALANCE_STATE time, shape (6, n): accel x, z (m/s^2), gyro
    pitch, yaw (rad/s), encoders left, right (counts). MissingDataError where a row has
    no sensor sample."""
    table = log.tables.get("BALANCE_SENSORS")
    if table is None or len(table) == 0:
        raise MissingDataError(
            f"{log.path}: re-filtering with KF_COMP changed needs the raw sensors"
            " (BALANCE_SENSORS at the loop rate, as the on-board log has them; a recording"
            " needs TEL_SENS_HZ set)"
        )
    from protocol.log.segments import match_rows

    rows = match_rows(time_us, table.columns["time_usec"])
    found = rows >= 0
    if not found.all():
        missing = int(np.count_nonzero(~found))
        raise MissingDataError(
            f"{log.path}: {missing} of {found.size} BALANCE_STATE rows have no BALANCE_SENSORS"
            " sample: KF_COMP cannot be changed without the raw sensors at every tick"
        )
    c = table.columns
    names = ("accel_x", "accel_z", "gyro_pitch", "gyro_yaw", "enc_left", "enc_right")
    return np.vstack([np.asarray(c[n], dtype=np.float64)[rows] for n in names])


def refilter_from_sensors(
    log: Log,
    fl: FilterLog,
    *,
    kf_comp: int,
    q_angle: float | None = None,
    q_bias: float | None = None,
    r: float | None = None,
) -> dict[str, NDArray[np.float64]]:
    """Run the robot's estimator over the log's raw sensors with KF_COMP ``kf_comp`` and
    the given noises (KF_ units; None: the logged ones). Returns OUT_KEYS and ``z`` (the
    measurement it formed), shape (n,) each, SI."""
    from protocol.params import from_values
    from sim_robot.layout import new_state, pack_params
    from sim_robot.params import PARAM_SPECS, RobotParams

    known = {s.name for s in PARAM_SPECS}
    values = {k: v for k, v in log.params.items() if k in known}
    values["KF_COMP"] = float(kf_comp)
    params = from_values(RobotParams, values)
    sens = np.ascontiguousarray(sensors_at(log, fl.time_us))
    n = len(fl)

    def series(v: float | None, logged: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.ascontiguousarray((logged if v is None else np.full(n, float(v))) * DEG2)

    st = new_state(params, 0.0, 0.0)
    prm = pack_params(params)
    out = np.empty((len(OUT_KEYS) + 1, n))
    _run(
        st,
        prm,
        sens,
        fl.action,
        fl.seed,
        series(q_angle, fl.q_angle),
        series(q_bias, fl.q_bias),
        series(r, fl.r),
        fl.p0,
        out,
    )
    res = {k: out[i] for i, k in enumerate(OUT_KEYS)}
    res["z"] = out[len(OUT_KEYS)]
    return res
