"""What identification reads from a log: the plant's inputs and its sensors, tick by tick.

One :class:`IdentData` per log: the rows where BALANCE_STATE and BALANCE_SENSORS share
a robot time (both are written every control tick by the on-board log), with

- the wheel torques applied over each period (BALANCE_STATE ``torque_left`` and
  ``torque_right``: the torques after the motors' limits, the plant's input);
- the sensors at the start of the period (BALANCE_SENSORS: the accelerometer's forward
  and up axes, the gyro's pitch rate, the encoders);
- the robot's estimate there (pitch, gyro bias, velocity: starting points of the fit);
- which rows the plant moved freely under the motors (motors on, not loose).

A log without those channels at the loop rate is refused with what is missing and how to
get it (:class:`~analysis.errors.MissingDataError`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from analysis.errors import MissingDataError
from analysis.load import Log, load_log
from protocol.log.reader import Progress
from protocol.log.segments import match_rows
from protocol.messages import BalanceMode, StateFlags

MESSAGES: Final = ("BALANCE_STATE", "BALANCE_SENSORS", "BALANCE_TRUTH")
#: What a log needs, and how to get it, said when it lacks it.
HOW_TO_GET: Final = (
    "identification needs BALANCE_STATE (torques) and BALANCE_SENSORS (accelerometer,"
    " gyro, encoders) at the loop rate: use the robot's on-board log (`log download`,"
    " `sim serve --log`, `sim scenario --out`) or a recording over a link that carries"
    " BALANCE_SENSORS at the loop rate"
)


@dataclass(frozen=True)
class IdentData:
    """One log's rows for identification; every array has shape (n,), SI units."""

    path: str
    source: str
    """Who wrote the log (``sim_robot``: the simulator, whose SIM_ parameters are the truth)."""
    params: dict[str, float]
    """The parameters in force at the start of the log (MAVLink names)."""
    dt_s: float
    time_s: NDArray[np.float64]
    tq_l_nm: NDArray[np.float64]
    tq_r_nm: NDArray[np.float64]
    demand_l_nm: NDArray[np.float64]
    demand_r_nm: NDArray[np.float64]
    """The controller's demand before the motors' limits (NaN: not in the log)."""
    acc_x_m_s2: NDArray[np.float64]
    acc_z_m_s2: NDArray[np.float64]
    gyro_rad_s: NDArray[np.float64]
    wheel_rad: NDArray[np.float64]
    """Mean wheel angle relative to the body, from the encoders (mid-count)."""
    pitch_rad: NDArray[np.float64]
    bias_rad_s: NDArray[np.float64]
    velocity_m_s: NDArray[np.float64]
    free: NDArray[np.bool_]
    """The plant moved under the motors over the period that starts at this row."""
    contiguous: NDArray[np.bool_]
    """This row follows the previous one by exactly one tick."""
    fell_s: float | None
    """When the robot fell (the first FALLEN row, robot time s), if it did: the rows from
    then until it balances again are not the plant under the motors."""
    truth: dict[str, NDArray[np.float64]] | None
    """BALANCE_TRUTH's theta, theta_dot, x, x_dot at these rows (a simulator's log)."""

    def __len__(self) -> int:
        return int(self.time_s.shape[0])


def _optional(table: Mapping[str, Any], name: str, at: NDArray[np.int64]) -> NDArray[np.float64]:
    """A column the log may lack (a MAVLink 2 extension field), NaN where it does."""
    if name not in table:
        return np.full(at.shape[0], np.nan)
    return np.asarray(table[name], dtype=np.float64)[at]


def read_ident_data(path: str | Path, *, progress: Progress | None = None) -> IdentData:
    """The identification rows of the log at ``path`` (see the module docstring)."""
    log = load_log(path, MESSAGES, progress=progress)
    return ident_data(log)


def ident_data(log: Log) -> IdentData:
    """The identification rows of a loaded log."""
    missing = [m for m in ("BALANCE_STATE", "BALANCE_SENSORS") if not len(log.tables.get(m, ()))]
    if missing:
        raise MissingDataError(f"{log.path}: no {' and no '.join(missing)}; {HOW_TO_GET}")
    state = log.table("BALANCE_STATE").columns
    sens = log.table("BALANCE_SENSORS").columns
    t_state = np.asarray(state["time_usec"], dtype=np.int64)
    idx = match_rows(t_state, sens["time_usec"])
    rows = np.flatnonzero(idx >= 0)
    params = dict(log.params)
    rate = float(params.get("LOOP_RATE", 200.0))
    dt = 1.0 / rate
    if rows.size < 0.5 * t_state.size or rows.size < 4 * rate:
        raise MissingDataError(
            f"{log.path}: BALANCE_SENSORS matches {rows.size} of {t_state.size} BALANCE_STATE"
            f" rows; {HOW_TO_GET}"
        )
    t_us = t_state[rows]
    step = np.diff(t_us)
    tick_us = round(1e6 / rate)
    if np.median(step) > 1.5 * tick_us:
        raise MissingDataError(
            f"{log.path}: BALANCE_SENSORS comes every {np.median(step) / 1e3:.1f} ms, not every"
            f" tick of {tick_us / 1e3:g} ms; {HOW_TO_GET}"
        )
    contiguous = np.concatenate([[False], np.abs(step - tick_us) <= 1])
    s_rows = idx[rows]

    def col(table: Mapping[str, Any], name: str, at: NDArray[np.int64]) -> NDArray[np.float64]:
        return np.asarray(table[name], dtype=np.float64)[at]

    cpr = float(params.get("SIM_ENC_CPR", 40000.0))
    enc = 0.5 * (col(sens, "enc_left", s_rows) + col(sens, "enc_right", s_rows)) + 0.5
    flags = np.asarray(state["flags"], dtype=np.int64)[rows]
    motors = (flags & int(StateFlags.MOTORS_ON)) != 0
    tilt_max = math.radians(float(params.get("FS_TILT", 45.0)))
    pitch = col(state, "pitch", rows)
    free = motors & (np.abs(pitch) < tilt_max)
    mode = np.asarray(state["mode"], dtype=np.int64)[rows]
    down = np.flatnonzero(mode == int(BalanceMode.FALLEN))
    fell_s = float(t_us[down[0]] * 1e-6) if down.size else None
    truth = None
    tt = log.tables.get("BALANCE_TRUTH")
    if tt is not None and len(tt):
        ti = match_rows(t_us, tt.columns["time_usec"])
        if np.all(ti >= 0):
            truth = {k: col(tt.columns, k, ti) for k in ("theta", "theta_dot", "x", "x_dot")}
    return IdentData(
        path=str(log.path),
        source=log.source,
        params=params,
        dt_s=dt,
        time_s=np.asarray(t_us * 1e-6, dtype=np.float64),
        tq_l_nm=col(state, "torque_left", rows),
        tq_r_nm=col(state, "torque_right", rows),
        demand_l_nm=_optional(state, "torque_demand_left", rows),
        demand_r_nm=_optional(state, "torque_demand_right", rows),
        acc_x_m_s2=col(sens, "accel_x", s_rows),
        acc_z_m_s2=col(sens, "accel_z", s_rows),
        gyro_rad_s=col(sens, "gyro_pitch", s_rows),
        wheel_rad=enc * (2.0 * math.pi / cpr),
        pitch_rad=pitch,
        bias_rad_s=col(state, "gyro_bias", rows),
        velocity_m_s=col(state, "velocity", rows),
        free=free,
        contiguous=contiguous,
        fell_s=fell_s,
        truth=truth,
    )
