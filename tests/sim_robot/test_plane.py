"""The pose in the plane: the plant's truth (north, east, yaw) and the dead-reckoned estimate.

Checked against closed forms: a straight run north integrates the track position itself
(bit for bit, the same RK4 weights), a quarter turn then a drive ends on the other axis,
and the estimate (the encoders' speed and yaw) follows the truth.
"""

from __future__ import annotations

import math

import numpy as np

from sim_robot.lockstep import Robot
from sim_robot.params import RobotParams


def test_a_straight_run_north_is_the_track_position_itself() -> None:
    robot = Robot(RobotParams(), 0, start="balance")
    robot.advance(300)
    robot.drive(0.5, 0.6)
    truth = robot.run(800)["BALANCE_TRUTH"]
    assert np.abs(truth["x"]).max() > 0.5
    assert np.array_equal(truth["north"], truth["x"])
    assert not truth["east"].any()


def test_a_quarter_turn_left_then_a_drive_goes_west() -> None:
    params = RobotParams(sim_noise=1, mot_model=1)
    robot = Robot(params, 3, start="balance")
    robot.advance(300)
    robot.turn(90.0)
    robot.advance(600)
    robot.drive(0.5, 1.0)
    tel = robot.run(1400)
    truth, state = tel["BALANCE_TRUTH"], tel["BALANCE_STATE"]
    # yaw left positive, 0 facing north: a left quarter turn faces west (east negative).
    assert abs(truth["yaw"][-1] - math.pi / 2) < math.radians(3)
    assert abs(truth["east"][-1] + 1.0) < 0.05
    assert abs(truth["north"][-1]) < 0.05
    # The dead reckoning follows the truth: the same speed and yaw, from the encoders.
    err = np.hypot(state["north"] - truth["north"], state["east"] - truth["east"])
    assert err.max() < 0.02
