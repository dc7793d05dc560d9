"""A robot stopped while balancing falls over loose: the metrics end with the controlled
run, and the tuner and the truth error leave the loose rows out.

The log is a real lockstep run: balancing with noise, a stop (motors off: it falls over
onto the floor), a lift by hand (`sim reset`), then held still on its stand.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from analysis.load import load_log
from analysis.metrics import control_metrics
from analysis.refilter import LOG_MESSAGES, error_rows, loose_rows
from analysis.replay import filter_log
from analysis.tune import tune
from analysis.tune.tuner import tuning_rows
from protocol.messages import BalanceMode, StateFlags
from protocol.params import from_values
from sim_robot.layout import concat_telemetry
from sim_robot.lockstep import Robot
from sim_robot.onboard_log import open_onboard_log
from sim_robot.params import RobotParams

SEED = 5
BALANCE_S, FALL_S, HELD_S = 20.0, 2.0, 3.0


def _stopped_run(path: Path, *, stop: bool) -> tuple[int, int]:
    """Write the run's on-board log; return the ticks of the stop and of the lift."""
    params = from_values(RobotParams, {"MOT_MODEL": 1.0, "SIM_NOISE": 1.0})
    rate = params.loop_rate_hz
    robot = Robot(params, SEED, start="balance")
    parts = [robot.run(round(BALANCE_S * rate))]
    stop_tick = robot.ticks
    lift_tick = -1
    if stop:
        assert robot.stop()[0]
        parts.append(robot.run(round(FALL_S * rate)))
        assert robot.state()["th"] > math.radians(60)  # it fell over onto the floor
        assert robot.lift(0.0)[0]
        lift_tick = robot.ticks
        parts.append(robot.run(round(HELD_S * rate)))
    with open_onboard_log(path, params, {"mode": "lockstep", "seed": str(SEED)}) as log:
        log.write_columns(concat_telemetry(parts))
    return stop_tick, lift_tick


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, int, int]:
    folder = tmp_path_factory.mktemp("stopped")
    full, part = folder / "stopped.mcap", folder / "balancing.mcap"
    stop_tick, lift_tick = _stopped_run(full, stop=True)
    _stopped_run(part, stop=False)  # the same seed: the same run up to the stop
    return full, part, stop_tick, lift_tick


def test_the_metrics_end_with_the_last_tick_the_motors_were_on(
    logs: tuple[Path, Path, int, int],
) -> None:
    full, part, stop_tick, _lift = logs
    log = load_log(full)
    tel = {name: table.columns for name, table in log.tables.items()}
    m = control_metrics(tel, log.params)
    state = log.tables["BALANCE_STATE"].columns
    on = np.flatnonzero(state["flags"] & int(StateFlags.MOTORS_ON))
    assert m.t1_s == pytest.approx(state["time_usec"][on[-1]] * 1e-6)
    assert m.t1_s == pytest.approx((stop_tick - 1) / 200.0)
    # Falling over after a stop is not a fall of the controller's, and not in its figures.
    assert m.fell is False and m.fell_after_s is None
    assert m.max_abs_pitch_deg < 2.0
    # The balancing part alone gives the same figures.
    log_b = load_log(part)
    m_b = control_metrics({n: t.columns for n, t in log_b.tables.items()}, log_b.params)
    for key in ("max_abs_pitch_deg", "rms_pitch_deg", "max_abs_position_error_m"):
        assert getattr(m, key) == pytest.approx(getattr(m_b, key), rel=1e-9), key


def test_loose_rows_run_from_the_stop_to_the_lift(logs: tuple[Path, Path, int, int]) -> None:
    full, _part, stop_tick, lift_tick = logs
    fl = filter_log(load_log(full, LOG_MESSAGES))
    rows = np.flatnonzero(loose_rows(fl))
    assert rows[0] == stop_tick and rows[-1] == lift_tick - 1
    assert len(rows) == lift_tick - stop_tick
    assert np.all(fl.mode[rows] == int(BalanceMode.IDLE))
    # The robot on its stand before the balance command is not loose.
    assert not loose_rows(fl)[: np.flatnonzero(fl.mode == int(BalanceMode.STARTUP))[0]].any()
    # After the lift the filter settles for a second before its innovations count again.
    use, err = tuning_rows(fl), error_rows(fl)
    settle = lift_tick + 200
    assert not use[lift_tick:settle].any() and not err[lift_tick:settle].any()
    assert use[settle:].all() and err[settle:].all()


def test_tuning_a_run_with_a_stop_agrees_with_its_balancing_part(
    logs: tuple[Path, Path, int, int],
) -> None:
    full, part, _stop, _lift = logs
    with_stop = tune(load_log(full, LOG_MESSAGES), "ml", with_surface=False)
    balancing = tune(load_log(part, LOG_MESSAGES), "ml", with_surface=False)
    # R is the identifiable one; the held second after the lift adds a little data.
    assert with_stop.params[2] == pytest.approx(balancing.params[2], rel=0.1)
    assert 0.9 < with_stop.nis.mean < 1.1
