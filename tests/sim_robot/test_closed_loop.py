"""Seeded closed-loop runs with asserted bounds: the paper's figures and the failsafes.

Every assertion uses the plant's truth (BALANCE_TRUTH). Times are measured from the
release at the end of the start-up hold, when the motors engage (the scenarios' t = 0).
Noisy scenarios run on three seeds; a failure message names the seed.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from analysis.metrics import ControlMetrics, control_metrics
from protocol.log.table import Telemetry
from protocol.messages import BalanceMode, StateFlags
from protocol.params import from_values
from sim_robot.layout import concat_telemetry
from sim_robot.lockstep import Robot
from sim_robot.params import RobotParams
from sim_robot.scenarios import ScenarioRun, run_scenario


def _metrics(run: ScenarioRun) -> ControlMetrics:
    return control_metrics(run.telemetry, run.params)


def _fell(run: ScenarioRun) -> bool:
    return bool(_metrics(run).fell)


SEEDS = (0, 1, 2)
MOTORS_ON = int(StateFlags.MOTORS_ON)


def _truth(tel: Telemetry, t0: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Time since ``t0`` (s), true pitch (deg) and position (m)."""
    tr = tel["BALANCE_TRUTH"]
    t = tr["time_usec"] * 1e-6 - t0
    return t, np.degrees(tr["theta"]), tr["x"]


def _after(run: ScenarioRun) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t, th, x = _truth(run.telemetry, run.release_time_s)
    keep = t >= 0.0
    return t[keep], th[keep], x[keep]


def _worst_after(t: np.ndarray, y: np.ndarray, t_from: float) -> float:
    return float(np.max(np.abs(y[t >= t_from])))


def test_fig11_small_tilt_settles() -> None:
    run = run_scenario("fig11")
    t, th, x = _after(run)
    assert _worst_after(t, th, 5.0) < 0.5
    assert _worst_after(t, x, 6.0) < 0.02
    assert not _metrics(run).fell


def test_fig12_large_tilt_settles_without_falling() -> None:
    run = run_scenario("fig12")
    t, th, _ = _after(run)
    assert np.max(np.abs(th)) <= 25.0 + 1e-9
    assert _worst_after(t, th, 20.0) < 0.5
    assert not _metrics(run).fell


def test_fig13_tracks_a_pitch_reference_at_once() -> None:
    run = run_scenario("fig13")
    t, th, x = _after(run)
    assert _worst_after(t, th - 5.0, 0.3) < 0.5
    assert x[-1] > 1.0  # leaning forward with the position loop off, it drives away


def test_fig14_reaches_two_metres() -> None:
    run = run_scenario("fig14")
    t, _, x = _after(run)
    assert _worst_after(t, x - 2.0, 30.0) < 0.02
    assert not _metrics(run).fell


@pytest.mark.parametrize("seed", SEEDS)
def test_fig15_equilibrium_on_dc_motors_with_noise(seed: int) -> None:
    run = run_scenario("fig15", seed=seed)
    t, th, x = _after(run)
    assert t[-1] >= 60.0 - 0.01
    assert np.max(np.abs(th)) < 1.1, f"seed {seed}"
    assert np.max(np.abs(x)) < 0.04, f"seed {seed}"


@pytest.mark.parametrize("seed", SEEDS)
def test_fig16_push_is_absorbed(seed: int) -> None:
    run = run_scenario("fig16", seed=seed)
    t, th, _ = _after(run)
    t_push = run.settings.push_at_s
    pushed = t >= t_push
    assert np.max(np.abs(th[pushed])) > 1.0, f"seed {seed}: the push did not tilt the robot"
    assert _worst_after(t, th, t_push + 1.5) < 1.0, f"seed {seed}"
    assert not _metrics(run).fell, f"seed {seed}"


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize(("name", "target"), [("fig17", 0.8), ("fig18", -0.4)])
def test_fig17_fig18_arrive_and_settle(name: str, target: float, seed: int) -> None:
    run = run_scenario(name, seed=seed)
    t, _, x = _after(run)
    assert _worst_after(t, x - target, 10.0) < 0.04, f"{name} seed {seed}"
    assert run.telemetry["BALANCE_STATE"]["x_ref"][-1] == target
    assert not _metrics(run).fell, f"{name} seed {seed}"


@pytest.mark.parametrize("seed", SEEDS)
def test_dc_motors_recover_from_25_degrees(seed: int) -> None:
    run = run_scenario("fig12", actuators="realistic", overrides={"SIM_NOISE": 1}, seed=seed)
    t, th, x = _after(run)
    assert not _metrics(run).fell, f"seed {seed}"
    assert _metrics(run).peak_wheel_torque_nm <= 9.2 / 2 + 1e-6  # the driver's limit
    assert _worst_after(t, th, 10.0) < 0.5, f"seed {seed}"
    assert _worst_after(t, x, 15.0) < 0.02, f"seed {seed}"


@pytest.mark.parametrize("seed", SEEDS)
def test_dc_motors_drive_half_a_metre_per_second_then_stop(seed: int) -> None:
    robot = Robot(RobotParams(), seed, start="balance")
    parts = [robot.run(200)]
    assert robot.drive(0.5) == (True, "")
    parts.append(robot.run(4 * 200))
    assert robot.balance() == (True, "")
    parts.append(robot.run(8 * 200))
    tel = concat_telemetry(parts)
    t, th, x = _truth(tel, 1.0)
    v = tel["BALANCE_TRUTH"]["x_dot"]
    assert np.max(np.abs(th)) < 10.0, f"seed {seed}"
    assert 0.45 < float(np.median(v[(t > 2.5) & (t < 4.0)])) < 0.55, f"seed {seed}"
    assert robot.mode == BalanceMode.BALANCE
    assert np.max(np.abs(v[t > 9.0])) < 0.05, f"seed {seed}"
    assert np.ptp(x[t > 9.0]) < 0.02, f"seed {seed}"


@pytest.mark.parametrize("seed", SEEDS)
def test_dc_motors_go_two_metres_without_falling(seed: int) -> None:
    run = run_scenario("fig17", x_ref=2.0, duration=20.0, seed=seed)
    t, _, x = _after(run)
    assert not _metrics(run).fell, f"seed {seed}"
    assert _worst_after(t, x - 2.0, 15.0) < 0.04, f"seed {seed}"


@pytest.mark.parametrize("overrides", [{"KF_COMP": 0}, {"KF_HOLD": 0}])
def test_the_literal_scheme_needs_compensation_and_the_hold(overrides: dict) -> None:
    # Design notes section 7: without either change the paper's scheme (its additive
    # position loop) falls.
    for name in ("fig11", "fig12"):
        run = run_scenario(name, overrides={"POS_MODE": 0, **overrides})
        assert control_metrics(run.telemetry, run.params).fell, (name, overrides)


@pytest.mark.parametrize("seed", SEEDS)
def test_push_beyond_recovery_cuts_the_motors_within_100_ms(seed: int) -> None:
    params = RobotParams()
    robot = Robot(params, seed, start="balance")
    parts = [robot.run(400)]
    assert robot.push(200.0, 0.2) == (True, "")
    parts.append(robot.run(400))
    tel = concat_telemetry(parts)
    t, th, _ = _truth(tel, 0.0)
    st = tel["BALANCE_STATE"]
    crossed = np.flatnonzero(np.abs(th) > params.fs_tilt_deg)
    assert crossed.size, f"seed {seed}: the push was not big enough"
    t_cross = t[crossed[0]]
    off = np.flatnonzero(((st["flags"] & MOTORS_ON) == 0) & (t > 1.5))
    assert off.size and t[off[0]] <= t_cross + 0.1, f"seed {seed}"
    after = t >= t[off[0]]
    assert np.all(st["mode"][after] == int(BalanceMode.FALLEN)), f"seed {seed}"
    assert np.all(st["torque_left"][after] == 0.0) and np.all(st["torque_right"][after] == 0.0)
    assert robot.mode == BalanceMode.FALLEN
    texts = [text for _, text in robot.pop_events()]
    assert any(re.fullmatch(r"fallen: tilt \d+(\.\d)? deg > FS_TILT 45", s) for s in texts), texts
    # Back up needs a command once upright.
    ok, why = robot.balance()
    assert not ok and "FS_UPRIGHT" in why
    assert robot.lift(0.0) == (True, "")
    assert robot.balance() == (True, "")
    assert robot.mode == BalanceMode.STARTUP
    tel2 = robot.run(6 * 200)
    assert robot.mode == BalanceMode.BALANCE
    assert np.max(np.abs(tel2["BALANCE_TRUTH"]["theta"][-400:])) < math.radians(0.5)


@pytest.mark.parametrize("seed", SEEDS)
def test_losing_the_ground_station_while_driving_stops_and_holds(seed: int) -> None:
    params = from_values(RobotParams, {"FS_GCS_TIMEOUT": 2.0})
    robot = Robot(params, seed, start="balance")
    parts = [robot.run(200)]
    robot.set_gcs_alive(True)
    assert robot.drive(0.3) == (True, "")
    parts.append(robot.run(2 * 200))
    robot.set_gcs_alive(False)  # heartbeats stop at t = 3 s
    parts.append(robot.run(8 * 200))
    tel = concat_telemetry(parts)
    t, th, _ = _truth(tel, 0.0)
    st, v = tel["BALANCE_STATE"], tel["BALANCE_TRUTH"]["x_dot"]
    lost = np.flatnonzero(st["flags"] & int(StateFlags.GCS_LOST))
    assert lost.size and t[lost[0]] == pytest.approx(5.0, abs=0.011)
    assert float(np.median(v[(t > 4.0) & (t < 4.9)])) == pytest.approx(0.3, abs=0.03)
    assert robot.mode == BalanceMode.BALANCE
    assert np.max(np.abs(v[t > 9.0])) < 0.05, f"seed {seed}"
    assert np.max(np.abs(th)) < 10.0, f"seed {seed}"
    assert any(text.startswith("GCS lost") for _, text in robot.pop_events())


@pytest.mark.parametrize("seed", SEEDS)
def test_while_the_ground_station_is_lost_motion_is_refused_until_its_next_heartbeat(
    seed: int,
) -> None:
    params = from_values(RobotParams, {"FS_GCS_TIMEOUT": 2.0})
    robot = Robot(params, seed, start="balance")
    robot.advance(200)
    robot.gcs_heartbeat()  # t = 1 s: the watchdog is armed, then silence
    assert robot.goto(1.0) == (True, "")
    parts = [robot.run(round(2.5 * 200))]  # lost at t = 3 s, half way there
    assert robot.mode == BalanceMode.BALANCE
    replies = {
        "drive": robot.drive(0.3),
        "goto": robot.goto(0.5),
        "goto step": robot.goto(0.5, step=True),
        "pitch": robot.pitch(2.0),
        "turn": robot.turn(90.0),
        "manual": robot.manual(0.5, 0.0),
    }
    for name, (ok, why) in replies.items():
        assert not ok and why.startswith("ground station lost: no heartbeat for"), (name, why)
    assert robot.manual(0.0, 0.0) == (True, "")  # centred sticks ask for nothing
    assert robot.balance() == (True, "")  # holding is what the failsafe does anyway
    parts.append(robot.run(5 * 200))
    assert robot.mode == BalanceMode.BALANCE
    tel = concat_telemetry(parts)
    t, th, x = _truth(tel, 0.0)
    v = tel["BALANCE_TRUTH"]["x_dot"]
    assert np.max(np.abs(v[t > 7.0])) < 0.05, f"seed {seed}"
    assert np.ptp(x[t > 7.0]) < 0.02, f"seed {seed}"
    assert np.max(np.abs(th)) < 10.0, f"seed {seed}"
    texts = [text for _, text in robot.pop_events()]
    assert any(s.startswith("GCS lost") and "ground station" in s for s in texts), texts
    # The next heartbeat ends the loss: commands are accepted at once, and go on.
    robot.gcs_heartbeat()
    assert robot.drive(0.3) == (True, "")
    robot.advance(200)
    assert robot.mode == BalanceMode.DRIVE
    assert robot.state()["gcs_lost"] == 0.0
    assert "GCS link regained: ground station heartbeat back" in [
        text for _, text in robot.pop_events()
    ]


def test_losing_the_ground_station_stops_pitch_mode_too() -> None:
    # Ideal motors: no speed guard, so only the GCS failsafe can stop the pitch mode.
    params = from_values(RobotParams, {"FS_GCS_TIMEOUT": 2.0, "MOT_MODEL": 0, "SIM_NOISE": 0})
    robot = Robot(params, 0, start="balance")
    parts = [robot.run(200)]
    robot.set_gcs_alive(True)
    assert robot.pitch(1.0) == (True, "")
    parts.append(robot.run(200))
    robot.set_gcs_alive(False)  # heartbeats stop at t = 2 s, lost at t = 4 s
    parts.append(robot.run(8 * 200))
    tel = concat_telemetry(parts)
    t, th, x = _truth(tel, 0.0)
    v = tel["BALANCE_TRUTH"]["x_dot"]
    st = tel["BALANCE_STATE"]
    lost = np.flatnonzero(st["flags"] & int(StateFlags.GCS_LOST))
    assert lost.size and t[lost[0]] == pytest.approx(4.0, abs=0.011)
    assert np.all(st["mode"][lost] == int(BalanceMode.BALANCE))
    assert float(np.mean(v[(t > 3.8) & (t < 4.0)])) > 0.2  # it was driving away
    assert robot.mode == BalanceMode.BALANCE
    assert np.max(np.abs(v[t > 8.0])) < 0.05
    assert np.ptp(x[t > 8.0]) < 0.02
    assert np.max(np.abs(th)) < 10.0
    texts = [text for _, text in robot.pop_events()]
    assert any(s.startswith("GCS lost") for s in texts), texts
    assert not any(s.startswith("pitch: speed") for s in texts), texts


@pytest.mark.parametrize("mot_model", [0, 1])
def test_released_beyond_fs_tilt_the_motors_never_engage(mot_model: int) -> None:
    params = from_values(RobotParams, {"MOT_MODEL": mot_model, "SIM_NOISE": 0})
    robot = Robot(params, 0, theta0_rad=math.radians(60.0), start="balance")
    tel = robot.run(2 * 200)
    st = tel["BALANCE_STATE"]
    assert np.all((st["flags"] & MOTORS_ON) == 0)
    assert np.all(st["torque_left"] == 0.0) and np.all(st["torque_right"] == 0.0)
    assert robot.mode == BalanceMode.FALLEN
    assert robot.release_time_s is None
    # Let go with the motors off, it lies on the floor.
    assert tel["BALANCE_TRUTH"]["theta"][-1] == pytest.approx(math.radians(75.0))
    texts = [text for _, text in robot.pop_events()]
    assert any(re.fullmatch(r"fallen: tilt \d+(\.\d)? deg > FS_TILT 45", s) for s in texts), texts
    assert robot.lift(0.0) == (True, "")
    assert robot.balance() == (True, "")
    robot.advance(3 * 200)
    assert robot.mode == BalanceMode.BALANCE
