"""The mission follower in lockstep: the ``square`` and ``figure8`` scenarios with bounds
on seeded runs (DC motors, sensor noise), judged on the plant's truth.

Goals: every corner of the 2 m square at 0.5 m/s within 5 cm, its cross-track error
RMS within 3 cm, no fall; the figure of eight's points within the acceptance radius.
The scenarios drive the real-time robot's MISSION follower, so these bounds hold it.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from protocol.messages import BalanceMode, MissionItemReached
from sim_robot.errors import SettingError
from sim_robot.path_figures import path_metrics
from sim_robot.scenarios import (
    ScenarioRun,
    figure8_path,
    run_scenario,
    run_settings,
    square_path,
)
from sim_robot.sweep import parse_axis, plan_sweep, run_sweep


@pytest.mark.parametrize("seed", [0, 1])
def test_the_square_reaches_every_corner_and_holds_its_lines(seed: int) -> None:
    run = run_scenario("square", seed=seed)
    truth = run.telemetry["BALANCE_TRUTH"]
    assert np.degrees(np.abs(truth["theta"]).max()) < 10.0  # no fall
    m = path_metrics(truth["north"], truth["east"], square_path(2.0))
    assert m.max_waypoint_miss_m <= 0.05
    assert m.cross_track_rms_m <= 0.03
    assert m.cross_track_max_m <= 0.05
    texts = [text for _, _, text in run.events]
    assert "mission complete" in texts
    # The log's mode is what HEARTBEAT says: MISSION while the follower drives (never
    # the DRIVE and BALANCE it is made of), BALANCE once it is complete.
    mode = run.telemetry["BALANCE_STATE"]["mode"]
    released = mode != int(BalanceMode.STARTUP)
    assert int(BalanceMode.DRIVE) not in set(mode.tolist())
    assert set(mode[released].tolist()) == {int(BalanceMode.MISSION), int(BalanceMode.BALANCE)}
    in_mission = np.flatnonzero(mode == int(BalanceMode.MISSION))
    first, last = int(in_mission[0]), int(in_mission[-1])
    assert np.all(mode[first : last + 1] == int(BalanceMode.MISSION))
    # The path was driven in MISSION: before and after it, the robot holds its point.
    for rows in (slice(0, first + 1), slice(last, None)):
        north, east = truth["north"][rows], truth["east"][rows]
        assert np.hypot(north - north[-1], east - east[-1]).max() < 0.05  # legs of 2 m


def test_the_figure_of_eight_comes_round_both_circles() -> None:
    run = run_scenario("figure8", seed=2)
    truth = run.telemetry["BALANCE_TRUTH"]
    assert np.degrees(np.abs(truth["theta"]).max()) < 10.0
    path = figure8_path(1.0)
    m = path_metrics(truth["north"], truth["east"], path)
    assert m.max_waypoint_miss_m <= 0.05
    assert m.cross_track_rms_m <= 0.03
    # Round the first circle to the right, the second to the left.
    assert truth["east"].max() == pytest.approx(2.0, abs=0.05)
    assert truth["east"].min() == pytest.approx(-2.0, abs=0.05)
    assert "mission complete" in [text for _, _, text in run.events]


def test_the_paths_are_what_they_say() -> None:
    assert square_path(2.0) == ((2.0, 0.0), (2.0, 2.0), (0.0, 2.0), (0.0, 0.0))
    eight = figure8_path(1.0, 4)
    np.testing.assert_allclose(
        eight, [(1, 1), (0, 2), (-1, 1), (0, 0), (1, -1), (0, -2), (-1, -1), (0, 0)], atol=1e-12
    )
    # Every point of a circle lies on it.
    for n, e in figure8_path(1.0)[:11]:
        assert math.hypot(n, e - 1.0) == pytest.approx(1.0)


def test_a_sweep_of_the_figure_of_eight_gives_the_single_runs_figures() -> None:
    axes = [parse_axis("DRV_SPEED=0.5:0.5:1"), parse_axis("radius=0.5:0.5:1")]
    result = run_sweep(plan_sweep("figure8", axes, seed=4))
    run = run_scenario("figure8", seed=4)
    # The same cell by hand: the path scaled to the swept radius.
    cell = run_settings(run.scenario, replace(run.settings, path=figure8_path(0.5)), run.params, 4)
    truth = cell.telemetry["BALANCE_TRUTH"]
    k = round(cell.release_time_s * run.params.loop_rate_hz)
    m = path_metrics(truth["north"][k:], truth["east"][k:], figure8_path(0.5))
    assert not result.fell[0, 0]
    assert result.figures["max_waypoint_miss_m"][0, 0] == m.max_waypoint_miss_m
    assert result.figures["cross_track_rms_m"][0, 0] == m.cross_track_rms_m
    assert result.figures["max_waypoint_miss_m"][0, 0] <= 0.05


def test_a_radius_is_a_figure_of_eights_setting() -> None:
    axes = [parse_axis("DRV_SPEED=0.3:0.5:2"), parse_axis("radius=0.5:1:2")]
    with pytest.raises(SettingError, match="radius sweeps figure8's circles, not square"):
        plan_sweep("square", axes)


def _reached(run: ScenarioRun) -> list[int]:
    return [int(msg.seq) for _, msg in run.mission if isinstance(msg, MissionItemReached)]


def test_the_plain_cascade_is_warned_of_it_follows_the_path_slowly() -> None:
    """Why ``figure8 --set POS_MODE=1`` misses its points by metres: not the follower, but
    the plain cascade's stops, which overshoot by about the 5 cm acceptance radius, so
    that most legs are aimed again (a turn round, a drive back) and the 90 s run ends a
    quarter of the way round (the points it never reached are its misses). With room
    for the overshoot (MIS_ACCEPT 0.15 m) the same loop keeps pace. A start says so."""
    plain = run_scenario("figure8", overrides={"POS_MODE": 1}, duration=30.0)
    roomy = run_scenario("figure8", overrides={"POS_MODE": 1, "MIS_ACCEPT": 0.15}, duration=30.0)
    default = run_scenario("figure8", duration=30.0)
    warned = [text for _, severity, text in plain.events if "POS_MODE 1 overshoots" in text]
    assert len(warned) == 1 and warned[0].startswith("mission: ")
    assert not [text for _, _, text in default.events if "POS_MODE" in text]
    reached = _reached(plain)
    beyond = [text for _, _, text in plain.events if "beyond 0.05 m" in text]
    assert len(beyond) >= len(reached) - 1  # nearly every stop overshot the radius
    assert 2 * len(reached) <= len(_reached(roomy)) <= len(_reached(default)) + 2
    # What it reached, it passed within 5 cm of; off its line by the overshoots and the
    # drives back (14 cm at most on seed 0), where the default loop keeps within 1.5 cm.
    truth = plain.telemetry["BALANCE_TRUTH"]
    last = max(t for t, msg in plain.mission if isinstance(msg, MissionItemReached))
    rows = truth["time_usec"] <= last
    visited = path_metrics(
        truth["north"][rows], truth["east"][rows], figure8_path(1.0)[: len(reached)]
    )
    assert visited.max_waypoint_miss_m <= 0.05
    assert visited.cross_track_rms_m <= 0.06 and visited.cross_track_max_m <= 0.2
