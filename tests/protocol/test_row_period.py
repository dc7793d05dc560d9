"""The period a log's rows come at, from the rows themselves: the robot's on-board log
holds every loop tick whatever TEL_STATE_HZ says, and a recording holds what the line
granted, which no parameter says."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from analysis.summary import summarise
from protocol.log import read_log
from protocol.log.segments import find_segments, row_period_us
from protocol.messages import StateFlags
from sim_robot.onboard_log import open_onboard_log, write_events
from sim_robot.scenarios import run_scenario

LOOP = {"LOOP_RATE": 200.0}


def _times(steps: np.ndarray) -> np.ndarray:
    return np.concatenate([[1_000_000], 1_000_000 + np.cumsum(steps)]).astype(np.int64)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_every_tick_a_grant_and_a_lossy_link_each_get_their_own_period(seed: int) -> None:
    rng = np.random.default_rng(seed)
    print("seed", seed)
    ticks = np.ones(2000, dtype=np.int64)
    # every tick, TEL_STATE_HZ set (the on-board log): the loop's period
    assert row_period_us(_times(ticks * 5000), {**LOOP, "TEL_STATE_HZ": 40.0}) == 5000.0
    # a 200 Hz stream through 30 % loss: still the loop's
    kept = np.flatnonzero(rng.random(4000) > 0.3)
    assert row_period_us(1_000_000 + kept * 5000, LOOP) == 5000.0
    # the line's grant: 13 or 14 ticks a row, as the budget allows, and 20 % of those lost
    grant = rng.choice([13, 14], size=3000, p=[0.7, 0.3])
    t = _times(grant * 5000)
    t = t[rng.random(t.size) > 0.2]
    assert row_period_us(t, LOOP) == 65_000.0
    # so a lost row is a gap and a 14-tick step is not
    segs = find_segments(t, row_period_us(t, LOOP))
    lost = int(np.count_nonzero(np.diff(t) > 1.5 * 65_000))
    assert len(segs) == lost + 1
    # without LOOP_RATE: the steps' lower quartile
    assert row_period_us(_times(ticks * 4000)) == 4000.0


def test_one_row_takes_the_parameters_period() -> None:
    assert row_period_us(np.array([5], dtype=np.int64), {**LOOP, "TEL_STATE_HZ": 40}) == 25_000.0


def test_an_onboard_log_with_telemetry_at_40_hz_is_timed_at_its_loop(tmp_path: Path) -> None:
    run = run_scenario("fig17", seed=0, overrides={"TEL_STATE_HZ": 40.0})
    path = tmp_path / "onboard.mcap"
    with open_onboard_log(path, run.params, {"scenario": "fig17", "mode": "lockstep"}) as log:
        log.write_columns(run.telemetry)
        write_events(log, run.events)
    state = read_log(path, ["BALANCE_STATE"]).tables["BALANCE_STATE"]
    t = np.asarray(state.columns["time_usec"], dtype=np.int64)
    assert np.all(np.diff(t) == 5000)  # every tick, whatever TEL_STATE_HZ says
    on = (np.asarray(state.columns["flags"]).astype(int) & int(StateFlags.MOTORS_ON)) != 0
    s = summarise(path)
    assert s.telemetry.balance_state is not None
    assert s.telemetry.balance_state.period_ms == 5.0 and s.telemetry.balance_state.gaps == 0
    assert s.torque is not None
    assert s.torque.motors_on_s == pytest.approx(np.count_nonzero(on) * 0.005, abs=1e-3)
