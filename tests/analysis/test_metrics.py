"""Control metrics on synthetic signals with known answers, and on a simulated run."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from analysis.metrics import (
    control_metrics,
    fell,
    max_abs,
    overshoot,
    peak_torque,
    rms,
    settling_time,
)
from protocol.messages import BalanceMode, StateFlags
from sim_robot.params import RobotParams
from sim_robot.scenarios import run_scenario


def test_settling_time_is_when_the_signal_stays_in_the_band() -> None:
    t = np.arange(0.0, 10.0, 0.01)
    y = np.exp(-t)  # enters |y| <= 0.05 at ln(20) s and stays
    assert settling_time(t, y, 0.0, 0.05) == pytest.approx(math.log(20), abs=0.011)
    assert settling_time(t, np.zeros_like(t), 0.0, 0.1) == 0.0
    assert settling_time(t, np.sin(t), 0.0, 0.5) is None  # still leaving the band at the end
    assert settling_time(t + 5.0, y, 0.0, 0.05) == pytest.approx(math.log(20), abs=0.011)
    assert settling_time([], [], 0.0, 1.0) is None


def test_overshoot_rms_max_and_torque() -> None:
    t = np.linspace(0.0, 10.0, 2001)
    step = 1.0 - np.exp(-0.5 * t) * np.cos(2.0 * t)  # 0 -> 1 with overshoot
    assert overshoot(step, 0.0, 1.0) == pytest.approx(np.max(step) - 1.0)
    assert overshoot(-step, 0.0, -1.0) == pytest.approx(np.max(step) - 1.0)
    assert overshoot(np.linspace(0, 1, 10), 0.0, 1.0) == 0.0
    assert rms(np.full(5, -2.0)) == 2.0 and rms([]) == 0.0
    assert max_abs([1.0, -3.0, 2.0]) == 3.0
    assert peak_torque([1.0, -2.0], [1.5, -2.5]) == 4.5


def test_fell_by_tilt_or_mode() -> None:
    assert fell(np.radians([0.0, 46.0]), None, 45.0)
    assert not fell(np.radians([0.0, 44.0]), [2, 2], 45.0)
    assert fell([0.0, 0.0], [2, int(BalanceMode.FALLEN)], 45.0)


def _synthetic(n: int = 400, rate: int = 200) -> dict[str, dict[str, np.ndarray]]:
    t_us = (np.arange(n) * (1_000_000 // rate)).astype(np.uint64)
    t = t_us * 1e-6
    on = t >= 0.5
    since = np.clip(t - 0.5, 0, None)
    theta = np.where(on, np.radians(2.0) * np.exp(-5.0 * since), np.radians(2.0))
    x = np.where(on, 0.1 * (1 - np.exp(-3.0 * since)), 0.0)
    flags = np.where(on, int(StateFlags.MOTORS_ON), 0).astype(np.uint8)
    state = {
        "time_usec": t_us,
        "pitch": theta + 0.001,
        "pitch_ref": np.zeros(n),
        "x": x + 0.001,
        "x_ref": np.where(on, 0.1, 0.0),
        "torque_left": np.where(on, 1.0, 0.0),
        "torque_right": np.where(on, 2.0, 0.0),
        "mode": np.full(n, 2, np.uint8),
        "flags": flags,
    }
    truth = {"time_usec": t_us, "theta": theta, "x": x}
    return {"BALANCE_STATE": state, "BALANCE_TRUTH": truth}


def test_control_metrics_measure_from_motors_on_and_prefer_truth() -> None:
    tel = _synthetic()
    m = control_metrics(tel, RobotParams())
    assert m.source == "truth" and m.t0_s == pytest.approx(0.5)
    # 2 deg exp(-5 t) enters 0.5 deg at ln(4)/5 s.
    assert m.pitch_settling_s == pytest.approx(math.log(4) / 5, abs=0.006)
    # 0.1 (1 - exp(-3 t)) is within 2 cm of 0.1 after ln(5)/3 s.
    assert m.position_settling_s == pytest.approx(math.log(5) / 3, abs=0.006)
    assert m.max_abs_pitch_deg == pytest.approx(2.0)
    assert m.peak_torque_nm == 3.0 and m.peak_wheel_torque_nm == 2.0
    assert m.fell is False and m.fell_after_s is None
    json.dumps(m.as_dict())
    est = control_metrics({"BALANCE_STATE": tel["BALANCE_STATE"]}, {"FS_TILT": 45.0})
    assert est.source == "estimate"
    assert est.max_abs_pitch_deg == pytest.approx(2.0 + math.degrees(0.001))


def test_control_metrics_of_a_simulated_run() -> None:
    run = run_scenario("fig11")
    m = control_metrics(run.telemetry, run.params)
    assert m.source == "truth" and m.fell is False
    assert 0.0 < m.pitch_settling_s < 5.0 and 0.0 < m.position_settling_s < 6.0
    assert m.max_abs_pitch_deg >= 5.0
    assert m.position_overshoot_m == 0.0  # fig11 holds where it is released


def test_a_hold_has_no_position_overshoot() -> None:
    # Holding at 0 from a start 3 mm off: the sign of that noise must not pick a direction.
    wobble = np.array([0.003, -0.05, 0.075, -0.01, 0.0])
    assert overshoot(wobble, 0.003, 0.0, band=0.02) == 0.0
    assert overshoot(wobble, 0.003, 0.0) == pytest.approx(0.05)  # no band: as before
    t = np.linspace(0.0, 10.0, 2001)
    step = 1.0 - np.exp(-0.5 * t) * np.cos(2.0 * t)
    assert overshoot(step, 0.0, 1.0, band=0.02) == pytest.approx(np.max(step) - 1.0)

    tel = _synthetic()
    on = tel["BALANCE_STATE"]["flags"] != 0
    since = np.clip(tel["BALANCE_TRUTH"]["time_usec"] * 1e-6 - 0.5, 0, None)
    x = 0.003 - 0.06 * np.sin(2.0 * since) * np.exp(-since)
    tel["BALANCE_TRUTH"]["x"] = x
    tel["BALANCE_STATE"]["x"] = x
    tel["BALANCE_STATE"]["x_ref"] = np.zeros_like(x)
    assert on.any()
    m = control_metrics(tel, RobotParams())
    assert m.position_overshoot_m == 0.0
    assert m.max_abs_position_error_m > 0.025  # the excursion is reported as an error


def test_step_analysis_of_a_synthetic_position_move() -> None:
    from analysis.metrics import hold_rows, mode_timeline, reference_steps, step_response

    t = np.arange(0.0, 20.0, 0.005)
    # A reference ramp 0 -> 1 m over 2..4 s, the robot following a second-order lag.
    ref = np.clip((t - 2.0) / 2.0, 0.0, 1.0)
    since = np.clip(t - 4.0, 0.0, None)
    y = np.where(t < 4.0, ref * 0.9, 1.0 - 0.1 * np.exp(-1.0 * since) * np.cos(3.0 * since))
    mode = np.where((t >= 2.0) & (t < 4.0), int(BalanceMode.GOTO), int(BalanceMode.BALANCE))
    steps = reference_steps(t, ref, np.ones_like(t, dtype=bool), y, 0.02)
    assert len(steps) == 1
    s = steps[0]
    assert s.start == 0.0 and s.target == 1.0 and s.t_s == pytest.approx(2.005, abs=0.006)
    assert s.reference_moves_for_s == pytest.approx(2.0, abs=0.01)
    # |0.1 e^-t cos 3t| <= 0.02 for good after the last crossing before ln(5) s.
    assert 4.0 + 0.9 < 2.005 + s.settling_s < 4.0 + math.log(5) + 0.01
    # The overshoot: beyond 1 m, the largest of -0.1 e^-t cos 3t, at t = pi/3 s.
    expected = max(0.0, float(np.max(-0.1 * np.exp(-since) * np.cos(3 * since))))
    assert s.overshoot == pytest.approx(expected, rel=1e-3)
    assert s.steady_state_error == pytest.approx(0.0, abs=1e-6)
    direct = step_response(t[t >= 2.005], y[t >= 2.005], 0.0, 1.0, 0.02)
    assert direct.settling_s == s.settling_s
    hold, unsettled = hold_rows(t, ref, mode, y, 0.02)
    assert unsettled == 0 and hold[-1] and hold[t < 2.0].all()
    assert not hold[(t >= 2.0) & (t < 4.9)].any()  # moving, then settling
    tl = mode_timeline(t, mode)
    assert [m.mode for m in tl] == ["BALANCE", "GOTO", "BALANCE"]
    assert tl[1].start_s == pytest.approx(2.0) and tl[1].end_s == pytest.approx(4.0)


def test_summary_of_a_scenario_uses_the_scenario_metrics(scenario_log) -> None:
    from analysis.load import load_log
    from analysis.summary import summarise

    log = load_log(scenario_log)
    s = summarise(log)
    assert s.run == control_metrics(log.telemetry(), log.params)
    (step,) = s.position_steps
    assert step.target == pytest.approx(0.8, abs=1e-6)
    assert s.run is not None and step.settling_s is not None
    assert step.settling_s == pytest.approx(s.run.position_settling_s, abs=0.05)
    assert s.telemetry.balance_state is not None
    assert s.telemetry.balance_state.samples_lost == 0
    assert s.falls is not None and s.falls.count == 0 and s.signals == "truth"
    json.dumps(s.as_dict())


def test_summary_counts_the_loss_of_a_recording(recording) -> None:
    from analysis.summary import summarise

    s = summarise(recording.path)
    bs = s.telemetry.balance_state
    assert bs is not None and bs.robot_restarts == 1 and bs.samples_lost > 0
    assert 0.5 < bs.loss_percent < 10.0
    assert s.telemetry.receive_jitter is not None
