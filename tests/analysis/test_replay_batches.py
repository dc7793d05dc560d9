"""Exact replay from what a modest link carries: BALANCE_STATE at 40 Hz and
BALANCE_FILTER_INPUTS beside it, recorded by the ground station's recorder from the
robot's own shell over loopback UDP on a virtual clock.

Checked against the robot's logged estimate (the replay identity, 1e-6 rad at every
BALANCE_STATE row) through a start-up hold's release, a KF_R change mid-run and a lost
batch; and, with the batches taken away, against the analyser's plain words."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from analysis.errors import MissingDataError
from analysis.load.joined import load_joined
from analysis.refilter import refilter
from analysis.replay import REPLAY_TOLERANCE_RAD
from analysis.tune import tune
from groundstation.cli.main import app
from groundstation.recorder import Recorder, open_recording
from protocol import messages as m
from protocol.client import Received
from protocol.endpoint import Endpoint
from protocol.links import open_link, reaching_url
from protocol.params import to_values
from sim_robot.lockstep import Robot
from sim_robot.onboard_log import open_onboard_log
from sim_robot.params import RobotParams
from sim_robot.realtime import RobotServer

SECONDS = 12.0
LOST_BATCH = 150  # the batch the link loses (of 240)


def _record(
    path: Path, *, batches: bool, lose: int | None = None, onboard: Path | None = None
) -> RobotParams:
    """A 40 Hz BALANCE_STATE session recorded to ``path``; KF_R set at 6 s; the robot's
    on-board log to ``onboard`` if given."""
    params = RobotParams(tel_state_hz=40.0, tel_truth_hz=200.0)
    now = [0.0]
    link = open_link("udpin:127.0.0.1:0")
    client = Endpoint(open_link(reaching_url(link.url)), 255, 190)
    writer = open_recording(path, source="test", params=to_values(params))
    rec = Recorder(writer, path=path)
    log = open_onboard_log(onboard, params, {"mode": "test"}) if onboard else None
    seen_batches = 0
    try:
        server = RobotServer(
            Robot(params, 0, start="balance"),
            Endpoint(link, 1, 1, clock=lambda: now[0]),
            clock=lambda: now[0],
            log=log,
        )
        client.send(m.Heartbeat(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
        end = time.monotonic() + 10
        while not link.peers() and time.monotonic() < end:
            for p, msg in server.endpoint.poll(0.1):
                server.handle(p, msg, now[0])
        ticks = round(SECONDS * params.loop_rate_hz)
        wall = 1.7e9
        for k in range(ticks):
            if k == ticks // 2:
                client.send(m.ParamSet(1, 1, b"KF_R", 0.3, m.MAV_PARAM_TYPE_REAL32))
            for p, msg in server.endpoint.poll(0.0):
                server.handle(p, msg, now[0])
            server.tick(now[0])
            now[0] += 1.0 / params.loop_rate_hz
            for p, msg in client.poll(0.0):
                if isinstance(msg, m.BalanceFilterInputs):
                    seen_batches += 1
                    if not batches or seen_batches == lose:
                        continue
                rec.feed(Received(wall + now[0], p, msg))
        for p, msg in client.poll(0.3):
            rec.feed(Received(wall + now[0], p, msg))
    finally:
        rec.close()
        if log is not None:
            log.close()
        client.link.close()
        link.close()
    assert seen_batches > 0.95 * SECONDS * params.loop_rate_hz / m.FILTER_BATCH
    return params


@pytest.fixture(scope="module")
def batched(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("batched") / "radio.mcap"
    _record(path, batches=True, lose=LOST_BATCH)
    return path


@pytest.fixture(scope="module")
def decimated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A recording without the batches; its robot's on-board log beside it."""
    folder = tmp_path_factory.mktemp("decimated")
    _record(folder / "radio.mcap", batches=False, onboard=folder / "onboard.mcap")
    return folder / "radio.mcap"


def test_a_40_hz_recording_with_the_batches_replays_every_tick_exactly(batched: Path) -> None:
    result = refilter(batched)
    assert result.missing == ""
    assert "BALANCE_FILTER_INPUTS" in result.basis
    # Every tick but the lost batch's and the few before the first BALANCE_STATE after
    # it: about 200 rows a second, not 40.
    assert result.time_us.size > 0.97 * SECONDS * 200
    assert result.replay.exact, result.replay.max_pitch_diff_rad
    assert result.replay.max_pitch_diff_rad <= REPLAY_TOLERANCE_RAD
    # The lost batch (ten ticks, one or two of them with a BALANCE_STATE) is a gap: the
    # replay restarts at the next BALANCE_STATE; the ticks only it carried are missing.
    later = [c.segment for c in result.replay.segments[1:]]
    assert later and all(s.begins_with == "gap" for s in later)
    assert m.FILTER_BATCH - 2 <= sum(s.missing for s in later) <= m.FILTER_BATCH - 1
    assert result.replay.unexplained_restarts == 0
    # The KF_R change reached the replay at its tick (else the identity would fail).
    assert result.new.r == pytest.approx(0.15)
    assert result.rmse_deg and all(np.isfinite(v) for v in result.rmse_deg.values())
    # The logged and the re-filtered estimate are judged on the same rows: with the
    # logged parameters they are the same numbers, so the same error.
    assert result.rmse_deg["refiltered"] == pytest.approx(result.rmse_deg["logged"], abs=1e-6)
    # Re-filtering with other noise changes the estimate: the ticks really are stepped.
    other = refilter(batched, r=1.5)
    assert float(np.nanmax(np.abs(other.estimate["pitch"] - result.estimate["pitch"]))) > 1e-4


def test_a_40_hz_recording_with_the_batches_can_be_tuned(batched: Path) -> None:
    result = tune(batched, "als", with_surface=False)
    assert result.samples > 1000
    assert all(np.isfinite(p) and p > 0 for p in result.params)


def test_without_the_batches_refilter_and_tune_say_what_is_missing(decimated: Path) -> None:
    result = refilter(decimated)
    assert "no BALANCE_FILTER_INPUTS" in result.missing
    assert "log download" in result.missing
    assert not result.summary()["replay_exact"]
    with pytest.raises(MissingDataError, match="log download"):
        tune(decimated, "als", with_surface=False)


def test_the_on_board_log_and_the_recording_joined_on_robot_time_replay_exactly(
    decimated: Path,
) -> None:
    onboard = decimated.with_name("onboard.mcap")
    joined = load_joined(decimated, onboard, {"BALANCE_STATE": None, "BALANCE_TRUTH": None})
    state = joined.table("BALANCE_STATE")
    t = np.asarray(state.columns["time_usec"])
    assert bool(np.all(np.diff(t) > 0))  # one row per tick, in robot time
    result = refilter(joined)
    assert result.missing == ""
    assert result.replay.exact and result.replay.unexplained_restarts == 0
    assert result.time_us.size >= SECONDS * 200 - 1
    with pytest.raises(MissingDataError, match="on-board log"):
        load_joined(decimated, decimated)


def test_log_summary_joins_the_on_board_log_and_the_recording(decimated: Path) -> None:
    # The summary of the two together: the on-board log's every tick (its metrics are
    # the on-board log's alone) and what only the recording has (the robot's loop
    # reports), where the recording alone has BALANCE_STATE at 40 Hz.
    from typer.testing import CliRunner

    onboard = decimated.with_name("onboard.mcap")
    runner = CliRunner()

    def summary(*args: str) -> dict[str, Any]:
        result = runner.invoke(app, ["log", "summary", *args, "--json"])
        assert result.exit_code == 0, result.output
        return dict(json.loads(result.stdout))

    alone, board = summary(str(decimated)), summary(str(onboard))
    joined = summary(str(decimated), "--join", str(onboard))
    assert alone["telemetry"]["channels"]["BALANCE_STATE"]["messages"] < 0.25 * SECONDS * 200
    assert joined["telemetry"]["channels"]["BALANCE_STATE"]["messages"] >= SECONDS * 200 - 1
    assert joined["run"] == board["run"] and joined["holding"] == board["holding"]
    assert "robot_loop_us" not in board["telemetry"]
    assert joined["telemetry"]["robot_loop_us"] == alone["telemetry"]["robot_loop_us"]
    # A folder is summarised log by log: --join with it is a usage error, one line.
    refused = runner.invoke(app, ["log", "summary", str(decimated.parent), "--join", str(onboard)])
    assert refused.exit_code == 2
    assert refused.stderr.strip().count("\n") == 0 and "--join" in refused.stderr
