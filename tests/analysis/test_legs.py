"""`log summary`'s mission legs on a lockstep ``square`` log (seeded, DC motors, noise):
bounds on each leg, and each figure computed a second time, straight from the run's own
columns and messages with the robot's line tracker (:func:`sim_robot.path_tracker.line_errors`,
a scalar loop), without the log or the analysis."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from analysis.legs import mission_legs
from analysis.load import load_log
from analysis.summary import describe, summarise
from groundstation.cli.main import app
from protocol import messages as m
from sim_robot.onboard_log import write_scenario_log
from sim_robot.path_tracker import line_errors
from sim_robot.scenarios import ScenarioRun, run_scenario, square_path


@pytest.fixture(scope="module")
def square(tmp_path_factory: pytest.TempPathFactory) -> tuple[ScenarioRun, Path]:
    run = run_scenario("square", seed=0)
    path = tmp_path_factory.mktemp("legs") / "square.mcap"
    write_scenario_log(path, run)
    return run, path


def test_each_leg_of_the_square_within_its_bounds(square: tuple[ScenarioRun, Path]) -> None:
    _, path = square
    legs = mission_legs(load_log(path))
    assert legs.signals == "truth" and legs.note is None
    assert [leg.seq for leg in legs.legs] == [0, 1, 2, 3]
    ends = [(leg.to_north_m, leg.to_east_m) for leg in legs.legs]
    np.testing.assert_allclose(ends, square_path(2.0), atol=1e-4)
    # Each leg starts where the one before ended, the first where the robot stood.
    np.testing.assert_allclose(
        [(leg.from_north_m, leg.from_east_m) for leg in legs.legs],
        [(0.0, 0.0), *square_path(2.0)[:3]],
        atol=0.01,
    )
    for leg, before in zip(legs.legs[1:], legs.legs[:-1], strict=True):
        assert leg.start_s == before.end_s
    for leg in legs.legs:
        # 2 m at 0.5 m/s is 4 s; the ramps, a quarter turn and the stop add about 3.
        assert 4.0 < leg.duration_s < 9.0
        assert leg.cross_track_rms_m <= 0.03 and leg.cross_track_max_m <= 0.05
        assert 0.0 <= leg.overshoot_m <= 0.05
        assert leg.miss_m <= 0.05 + 1e-6  # MIS_ACCEPT: reached within it


def test_the_legs_computed_a_second_time_from_the_run(square: tuple[ScenarioRun, Path]) -> None:
    run, path = square
    legs = mission_legs(load_log(path)).legs
    truth = run.telemetry["BALANCE_TRUTH"]
    t_us = np.asarray(truth["time_usec"], dtype=np.int64)
    mode = run.telemetry["BALANCE_STATE"]["mode"]
    reached = [(t, msg.seq) for t, msg in run.mission if isinstance(msg, m.MissionItemReached)]
    assert [seq for _, seq in reached] == [0, 1, 2, 3]
    first = int(np.flatnonzero(mode == int(m.BalanceMode.MISSION))[0])
    start_us, start = int(t_us[first]), (float(truth["north"][first]), float(truth["east"][first]))
    for leg, (end_us, _seq), end in zip(legs, reached, square_path(2.0), strict=True):
        squares, largest, furthest = 0.0, 0.0, -math.inf
        rows = [k for k in range(t_us.size) if start_us <= t_us[k] <= end_us]
        for k in rows:
            e = line_errors(start, end, float(truth["north"][k]), float(truth["east"][k]))
            squares += e.cross_m**2
            largest = max(largest, abs(e.cross_m))
            furthest = max(furthest, -e.remaining_m)
        assert leg.duration_s == pytest.approx((end_us - start_us) * 1e-6, abs=1e-9)
        # Within a micrometre: the log holds the poses as float32 (0.24 um at 2 m).
        assert leg.cross_track_rms_m == pytest.approx(math.sqrt(squares / len(rows)), abs=1e-6)
        assert leg.cross_track_max_m == pytest.approx(largest, abs=1e-6)
        assert leg.overshoot_m == pytest.approx(max(0.0, furthest), abs=1e-6)
        k = rows[-1]
        miss = math.hypot(truth["north"][k] - end[0], truth["east"][k] - end[1])
        assert leg.miss_m == pytest.approx(miss, abs=1e-6)
        start_us, start = end_us, end


def test_log_summary_reports_the_legs_for_people_and_as_json(
    square: tuple[ScenarioRun, Path],
) -> None:
    _, path = square
    s = summarise(path)
    lines = describe(s)
    head = lines.index("  mission legs (4, poses from the truth):")
    assert [ln.split(":")[0].strip() for ln in lines[head + 1 : head + 5]] == [
        "item 0",
        "item 1",
        "item 2",
        "item 3",
    ]
    assert "cross-track RMS" in lines[head + 1] and "overshoot" in lines[head + 1]
    result = CliRunner().invoke(app, ["log", "summary", str(path), "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)["mission_legs"]
    assert data["signals"] == "truth"
    assert [leg["seq"] for leg in data["legs"]] == [0, 1, 2, 3]
    assert data["legs"][2]["cross_track_max_m"] == s.legs.legs[2].cross_track_max_m  # type: ignore[union-attr]


def test_a_log_without_a_mission_says_why_it_has_no_legs(scenario_log: Path) -> None:
    legs = summarise(scenario_log).legs
    assert legs is not None and legs.legs == ()
    assert legs.note == "no item reached (MISSION_ITEM_REACHED): no legs"
    assert "  mission legs: no item reached (MISSION_ITEM_REACHED): no legs" in describe(
        summarise(scenario_log)
    )


def test_the_pose_in_the_plane_is_read_only_where_a_mission_item_was_reached(
    square: tuple[ScenarioRun, Path], scenario_log: Path, tmp_path: Path
) -> None:
    from analysis.load import load_log
    from analysis.summary import SUMMARY_MESSAGES, summary_messages

    _, mission = square
    assert summary_messages(mission) == SUMMARY_MESSAGES
    lean = summary_messages(scenario_log)
    assert lean is not None and "north" not in lean["BALANCE_STATE"]
    assert "east" not in lean["BALANCE_TRUTH"] and "x" in lean["BALANCE_TRUTH"]
    # A file cut short has no summary to tell: all of it is read.
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(mission.read_bytes()[: mission.stat().st_size * 2 // 3])
    assert summary_messages(cut) == SUMMARY_MESSAGES
    # Whatever is read, the summary is the one of the whole log read with every field.
    for path in (mission, scenario_log, cut):
        whole = summarise(load_log(path, SUMMARY_MESSAGES)).as_dict()
        assert json.dumps(summarise(path).as_dict(), default=repr) == json.dumps(
            whole, default=repr
        )
