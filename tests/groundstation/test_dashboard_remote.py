"""The remote's key logic: against the closed form of its dead-man (times given, no
clock), and against the robot itself: a seeded lockstep robot driven by the remote's
sticks, key repeat by key repeat, reaches the speed and yaw rate the remote shows, and
stands still HOLD_S after the last key."""

from __future__ import annotations

import math

import numpy as np
import pytest

from groundstation.dashboard.remote import DEFAULT_STEP, HOLD_S, STEPS, Key, Remote, Sticks
from sim_robot.lockstep import Robot
from sim_robot.params import RobotParams

DRV_SPEED, TRN_RATE = 0.3, 45.0
REPEAT_S = 1 / 30  # a terminal's key repeat


def remote() -> Remote:
    return Remote(DRV_SPEED, TRN_RATE)


def test_a_press_holds_the_sticks_for_hold_s_exactly() -> None:
    r = remote()
    half = STEPS[DEFAULT_STEP]
    assert r.sticks(0.0) == Sticks() and r.describe(0.0) == "holding still"
    r.press(Key.FORWARD, 10.0)
    assert r.sticks(10.0) == Sticks(half, 0.0)
    assert r.sticks(10.0 + HOLD_S - 1e-9) == Sticks(half, 0.0)
    assert r.sticks(10.0 + HOLD_S) == Sticks()  # the dead-man: centred from HOLD_S on
    assert r.left_s(10.2) == pytest.approx(HOLD_S - 0.2)
    assert r.left_s(11.0) == 0.0


def test_repeats_keep_a_held_key_alive_and_letting_go_ends_it() -> None:
    r = remote()
    times = 5.0 + np.arange(60) * REPEAT_S  # two seconds held
    for t in times:
        r.press(Key.BACK, float(t))
        assert r.sticks(float(t) + REPEAT_S * 0.99).x == -STEPS[DEFAULT_STEP]
    last = float(times[-1])
    assert r.active(last + HOLD_S - 1e-6) and not r.active(last + HOLD_S)


def test_a_slow_first_repeat_stutters_once() -> None:
    # A terminal that waits 0.66 s before repeating (X's default) leaves a gap longer
    # than the dead-man: the robot is told to hold for 0.16 s, then drives on.
    r = remote()
    r.press(Key.FORWARD, 0.0)
    assert r.sticks(0.6).centred
    r.press(Key.FORWARD, 0.66)
    assert not r.sticks(0.7).centred


def test_keys_add_up_to_an_arc_until_the_motion_lapses() -> None:
    r = remote()
    half = STEPS[DEFAULT_STEP]
    r.press(Key.FORWARD, 0.0)
    r.press(Key.LEFT, 0.1)  # held forward, then left: a terminal repeats only left now
    assert r.sticks(0.2) == Sticks(half, half)
    for k in range(30):
        r.press(Key.LEFT, 0.1 + k * REPEAT_S)
    assert r.sticks(1.0) == Sticks(half, half)
    r.press(Key.RIGHT, 1.05)
    r.press(Key.BACK, 1.1)
    assert r.sticks(1.2) == Sticks(-half, -half)
    assert r.describe(1.2) == f"back {half * DRV_SPEED:.2f} m/s, right {half * TRN_RATE:.0f} deg/s"
    # Lapsed: a new motion starts from centred sticks.
    r.press(Key.LEFT, 5.0)
    assert r.sticks(5.0) == Sticks(0.0, half)
    r.press(Key.STOP, 5.1)
    assert r.sticks(5.1) == Sticks() and not r.active(5.1)


def test_speed_and_turn_rate_steps_are_bounded_and_apply_at_once() -> None:
    r = remote()
    r.press(Key.FORWARD, 0.0)
    for _ in range(20):
        r.press(Key.FASTER, 0.01)
    assert r.speed_fraction == 1.0 and r.speed_m_s == DRV_SPEED
    assert r.sticks(0.02).x == 1.0  # a running motion takes the new speed
    for _ in range(20):
        r.press(Key.TURN_SLOWER, 0.03)
    assert r.turn_fraction == STEPS[0] and r.turn_rate_deg_s == pytest.approx(0.1 * TRN_RATE)
    r.press(Key.SLOWER, 0.04)
    assert r.speed_fraction == STEPS[-2]
    # The speed keys are not driving keys: they do not extend the dead-man.
    assert not r.active(HOLD_S + 0.001)


def test_sticks_as_manual_control_carries_them() -> None:
    assert Sticks(0.5, -1.0).manual_control() == (500, -1000)
    assert Sticks(-0.1, 0.3).manual_control() == (-100, 300)


def _robot_mean(tel: dict[str, dict[str, np.ndarray]], name: str) -> float:
    return float(np.mean(tel["BALANCE_STATE"][name]))


def test_the_robot_drives_at_the_speed_the_remote_shows() -> None:
    params = RobotParams()
    rate = params.loop_rate_hz
    robot = Robot(params, seed=3, start="balance")
    robot.set_gcs_alive(True)
    robot.advance(round((params.kf_hold_s + 1.0) * rate))  # start-up hold, then settle
    r = Remote(params.drv_speed_m_s, params.trn_rate_deg_s)
    r.press(Key.FASTER, 0.0)  # 0.6 of full stick
    t = last_key = 0.0
    dt = 1.0 / rate
    per_key = round(REPEAT_S * rate)

    def run(seconds: float, key: Key | None) -> dict[str, dict[str, np.ndarray]]:
        """Hold ``key`` (None: no key) for ``seconds``, the sticks sent every tick."""
        nonlocal t, last_key
        out: list[dict[str, dict[str, np.ndarray]]] = []
        for k in range(round(seconds * rate)):
            if key is not None and k % per_key == 0:
                r.press(key, t)
                last_key = t
            sticks = r.sticks(t)
            robot.manual(sticks.x, sticks.r)
            out.append(robot.run(1))
            t += dt
        return {
            "BALANCE_STATE": {
                f: np.concatenate([o["BALANCE_STATE"][f] for o in out])
                for f in ("velocity", "yaw", "x", "x_ref")
            }
        }

    run(3.0, Key.FORWARD)  # up to speed (DRV_ACCEL 0.5 m/s^2)
    cruise = run(2.0, Key.FORWARD)
    assert _robot_mean(cruise, "velocity") == pytest.approx(r.speed_m_s, rel=0.05)
    turning = run(2.0, Key.LEFT)  # forward kept: an arc
    yaw = turning["BALANCE_STATE"]["yaw"]
    yaw_rate = math.degrees(float(yaw[-1] - yaw[0])) / 2.0
    assert yaw_rate == pytest.approx(r.turn_rate_deg_s, rel=0.15)
    assert _robot_mean(turning, "velocity") == pytest.approx(r.speed_m_s, rel=0.05)
    # No key: the dead-man centres the sticks HOLD_S after the last one, and the robot's
    # reference brakes to a stand at DRV_ACCEL: it stops moving v / DRV_ACCEL later.
    start = t
    stopping = run(HOLD_S + r.speed_m_s / params.drv_accel_m_s2 + 3.0, None)["BALANCE_STATE"]
    x_ref = stopping["x_ref"]
    moving = np.flatnonzero(np.diff(x_ref) != 0.0)
    stopped_at = start + (moving[-1] + 1) * dt
    brake_s = r.speed_m_s / params.drv_accel_m_s2
    assert stopped_at - last_key == pytest.approx(HOLD_S + brake_s, abs=3 * dt)
    # And it holds there: the reference still, the robot settling onto it.
    assert abs(float(stopping["x"][-1] - x_ref[-1])) < 0.05
