"""Scenario table, settings and bad input: clear errors that list the choices or range."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from analysis.metrics import control_metrics
from protocol.errors import ParamError
from sim_robot.errors import SettingError, SimError, UnknownScenarioError
from sim_robot.scenarios import SCENARIOS, run_scenario


def test_the_papers_figures_are_all_there() -> None:
    paper = [f"fig{n}" for n in range(11, 19)]
    assert list(SCENARIOS) == [*paper, "sysid", "square", "figure8"]
    for name, scenario in SCENARIOS.items():
        assert scenario.name == name and scenario.description
        with pytest.raises(dataclasses.FrozenInstanceError):
            scenario.settings.duration_s = 1.0  # type: ignore[misc]
    for name in ("fig11", "fig12", "fig13", "fig14"):
        s = SCENARIOS[name].settings
        assert s.actuators == "ideal" and not s.noise
    for name in ("fig15", "fig16", "fig17", "fig18", "square", "figure8"):
        s = SCENARIOS[name].settings
        assert s.actuators == "realistic" and s.noise


def test_unknown_scenario_lists_the_valid_names() -> None:
    with pytest.raises(UnknownScenarioError) as err:
        run_scenario("fig99")
    assert isinstance(err.value, SimError)
    assert str(err.value) == (
        "unknown scenario 'fig99'; valid names:"
        " fig11, fig12, fig13, fig14, fig15, fig16, fig17, fig18, sysid, square, figure8"
    )


def test_unknown_parameter_and_out_of_range_value_are_refused() -> None:
    with pytest.raises(ParamError, match="unknown parameter 'POS_KQ'; did you mean POS_KP"):
        run_scenario("fig11", overrides={"POS_KQ": 1.0})
    with pytest.raises(ParamError, match=r"LOOP_RATE: 5000 is outside the range 100 \.\. 1000 Hz"):
        run_scenario("fig11", overrides={"LOOP_RATE": 5000})


def test_a_start_beyond_fs_tilt_is_reported_not_run_at_full_torque() -> None:
    # Released at 88 deg, the balance law asked for 2753 N m for a tick; now the robot
    # falls with the motors off and the scenario says it never engaged.
    with pytest.raises(SettingError, match="fig12: the robot did not engage"):
        run_scenario("fig12", theta0_deg=88.0)


@pytest.mark.parametrize(
    ("kwargs", "text"),
    [
        ({"actuators": "magic"}, "actuators must be 'ideal' or 'realistic'"),
        ({"x_ref": 1.0, "pitch_ref_deg": 2.0}, "either a position reference or a pitch reference"),
        ({"duration": -1.0}, "duration"),
        ({"theta0_deg": 95.0}, "theta0"),
    ],
)
def test_bad_settings_are_refused(kwargs: dict, text: str) -> None:
    with pytest.raises(SettingError, match=text):
        run_scenario("fig11", **kwargs)


def test_overrides_reach_the_run_and_time_starts_at_the_release() -> None:
    run = run_scenario(
        "fig13", overrides={"kf_r": 0.2}, actuators="realistic", pitch_ref_deg=3.0, duration=1.0
    )
    assert run.params.kf_r == 0.2 and run.params.mot_model == 1 and run.params.sim_noise == 0
    assert run.settings.pitch_ref_deg == 3.0
    rate = run.params.loop_rate_hz
    assert run.release_time_s == pytest.approx(run.params.kf_hold_s - 1 / rate)
    assert control_metrics(run.telemetry, run.params).t0_s == pytest.approx(run.release_time_s)
    n_rows = len(run.telemetry["BALANCE_STATE"]["time_usec"])
    assert n_rows == round((run.params.kf_hold_s + 1.0) * rate)
    # JSON-serialisable as sim scenario --json prints it
    json.dumps(control_metrics(run.telemetry, run.params).as_dict())
    assert any("balancing" in text for _, _, text in run.events)


def test_a_run_in_blocks_with_progress_is_the_run_at_once() -> None:
    # fig15 (noise, DC motors, a push): its progress comes after each block, and the
    # blocks draw the same noise, bit for bit, as one call.
    from sim_robot.scenarios import PROGRESS_BLOCK_S

    told: list[tuple[int, int]] = []
    whole = run_scenario("fig15", duration=3 * PROGRESS_BLOCK_S, seed=3)
    blocks = run_scenario(
        "fig15", duration=3 * PROGRESS_BLOCK_S, seed=3, progress=lambda d, t: told.append((d, t))
    )
    total = told[-1][1]
    assert told[-1] == (total, total) and len(told) >= 3
    assert [d for d, _ in told] == sorted({d for d, _ in told})
    for name, table in whole.telemetry.items():
        for field_name, column in table.items():
            np.testing.assert_array_equal(blocks.telemetry[name][field_name], column)
    assert blocks.events == whole.events
