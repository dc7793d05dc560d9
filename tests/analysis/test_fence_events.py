"""`log summary`'s fence section: the events of an on-board log written from a seeded
lockstep run that drives into a fence, read back through the log layout."""

from __future__ import annotations

import json
import math
from pathlib import Path

from typer.testing import CliRunner

from analysis.summary import describe, summarise
from groundstation.cli.main import app
from protocol.robot.mission import Circle, Fence
from sim_robot.fence_trials import trial_params
from sim_robot.layout import concat_telemetry
from sim_robot.lockstep import Robot
from sim_robot.onboard_log import open_onboard_log, write_events


def _fenced_drive(path: Path, action: int) -> None:
    params = trial_params(0.5, action)
    robot = Robot(params, 5, start="balance")
    parts = [robot.run(round(params.kf_hold_s * params.loop_rate_hz) + 1)]
    robot.set_fence(Fence((Circle(0, 0.0, 0.0, 2.0),)))
    robot.drive(0.5)
    parts.append(robot.run(8 * params.loop_rate_hz))
    robot.drive(-0.5)  # back, across the start, to the edge behind it
    parts.append(robot.run(12 * params.loop_rate_hz))
    with open_onboard_log(path, params, {"mode": "lockstep"}) as log:
        log.write_columns(concat_telemetry(parts))
        write_events(log, robot.pop_timed_events())


def test_the_summary_lists_where_the_fence_stopped_the_robot(tmp_path: Path) -> None:
    path = tmp_path / "fenced.mcap"
    _fenced_drive(path, 1)
    summary = summarise(path)
    events = summary.fence.events
    assert [(e.where, e.action) for e in events] == [("edge", "hold"), ("edge", "hold")]
    edge = 2.0 - trial_params(0.5, 1).fence_margin_m
    # Ahead on the track, then behind the start: where the robot was when its reference
    # reached the margin's line (the reference leads it by v POS_REF_TC at most).
    for e in events:
        assert edge - 0.5 * 0.33 <= math.hypot(e.north_m, e.east_m) <= edge
    assert events[0].north_m > 0 > events[1].north_m
    assert events[0].t_s < events[1].t_s
    lines = describe(summary)
    assert any("fence: 2 events (2 held at the edge, 0 outside it)" in x for x in lines)
    out = CliRunner().invoke(app, ["log", "summary", str(path), "--json"])
    assert out.exit_code == 0, out.output
    fence = json.loads(out.output)["fence"]
    assert fence["count"] == 2 and fence["events"][0]["action"] == "hold"


def test_a_log_without_fence_events_has_an_empty_section(tmp_path: Path) -> None:
    params = trial_params(0.5, 1)
    robot = Robot(params, 5, start="balance")
    path = tmp_path / "free.mcap"
    with open_onboard_log(path, params, {"mode": "lockstep"}) as log:
        log.write_columns(robot.run(2 * params.loop_rate_hz))
        write_events(log, robot.pop_timed_events())
    summary = summarise(path)
    assert summary.fence.as_dict() == {"count": 0, "at_edge": 0, "outside": 0, "events": []}
    assert not any(x.lstrip().startswith("fence") for x in describe(summary))
