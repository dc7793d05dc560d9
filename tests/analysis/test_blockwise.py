"""The run's measures folded over blocks of rows equal the whole-column ones, to the
bit, wherever the blocks cut a run: across its settling, a mode change, a gap, a
restart and a fall."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import pytest

from analysis.metrics import (
    NEVER_ENGAGED,
    NO_SAMPLES,
    PITCH_BAND_DEG,
    POSITION_BAND_M,
    ControlMetrics,
    _arr,
    _fs_tilt_deg,
    _hold_rows,
    _int,
    _opt,
    control_metrics,
    fell,
    max_abs,
    overshoot,
    peak_torque,
    rms,
    rms_max_of_difference,
    settling_time,
    torque_use,
)
from protocol.messages import BalanceMode, StateFlags

Columns = Mapping[str, Any]


def _whole_columns(telemetry: Mapping[str, Columns], params: Any) -> ControlMetrics:
    """The whole-column definition the blockwise one must equal."""
    state = telemetry.get("BALANCE_STATE", {})
    truth = telemetry.get("BALANCE_TRUTH", {})
    fs_tilt = _fs_tilt_deg(params)
    n_state = len(state.get("time_usec", ()))
    use_truth = len(truth.get("time_usec", ())) > 0
    source = "truth" if use_truth else "estimate"
    if n_state == 0:
        return ControlMetrics(source, fell=False, t0_s=None, duration_s=None, note=NO_SAMPLES)

    t_state = np.asarray(state["time_usec"], dtype=np.float64) * 1e-6
    # Compared and masked only: the columns as stored (a compact log's are one byte).
    flags = _int(state["flags"])
    mode = _int(state["mode"])
    motors = np.flatnonzero(flags & int(StateFlags.MOTORS_ON))
    if use_truth:
        t = np.asarray(truth["time_usec"], dtype=np.float64) * 1e-6
        theta = _arr(truth["theta"])
        x = _arr(truth["x"])
    else:
        t, theta, x = t_state, _arr(state["pitch"]), _arr(state["x"])
    # One search for the three columns held onto the signals' times.
    at = _hold_rows(t_state, t)
    x_ref = _arr(state["x_ref"])[at]
    pitch_ref = _arr(state["pitch_ref"])[at]
    mode_t = mode[at]
    del at

    beyond = np.abs(theta) > math.radians(fs_tilt)
    if motors.size == 0:
        return ControlMetrics(
            source,
            fell=fell(theta, mode, fs_tilt),
            t0_s=None,
            duration_s=0.0,
            note=NEVER_ENGAGED,
        )
    t0 = float(t_state[motors[0]])
    # The controlled run ends with the last tick the motors were on, unless the tilt
    # failsafe ended it: after a commanded stop the robot falls over loose, which is no
    # fall of the controller's and no part of its settling.
    t1_s: float | None = None
    if np.any((mode == int(BalanceMode.FALLEN)) & (t_state >= t0)):
        t1 = math.inf
    else:
        t1 = float(t_state[motors[-1]])
        t1_s = _opt(t1)
    sel = (t >= t0) & (t <= t1)
    has_fallen = bool(np.any(beyond[sel])) or bool(
        np.any(mode[(t_state >= t0) & (t_state <= t1)] == int(BalanceMode.FALLEN))
    )
    fallen = np.flatnonzero((beyond | (mode_t == int(BalanceMode.FALLEN))) & sel)
    if bool(sel.all()):
        # The whole log is the run: its rows as they are, not a copy of each.
        ts, th, xs, xr, pr, md = t, theta, x, x_ref, pitch_ref, mode_t
    else:
        ts, th, xs, xr, pr, md = (
            t[sel],
            theta[sel],
            x[sel],
            x_ref[sel],
            pitch_ref[sel],
            mode_t[sel],
        )
    del theta, x, x_ref, pitch_ref, mode_t, beyond  # the run's rows alone from here
    run = ControlMetrics(
        source,
        fell=has_fallen,
        t0_s=_opt(t0),
        duration_s=_opt(float(ts[-1] - t0)) if ts.size else 0.0,
        t1_s=t1_s,
    )
    if ts.size == 0:
        return run

    in_pitch_mode = int(md[-1]) == int(BalanceMode.PITCH)
    pitch_target = float(pr[-1]) if in_pitch_mode else 0.0
    x_target = float(xr[-1])
    err_x = xs - xr
    st_sel = (t_state >= t0) & (t_state <= t1)
    tl = _arr(state["torque_left"])[st_sel]
    tr = _arr(state["torque_right"])[st_sel]
    sat = (flags[st_sel] & int(StateFlags.SATURATED)) != 0
    return dataclasses.replace(
        run,
        fell_after_s=_opt(float(t[fallen[0]] - t0)) if fallen.size else None,
        pitch_settling_s=_opt(settling_time(ts, th, pitch_target, math.radians(PITCH_BAND_DEG))),
        position_settling_s=None
        if in_pitch_mode
        else _opt(settling_time(ts, xs, x_target, POSITION_BAND_M)),
        pitch_band_deg=PITCH_BAND_DEG,
        position_band_m=POSITION_BAND_M,
        max_abs_pitch_deg=math.degrees(max_abs(th)),
        rms_pitch_deg=math.degrees(rms(th)),
        max_abs_pitch_error_deg=math.degrees(max_abs(th - pr)),
        max_abs_position_error_m=max_abs(err_x),
        rms_position_error_m=rms(err_x),
        final_position_error_m=float(abs(err_x[-1])),
        position_overshoot_m=overshoot(xs, float(xs[0]), x_target, POSITION_BAND_M),
        peak_torque_nm=peak_torque(tl, tr),
        peak_wheel_torque_nm=max(max_abs(tl), max_abs(tr)),
        saturated_fraction=float(np.mean(sat)) if sat.size else 0.0,
    )


def _log(
    fall: bool = False, restart: bool = True, seed: int = 0
) -> dict[str, dict[str, np.ndarray]]:
    """1000 rows at 200 Hz: motors off for 0.5 s, a settling, a change to PITCH mode with
    a pitch step at row 600, a gap of 40 rows at 700, a restart (the clock from 0) at
    850 (with ``restart``); with ``fall`` the robot falls at row 800. Compact columns,
    as a log stores them."""
    rng = np.random.default_rng(seed)
    n = 1000
    t_us = np.arange(n, dtype=np.int64) * 5000
    t_us[700:] += 40 * 5000
    if restart:
        t_us[850:] = np.arange(n - 850, dtype=np.int64) * 5000
    k = np.arange(n)
    on = k >= 100
    since = np.clip(k - 100, 0, None) * 0.005
    theta = np.radians(2.0) * np.exp(-5.0 * since) + 1e-4 * rng.standard_normal(n)
    x = 0.1 * (1 - np.exp(-3.0 * since)) + 1e-3 * rng.standard_normal(n)
    mode = np.full(n, int(BalanceMode.BALANCE), np.int8)
    mode[600:] = int(BalanceMode.PITCH)
    pitch_ref = np.where(k >= 600, np.radians(3.0), 0.0)
    flags = np.where(on, int(StateFlags.MOTORS_ON), 0).astype(np.int8)
    flags[300:320] |= int(StateFlags.SATURATED)
    if fall:
        mode[800:] = int(BalanceMode.FALLEN)
        flags[800:] = 0
        theta[800:] = np.radians(60.0)
    f32 = np.float32
    state = {
        "time_usec": t_us,
        "pitch": (theta + 1e-3).astype(f32),
        "pitch_ref": pitch_ref.astype(f32),
        "x": (x + 1e-3).astype(f32),
        "x_ref": np.where(on, 0.1, 0.0).astype(f32),
        "torque_left": rng.standard_normal(n).astype(f32),
        "torque_right": rng.standard_normal(n).astype(f32),
        "mode": mode,
        "flags": flags,
    }
    truth = {"time_usec": t_us.copy(), "theta": theta.astype(f32), "x": x.astype(f32)}
    return {"BALANCE_STATE": state, "BALANCE_TRUTH": truth}


@pytest.mark.parametrize("restart", [True, False])
@pytest.mark.parametrize("fall", [False, True])
@pytest.mark.parametrize("truth", [True, False])
@pytest.mark.parametrize("block", [1, 7, 64, 333, 1 << 20])
def test_blockwise_run_measures_equal_the_whole_columns(
    restart: bool, fall: bool, truth: bool, block: int
) -> None:
    tel = _log(fall, restart)
    if not truth:
        del tel["BALANCE_TRUTH"]
    params = {"FS_TILT": 45.0}
    assert control_metrics(tel, params, block=block) == _whole_columns(tel, params)


def test_blockwise_measures_of_a_run_that_never_engaged_or_is_empty() -> None:
    tel = _log()
    tel["BALANCE_STATE"]["flags"][:] = 0
    assert control_metrics(tel, {}, block=7) == _whole_columns(tel, {})
    empty = {k: v[:0] for k, v in tel["BALANCE_STATE"].items()}
    assert control_metrics({"BALANCE_STATE": empty}, {}) == _whole_columns(
        {"BALANCE_STATE": empty}, {}
    )


@pytest.mark.parametrize("block", [1, 7, 64, 1 << 20])
def test_holding_and_torque_folds_equal_the_whole_columns(block: int) -> None:
    s = _log()["BALANCE_STATE"]
    rows = (np.arange(1000) % 3 != 0) & (np.arange(1000) > 50)
    a, b = s["x"], s["x_ref"]
    d = (_arr(a) - _arr(b))[rows]
    assert rms_max_of_difference(a, b, rows, block) == (rms(d), max_abs(d))
    assert rms_max_of_difference(a, b, np.zeros(1000, bool), block) == (0.0, 0.0)
    tl, tr, fl = _arr(s["torque_left"]), _arr(s["torque_right"]), s["flags"]
    use = torque_use(s["torque_left"], s["torque_right"], rows, fl, block)
    assert use.peak_total == max_abs((tl + tr)[rows])
    assert use.rms_total == rms((tl + tr)[rows])
    assert use.peak_wheel == max(max_abs(tl[rows]), max_abs(tr[rows]))
    assert use.saturated_fraction == float(np.mean((fl[rows] & int(StateFlags.SATURATED)) != 0))


def test_settling_time_searched_by_blocks_from_the_end() -> None:
    # Longer than a block, the last row outside the band on either side of a cut.
    n = 200_000
    t = np.arange(n) * 0.005
    for last in (10, 65_535, 65_536, 131_071, n - 2):
        y = np.zeros(n, dtype=np.float32)
        y[last] = 1.0
        assert settling_time(t, y, 0.0, 0.5) == pytest.approx(t[last + 1] - t[0], abs=0)
    y = np.zeros(n, dtype=np.float32)
    assert settling_time(t, y, 0.0, 0.5) == 0.0
    y[-1] = 1.0
    assert settling_time(t, y, 0.0, 0.5) is None


@pytest.mark.parametrize("block", [1, 7, 333, 4096])
def test_held_reference_runs_by_blocks_are_the_whole_columns(block: int) -> None:
    from analysis.metrics import _held_reference_runs, runs_of

    seed = 11
    print("seed", seed)
    rng = np.random.default_rng(seed)
    n = 5000
    # A stepped reference, ramps, NaN, other modes in stretches, steps below tol.
    ref = np.repeat(rng.normal(0, 1, n // 50), 50)
    ref[1000:1100] = np.linspace(0, 1, 100)
    ref[rng.choice(n, 40, replace=False)] = np.nan
    ref[2000:2500] += rng.normal(0, 1e-8, 500)
    ref = ref.astype(np.float32)
    mode = np.repeat(rng.choice([int(BalanceMode.BALANCE), int(BalanceMode.DRIVE)], n // 125), 125)
    mode = mode.astype(np.int8)
    # The key as one whole column: a second implementation.
    key = np.round(ref.astype(np.float64) / 1e-6)
    key[mode != int(BalanceMode.BALANCE)] = np.nan
    key = np.nan_to_num(key, nan=-1e300)
    want = runs_of(key)
    assert len(want) > 100
    assert _held_reference_runs(ref, mode, 1e-6, block=block) == want
