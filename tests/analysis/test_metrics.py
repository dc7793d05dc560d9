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
    assert m["source"] == "truth" and m["t0_s"] == pytest.approx(0.5)
    # 2 deg exp(-5 t) enters 0.5 deg at ln(4)/5 s.
    assert m["pitch_settling_s"] == pytest.approx(math.log(4) / 5, abs=0.006)
    # 0.1 (1 - exp(-3 t)) is within 2 cm of 0.1 after ln(5)/3 s.
    assert m["position_settling_s"] == pytest.approx(math.log(5) / 3, abs=0.006)
    assert m["max_abs_pitch_deg"] == pytest.approx(2.0)
    assert m["peak_torque_nm"] == 3.0 and m["peak_wheel_torque_nm"] == 2.0
    assert m["fell"] is False and m["fell_after_s"] is None
    json.dumps(m)
    est = control_metrics({"BALANCE_STATE": tel["BALANCE_STATE"]}, {"FS_TILT": 45.0})
    assert est["source"] == "estimate"
    assert est["max_abs_pitch_deg"] == pytest.approx(2.0 + math.degrees(0.001))


def test_control_metrics_of_a_simulated_run() -> None:
    run = run_scenario("fig11")
    m = control_metrics(run.telemetry, run.params)
    assert m["source"] == "truth" and m["fell"] is False
    assert 0.0 < m["pitch_settling_s"] < 5.0 and 0.0 < m["position_settling_s"] < 6.0
    assert m["max_abs_pitch_deg"] >= 5.0
    assert m["position_overshoot_m"] == 0.0  # fig11 holds where it is released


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
    assert m["position_overshoot_m"] == 0.0
    assert m["max_abs_position_error_m"] > 0.025  # the excursion is reported as an error
