"""A logged session replayed through a simulated plant: the robot's own tick, the
log's commands and references.

The replay is the whole simulated robot (:func:`sim_robot.tick.tick`: sensors, filter,
modes, controller, plant) given what a real log holds of the session's inputs:

- its commands, from the logged mode: the balance command where the log enters the
  start-up hold, the SYSID chirp where it enters SYSID (with the logged SID_ settings,
  so the robot injects the logged chirp itself), a stop where it leaves the motor modes
  for IDLE;
- its references, tick by tick: in the modes that follow a position reference (a
  mission's and a return's too) the logged position reference (moving at its own speed,
  or jumping where the log jumps), in PITCH the logged pitch reference, and always the
  logged yaw reference.

A push the simulator logs only in its truth is no input a real log holds, so it is not
replayed. A log from boot is replayed from boot: the robot held at the tilt its filter had
converged to at the end of the start-up hold, with the gyro bias it calibrated then. A log
that starts mid-session (a recording joined late, a download of part of a session) or
has gaps is replayed from its first row, after its last gap, where the robot balances
under a position or pitch reference: the robot starts there free, in BALANCE, its plant
and its filter at the logged estimate (pitch, rate, position, speed, yaw, gyro bias and
the filter's covariance), and the replay covers the log from that row on
(:attr:`Inputs.first_row`).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from analysis._jit import njit
from analysis.errors import MissingDataError
from protocol.log.table import Telemetry
from protocol.messages import BalanceMode, StateFlags
from protocol.robot.modes import MOTOR_MODE_VALUES
from sim_robot import modes
from sim_robot.layout import (
    M_BALANCE,
    M_DRIVE,
    M_GOTO,
    M_MANUAL,
    M_PITCH,
    REF_VELOCITY,
    TEL_DTYPE,
    YAW_HOLD,
    new_state,
    pack_params,
    split_telemetry,
)
from sim_robot.params import RobotParams
from sim_robot.sensors import N_NOISE
from sim_robot.tick import tick

#: What a tick's reference is: none (the robot's own machine), a position, a pitch.
REF_NONE: Final = 0
REF_POS: Final = 1
REF_PITCH: Final = 2
#: The logged modes whose references are replayed as a position (and yaw) reference: the
#: motor modes but PITCH (a pitch reference) and SYSID (the robot runs the chirp itself).
#: A mission's path comes back as the references its follower gave, tick by tick.
_POSITION_MODES: Final = tuple(
    v for v in MOTOR_MODE_VALUES if v not in (int(BalanceMode.PITCH), int(BalanceMode.SYSID))
)


@dataclass(frozen=True)
class Inputs:
    """A session's inputs, one row per control tick from boot (arrays of shape (n,))."""

    kind: NDArray[np.int64]
    x_ref_m: NDArray[np.float64]
    v_ref_m_s: NDArray[np.float64]
    pitch_ref_rad: NDArray[np.float64]
    yaw_ref_rad: NDArray[np.float64]
    balance_at: tuple[int, ...]
    """Ticks at which the balance command is given (the log enters the start-up hold)."""
    stop_at: tuple[int, ...]
    """Ticks at which the motors are stopped (the log leaves the motor modes for IDLE)."""
    sysid_at: tuple[int, ...]
    """Ticks at which the SYSID chirp starts (the log enters SYSID)."""
    theta0_rad: float
    gyro_bias_rad_s: float | None
    """The bias the robot calibrated in its first start-up hold (None: no hold logged)."""
    first_row: int = 0
    """The log's row the replay starts at (0: boot); every array above starts there."""
    start: Start | None = None
    """The logged state the replay starts from, mid-session (None: from boot)."""


@dataclass(frozen=True)
class Start:
    """The robot's estimate at the row a mid-session replay starts from (SI units)."""

    tick: int
    pitch_rad: float
    pitch_rate_rad_s: float
    x_m: float
    velocity_m_s: float
    yaw_rad: float
    gyro_bias_rad_s: float
    cov: tuple[float, float, float]
    """The filter's covariance: angle, angle-bias, bias."""


def session_inputs(telemetry: Telemetry, params: RobotParams) -> Inputs:
    """The inputs of a logged session (BALANCE_STATE at every tick from boot)."""
    state = telemetry.get("BALANCE_STATE")
    if not state or len(state["time_usec"]) == 0:
        raise MissingDataError("no BALANCE_STATE in the log: nothing to replay")
    t = np.asarray(state["time_usec"], dtype=np.int64)
    tick_us = 1e6 / params.loop_rate_hz
    ticks = np.rint(t / tick_us).astype(np.int64)
    first, start = 0, None
    if ticks[0] > 1 or np.any(np.diff(ticks) != 1):
        first, start = _mid_session_start(state, ticks)
        state = {k: np.asarray(v)[first:] for k, v in state.items()}
    mode = np.asarray(state["mode"], dtype=np.int64)
    x_ref = np.asarray(state["x_ref"], dtype=np.float64)
    dt = 1.0 / params.loop_rate_hz
    v = np.diff(x_ref, prepend=x_ref[0]) / dt
    if start is not None and v.size > 1:
        v[0] = v[1]  # joined mid-move: the reference was already moving
    # A shaped reference changes its speed by at most DRV_ACCEL a second; a larger change
    # is a jump (a step command), replayed as one.
    dv = np.abs(np.diff(v, prepend=v[0] if start is not None else 0.0))
    jump = dv > 2.0 * params.drv_accel_m_s2 * dt + 1e-6
    v = np.where(jump, 0.0, v)
    kind = np.full(mode.shape, REF_NONE, dtype=np.int64)
    kind[np.isin(mode, _POSITION_MODES)] = REF_POS
    kind[mode == int(BalanceMode.PITCH)] = REF_PITCH
    startup = mode == int(BalanceMode.STARTUP)
    enter = startup & ~np.concatenate([[False], startup[:-1]])
    idle = mode == int(BalanceMode.IDLE)
    sysid = mode == int(BalanceMode.SYSID)
    motor = np.isin(mode, MOTOR_MODE_VALUES)
    stop = idle & np.concatenate([[False], motor[:-1]])
    chirp = sysid & ~np.concatenate([[False], sysid[:-1]])
    pitch = np.asarray(state["pitch"], dtype=np.float64)
    released = np.flatnonzero(startup[:-1] & ~startup[1:])
    theta0 = float(pitch[released[0]]) if released.size else float(pitch[0])
    bias = None
    if released.size and "gyro_bias" in state:
        bias = float(np.asarray(state["gyro_bias"], dtype=np.float64)[released[0] + 1])
    if start is not None:
        theta0, bias = start.pitch_rad, start.gyro_bias_rad_s
    return Inputs(
        kind=kind,
        x_ref_m=x_ref,
        v_ref_m_s=v,
        pitch_ref_rad=np.asarray(state["pitch_ref"], dtype=np.float64),
        yaw_ref_rad=np.asarray(state["yaw_ref"], dtype=np.float64),
        balance_at=tuple(int(k) for k in np.flatnonzero(enter)),
        stop_at=tuple(int(k) for k in np.flatnonzero(stop)),
        sysid_at=tuple(int(k) for k in np.flatnonzero(chirp)),
        theta0_rad=theta0 if math.isfinite(theta0) else 0.0,
        gyro_bias_rad_s=bias if bias is not None and math.isfinite(bias) else None,
        first_row=first,
        start=start,
    )


#: The logged modes a mid-session replay may start in: the robot balancing under a
#: position or a pitch reference (a start-up hold, a chirp, a fall are not states a
#: replay can join).
_JOINABLE: Final = (*_POSITION_MODES, int(BalanceMode.PITCH))


def _mid_session_start(state: Mapping[str, Any], ticks: NDArray[np.int64]) -> tuple[int, Start]:
    """The row a replay of a log that is not every tick from boot starts at (the first,
    after the log's last gap, where the robot balances under a reference), and the
    logged estimate there; MissingDataError when there is none."""
    gaps = np.flatnonzero(np.diff(ticks) != 1)
    after = int(gaps[-1]) + 1 if gaps.size else 0
    mode = np.asarray(state["mode"], dtype=np.int64)
    flags = np.asarray(state["flags"], dtype=np.int64)
    usable = np.isin(mode, _JOINABLE) & ((flags & int(StateFlags.MOTORS_ON)) != 0)
    usable[:after] = False
    # Not its last rows: a replay of a few ticks shows nothing.
    rows = np.flatnonzero(usable)
    if rows.size == 0 or len(mode) - int(rows[0]) < 2:
        raise MissingDataError(
            f"the log starts at tick {int(ticks[0])} with {gaps.size} gaps and the robot"
            " never balances under a reference after its last gap: nothing a replay can"
            " start from (record the session with the robot balancing, or its on-board log)"
        )
    k = int(rows[0])

    def at(name: str, default: float = 0.0) -> float:
        if name not in state:
            return default
        v = float(np.asarray(state[name], dtype=np.float64)[k])
        return v if math.isfinite(v) else default

    return k, Start(
        tick=int(ticks[k]),
        pitch_rad=at("pitch"),
        pitch_rate_rad_s=at("pitch_rate"),
        x_m=at("x"),
        velocity_m_s=at("velocity"),
        yaw_rad=at("yaw"),
        gyro_bias_rad_s=at("gyro_bias"),
        cov=(at("cov_angle", 1e-6), at("cov_angle_bias"), at("cov_bias", 1e-6)),
    )


def _joined_state(params: RobotParams, start: Start, inputs: Inputs) -> NDArray[np.void]:
    """A robot state that joins a session at ``start``: free, its plant and its filter at
    the logged estimate, engaged in BALANCE where it stands, its position loop's smoothed
    reference on the logged one (a loop that starts from rest mid-move would jerk)."""
    # The estimate is the pitch the IMU's mounting shows, corrected by the model's idea
    # of it (MDL_IMU_PITCH); the body's own pitch differs by what the model misses.
    lean = math.radians(params.mdl_imu_pitch_deg - params.sim_imu_pitch_deg)
    st = new_state(params, start.pitch_rad + lean, start.x_m, held=False)
    s = st[0]
    s["thd"] = start.pitch_rate_rad_s
    s["xd"] = start.velocity_m_s
    s["yaw"] = start.yaw_rad
    s["gbias"] = start.gyro_bias_rad_s
    s["kf_th"] = start.pitch_rad
    s["kf_b"] = start.gyro_bias_rad_s
    s["p00"], s["p01"], s["p11"] = start.cov
    s["rate_h"] = start.pitch_rate_rad_s
    s["x_h"] = start.x_m
    s["v_h"] = start.velocity_m_s
    s["pt_v_h"] = start.velocity_m_s
    s["yaw_h"] = start.yaw_rad
    s["tick"] = start.tick
    # The estimator's memory of the tick before (encoders, gyro, speed), so that its first
    # differences are the robot's motion, not a jump from rest.
    dt = 1.0 / params.loop_rate_hz
    phi = (start.x_m - start.velocity_m_s * dt) / params.sim_r_m - (
        start.pitch_rad + lean - start.pitch_rate_rad_s * dt
    )
    count = math.floor(phi * params.sim_enc_cpr / (2.0 * math.pi))
    s["enc_l"] = s["enc_r"] = s["enc_l_prev"] = s["enc_r_prev"] = count
    s["u_prev"] = s["u_prev2"] = start.pitch_rate_rad_s + start.gyro_bias_rad_s
    s["v_prev"] = start.velocity_m_s
    s["n_prev"] = 1.0
    modes.cmd_balance(s, params)  # free: engages at once, at the estimate
    x0 = float(inputs.x_ref_m[0] - inputs.v_ref_m_s[0] / params.loop_rate_hz)
    v0 = float(inputs.v_ref_m_s[0])
    s["x_ref"] = s["rf_src_x"] = x0
    s["v_ref"] = s["rf_v"] = s["rf_src_v"] = v0
    # The speed-aware loop's smoothed reference lags a steady one by its time constant.
    s["rf_x"] = x0 - v0 * float(pack_params(params)[0]["pos_ref_tc"])
    s["th_ref"] = float(inputs.pitch_ref_rad[0])
    return st


@njit
def _inject(
    s: Any, p: Any, kind: int, x_ref: float, v_ref: float, pitch: float, yaw: float
) -> None:
    m = s.mode
    # Equalities, not `in` a tuple: the compiled form numba reads plainly.
    if not (m == M_BALANCE or m == M_DRIVE or m == M_GOTO or m == M_MANUAL or m == M_PITCH):  # noqa: SIM109
        return
    if kind == REF_POS:
        # The shaper adds v_ref dt this tick: start it that far back.
        s.mode = M_BALANCE
        s.ref_kind = REF_VELOCITY
        s.ref_v_tgt = v_ref
        s.v_ref = v_ref
        s.x_ref = x_ref - v_ref * p.dt
    elif kind == REF_PITCH:
        s.mode = M_PITCH
        s.pitch_cmd = pitch
    s.yaw_kind = YAW_HOLD
    s.yaw_ref = yaw


@njit
def _replay_ticks(
    st: Any, prm: Any, noise: Any, ev: Any, tel: Any, k0: int, k1: int,
    kind: Any, x_ref: Any, v_ref: Any, pitch: Any, yaw: Any,
) -> None:  # fmt: skip
    s = st[0]
    p = prm[0]
    zero = np.zeros(N_NOISE)
    use_noise = noise.shape[0] >= k1
    for k in range(k0, k1):
        _inject(s, p, kind[k], x_ref[k], v_ref[k], pitch[k], yaw[k])
        if use_noise:
            tick(s, p, noise[k], ev, tel, k)
        else:
            tick(s, p, zero, ev, tel, k)
        tel[k].s_torque_left = s.tq_l
        tel[k].s_torque_right = s.tq_r


def replay(inputs: Inputs, params: RobotParams, seed: int = 0) -> Telemetry:
    """The session of ``inputs`` run by the robot of ``params`` (seeded sensor noise);
    its telemetry, one row per logged tick from :attr:`Inputs.first_row`."""
    if inputs.gyro_bias_rad_s is not None:
        params = replace(params, sim_gyr_bias0=inputs.gyro_bias_rad_s)
    n = int(inputs.kind.shape[0])
    if inputs.start is not None:
        st = _joined_state(params, inputs.start, inputs)
    else:
        st = new_state(params, inputs.theta0_rad, 0.0, held=True)
    prm = pack_params(params)
    rng = np.random.default_rng(seed)
    noise = rng.standard_normal((n, N_NOISE)) if params.sim_noise else np.zeros((0, N_NOISE))
    tel = np.zeros(n, TEL_DTYPE)
    ev = np.zeros((256, 4))
    cuts: dict[int, str] = {k: "balance" for k in inputs.balance_at}
    cuts.update({k: "stop" for k in inputs.stop_at})
    cuts.update({k: "sysid" for k in inputs.sysid_at})
    at = sorted(cuts)
    bounds = [0, *at, n]
    for a, b in itertools.pairwise(bounds):
        what = cuts.get(a)
        if what == "balance":
            modes.cmd_balance(st[0], params)
        elif what == "stop":
            modes.cmd_stop(st[0])
        elif what == "sysid":
            # The chirp as the log ran it; refused (a replay already off its hold), the
            # replay goes on holding balance, as the robot would have.
            modes.cmd_sysid(st[0], params, {})
        st[0]["n_ev"] = 0
        if b > a:
            _replay_ticks(
                st, prm, noise, ev, tel, a, b, inputs.kind, inputs.x_ref_m, inputs.v_ref_m_s,
                inputs.pitch_ref_rad, inputs.yaw_ref_rad,
            )  # fmt: skip
    return split_telemetry(tel)


def params_with(base: Mapping[str, float], *changes: Mapping[str, float]) -> RobotParams:
    """The robot of the log's parameters ``base`` (those this robot has) with ``changes``
    applied in order (each validated: ParamError)."""
    from protocol.params import from_values
    from sim_robot.params import PARAM_SPECS

    known = {s.name for s in PARAM_SPECS}
    values = {k: v for k, v in base.items() if k in known}
    for c in changes:
        values.update(c)
    return from_values(RobotParams, values)
