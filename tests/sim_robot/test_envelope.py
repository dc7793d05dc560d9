"""The controller's envelope: model mismatch, large tilts, steps and gotos, seeded.

Seeded closed-loop runs with asserted bounds on the plant's truth, on the DC motors with
sensor noise (the paper's experiments), seeds 0-4, many robots at once on the batch
runner. A failure names the cell and the seed.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from analysis.metrics import control_metrics
from protocol.params import from_values
from sim_robot.lockstep import Batch
from sim_robot.params import RobotParams
from sim_robot.scenario_batch import Cell, run_cells
from sim_robot.scenarios import get_scenario, override_settings, run_scenario, scenario_params

SEEDS = range(5)


def _cells(name: str, overrides: dict, **settings: object) -> tuple[Cell, ...]:
    s = override_settings(
        get_scenario(name).settings,
        settings.get("theta0_deg"),  # type: ignore[arg-type]
        settings.get("x_ref"),  # type: ignore[arg-type]
        settings.get("pitch_ref_deg"),  # type: ignore[arg-type]
        settings.get("duration"),  # type: ignore[arg-type]
        "realistic",
    )
    params = scenario_params(s, {"SIM_NOISE": 1, **overrides})
    return tuple(Cell(params, s, seed) for seed in SEEDS)


# The plant may differ from the controller's model (the defaults) by these factors and
# offsets; every combination, corners included.
MISMATCH = {
    "SIM_MB": [0.7 * 7.0, 7.0, 1.3 * 7.0],
    "SIM_L": [0.8 * 0.3, 0.3, 1.2 * 0.3],
    "SIM_R": [0.95 * 0.07, 0.07, 1.05 * 0.07],
    "SIM_IMU_H": [0.15 - 0.05, 0.15, 0.15 + 0.05],
    "SIM_GYR_BIAS0": [-0.05, 0.0, 0.05],
}


@pytest.mark.slow
def test_the_robot_holds_on_every_plant_of_the_mismatch_grid() -> None:
    # |pitch| <= 1.5 deg and |x| <= 8 cm from 5 s after the release to 12 s.
    combos = list(itertools.product(*MISMATCH.values()))
    tables = [from_values(RobotParams, dict(zip(MISMATCH, c, strict=True))) for c in combos]
    rate = RobotParams().loop_rate_hz
    ticks = round((RobotParams().kf_hold_s + 12.0) * rate)
    params = [t for t in tables for _ in SEEDS]
    batch = Batch(params, [s for _ in tables for s in SEEDS], trace_ticks=ticks)
    batch.advance(ticks)
    after = batch.st["release_tick"] + 5 * rate
    assert np.all(batch.st["release_tick"] > 0)
    pitch = np.array([np.max(np.abs(batch.trace[i, 0, a:])) for i, a in enumerate(after)])
    x = np.array([np.max(np.abs(batch.trace[i, 1, a:])) for i, a in enumerate(after)])
    bad = np.flatnonzero((np.degrees(pitch) > 1.5) | (x > 0.08))
    cases = [
        (dict(zip(MISMATCH, combos[i // 5], strict=True)), f"seed {i % 5}") for i in bad[:5]
    ]
    assert not bad.size, f"{bad.size} robots left the bounds, e.g. {cases}"
    # The margin is wide: the worst of 1215 robots stays within a tenth of the bounds.
    assert np.degrees(pitch.max()) < 0.3 and x.max() < 0.02


def test_the_issues_taller_plant_holds_where_the_cascade_on_the_axle_cycles() -> None:
    tall = {"SIM_L": 0.36}
    for mode, bound in ((2, 1.5), (1, None)):
        run = run_scenario("fig15", overrides={**tall, "POS_MODE": mode}, duration=20.0)
        t = run.telemetry["BALANCE_TRUTH"]["time_usec"] * 1e-6 - run.release_time_s
        worst = math.degrees(np.max(np.abs(run.telemetry["BALANCE_TRUTH"]["theta"][t > 5.0])))
        if bound is None:
            assert worst > 5.0  # the limit cycle of POS_MODE 1, kept for comparison
        else:
            assert worst < bound


@pytest.mark.parametrize(
    ("overrides", "pitch_bound"),
    [
        # The corners of the wider map: bodies 0.67-3x as tall, 0.43-2.1x as heavy.
        ({"SIM_L": 0.2, "SIM_MB": 3.0}, 1.0),
        ({"SIM_L": 0.2, "SIM_MB": 15.0}, 1.0),
        ({"SIM_L": 0.9, "SIM_MB": 3.0}, 1.0),
        ({"SIM_L": 0.9, "SIM_MB": 15.0}, 1.0),
        # A model wrong the other way: it believes the body taller, or heavier.
        ({"MDL_L": 0.5, "SIM_L": 0.2}, 0.5),
        ({"MDL_MB": 12.0, "SIM_MB": 4.0}, 0.5),
    ],
)
def test_far_beyond_the_grid_the_corners_of_the_map_hold(
    overrides: dict, pitch_bound: float
) -> None:
    f = run_cells(_cells("fig15", overrides, duration=20.0))
    assert not f.fell.any()
    assert np.max(f.max_abs_pitch_deg) < pitch_bound, f.max_abs_pitch_deg


def test_the_plain_cascade_falls_where_the_speed_aware_loop_holds() -> None:
    # A body twice the model's height: the cascade on the axle falls on every seed.
    f = run_cells(_cells("fig15", {"SIM_L": 0.6, "POS_MODE": 1}, duration=20.0))
    assert f.fell.all()


@pytest.mark.parametrize("supply", [12.0, 30.0])
def test_a_3_m_step_arrives_on_a_weaker_or_stronger_supply(supply: float) -> None:
    f = run_cells(_cells("fig14", {"MOT_VSUP": supply}, x_ref=3.0, duration=20.0))
    assert not f.fell.any()
    assert np.all(f.position_overshoot_m <= 0.10 * 3.0)
    assert np.all(f.position_settling_s < 15.0)


TILTS = np.arange(0.0, 36.01, 0.5)


@pytest.mark.slow
def test_every_tilt_the_pitch_loop_alone_recovers_is_recovered_with_the_position_loop() -> None:
    # The pitch loop alone: theta_ref 0, position loop off, no speed guard. It recovers
    # up to 32.5 deg on every seed, whichever way the robot leans: the motors' speed, not
    # the position loop, sets the limit (design notes section 3: about 33 deg).
    tilts = np.concatenate([TILTS, -TILTS[1:]])
    alone = [
        c
        for th in tilts
        for c in _cells(
            "fig13", {"DRV_SPEED_MAX": 3.0}, theta0_deg=float(th), pitch_ref_deg=0.0, duration=15.0
        )
    ]
    held = [c for th in tilts for c in _cells("fig12", {}, theta0_deg=float(th), duration=15.0)]
    fa, fh = run_cells(alone), run_cells(held)
    recovered_alone = ~fa.fell
    seeds = np.tile(np.arange(5), tilts.size)
    th = np.repeat(tilts, 5)
    missed = recovered_alone & fh.fell
    assert not missed.any(), list(zip(th[missed].tolist(), seeds[missed].tolist(), strict=True))
    limit = min(float(np.max(np.abs(th[recovered_alone & (np.sign(th) == sg)]))) for sg in (1, -1))
    assert 32.0 <= limit <= 33.0
    # Every start it recovers it also brings back to its position and upright.
    ok = ~fh.fell
    assert np.all(fh.pitch_settling_s[ok] < 12.0) and np.all(fh.position_settling_s[ok] < 12.0)
    # Beyond 34 deg neither recovers.
    beyond = np.abs(th) >= 34.0
    assert np.all(fa.fell[beyond]) and np.all(fh.fell[beyond])


STEPS = [0.1, -0.1, 0.2, -0.2, 0.5, -0.5, 1.0, 2.0, -2.0, 3.0, -3.0]


@pytest.mark.parametrize(
    ("name", "overrides"),
    [("fig14", {}), ("fig17", {}), ("fig17", {"DRV_SPEED": 0.8})],
    ids=["step", "goto", "goto at DRV_SPEED_MAX"],
)
def test_steps_and_gotos_up_to_3_m_arrive_without_falling(name: str, overrides: dict) -> None:
    cells = [c for x in STEPS for c in _cells(name, overrides, x_ref=x, duration=15.0)]
    f = run_cells(cells)
    target = np.repeat(np.abs(STEPS), 5)
    label = [(x, s) for x in STEPS for s in SEEDS]
    assert not f.fell.any(), [label[i] for i in np.flatnonzero(f.fell)]
    assert np.all(f.position_settling_s < 12.0), f.position_settling_s
    # Overshoot within 10 % of the move; a move of 0.1 m is within the robot's own
    # equilibrium wander under sensor noise (fig15: under 1 cm), which sets its bound.
    bound = np.maximum(0.10 * target, 0.015)
    over = f.position_overshoot_m > bound
    assert not over.any(), [(label[i], f.position_overshoot_m[i]) for i in np.flatnonzero(over)]
    big = target >= 0.2
    assert np.all(f.position_overshoot_m[big] <= 0.10 * target[big])


def test_without_noise_a_small_step_overshoots_as_the_linear_loop_does() -> None:
    # The loop's own overshoot, damping ratio 0.71: exp(-pi zeta / sqrt(1 - zeta^2)).
    expected = math.exp(-math.pi / math.sqrt(2) / math.sqrt(1 - 0.5))
    for x in (0.05, 0.1, 0.2):
        run = run_scenario("fig14", x_ref=x, actuators="realistic", duration=8.0)
        m = control_metrics(run.telemetry, run.params)
        assert m.position_overshoot_m / x == pytest.approx(expected, abs=0.01), x


def test_fig14_on_ideal_actuators_arrives_within_10_s_without_overshoot() -> None:
    run = run_scenario("fig14")
    m = control_metrics(run.telemetry, run.params)
    assert not m.fell
    assert m.position_overshoot_m <= 0.10 * 2.0
    assert m.position_settling_s <= 10.0
