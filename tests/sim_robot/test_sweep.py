"""The sweep: its axes, its plan, and its cells against single scenario runs.

The cells' figures are computed from the batch runner's traces (sim_robot); each is
checked against analysis.metrics.control_metrics of a single run_scenario run of the
same cell and seed, a second implementation of the same definitions.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.metrics import control_metrics
from protocol.errors import ParamError
from sim_robot.errors import SettingError, SweepTooLargeError
from sim_robot.scenario_batch import PATH_FIGURES, CellFigures
from sim_robot.scenarios import run_scenario
from sim_robot.sweep import (
    FIGURES,
    aggregate,
    parse_axis,
    plan_sweep,
    run_sweep,
    sweep_json,
)


def test_an_axis_is_n_values_from_lo_to_hi_in_the_parameters_own_kind() -> None:
    a = parse_axis("sim_l=0.24:0.36:5")
    assert a.name == "SIM_L" and a.unit == "m" and not a.is_setting
    assert a.values == pytest.approx((0.24, 0.27, 0.30, 0.33, 0.36))
    rate = parse_axis("LOOP_RATE=100:400:4")
    assert rate.values == (100.0, 200.0, 300.0, 400.0)
    assert parse_axis("theta0=-30:30:3").values == (-30.0, 0.0, 30.0)
    assert parse_axis("x-ref=1:1:1").name == "x_ref"
    assert parse_axis("POS_MODE=0:2:3").label == "POS_MODE [enum]"


@pytest.mark.parametrize(
    ("text", "error", "needle"),
    [
        ("NOPE=1:2:3", ParamError, "unknown parameter 'NOPE'"),
        ("POS_KQ=1:2:3", ParamError, "did you mean POS_KP"),
        ("POS_KP=0:2000:3", ParamError, "2000 is outside POS_KP's range 0 .. 1000 deg/m"),
        ("SIM_L=0.3:0.4:0", SettingError, "an empty axis (N = 0)"),
        ("SIM_L=0.3:0.4:1", SettingError, "one value (N = 1) needs LO = HI"),
        ("SIM_L=0.3:0.4", SettingError, "expected NAME=LO:HI:N"),
        ("SIM_L=a:0.4:3", SettingError, "LO and HI must be numbers"),
        ("SIM_L=0.3:inf:3", SettingError, "finite"),
        ("SIM_L=0.3:0.4:2.5", SettingError, "N must be a whole number"),
        ("LOOP_RATE=100:200:4", ParamError, "takes whole numbers; 133.333 is not"),
    ],
)
def test_a_bad_axis_is_refused_with_what_was_wrong(
    text: str, error: type[Exception], needle: str
) -> None:
    with pytest.raises(error) as exc:
        parse_axis(text)
    assert needle in str(exc.value) and text in str(exc.value)


def test_a_plan_is_refused_before_anything_runs() -> None:
    two = [parse_axis("SIM_L=0.3:0.4:2"), parse_axis("SIM_MB=5:9:2")]
    with pytest.raises(SettingError, match="a sweep takes two --grid axes, not 1"):
        plan_sweep("fig15", two[:1])
    with pytest.raises(SettingError, match="both axes sweep SIM_L"):
        plan_sweep("fig15", [two[0], two[0]])
    with pytest.raises(SettingError, match="SIM_L is both set"):
        plan_sweep("fig15", two, overrides={"sim_l": 0.3})
    with pytest.raises(SettingError, match="theta0 is both given and swept"):
        plan_sweep("fig12", [parse_axis("theta0=0:5:2"), two[0]], theta0_deg=3.0)
    with pytest.raises(ParamError, match=r"cell FS_TILT=5, SIM_L=0\.3: FS_UPRIGHT 10 deg"):
        plan_sweep("fig15", [parse_axis("FS_TILT=5:45:3"), two[0]])
    with pytest.raises(SettingError, match="theta0 95 deg"):
        plan_sweep("fig12", [parse_axis("theta0=0:95:2"), two[0]])


def test_a_grid_too_large_for_the_memory_is_refused_with_the_figures() -> None:
    axes = [parse_axis("SIM_L=0.2:0.4:100"), parse_axis("SIM_MB=4:10:100")]
    with pytest.raises(SweepTooLargeError) as exc:
        plan_sweep("fig15", axes, memory_bytes=2**20)
    text = str(exc.value)
    assert text.startswith("a 100 x 100 grid (10,000 cells x 1 seed(s)) needs about")
    assert "this machine has 0.0 GiB available: use a smaller grid" in text
    huge = [parse_axis("SIM_L=0.2:0.4:10000"), parse_axis("SIM_MB=4:10:10000")]
    with pytest.raises(SweepTooLargeError, match="100,000,000 cells x 1000 seed"):
        plan_sweep("fig15", huge, seeds=1000)


def test_the_worst_over_seeds_is_taken_and_a_fall_marks_the_cell() -> None:
    plan = plan_sweep(
        "fig17", [parse_axis("SIM_L=0.3:0.3:1"), parse_axis("SIM_MB=7:8:2")], seeds=2
    )
    nan = math.nan
    # Robots in order: (MB 7, seed 0), (MB 7, seed 1), (MB 8, seed 0), (MB 8, seed 1).
    raw = CellFigures(
        engaged=np.array([True, True, True, True]),
        fell=np.array([False, False, False, True]),
        fell_after_s=np.array([nan, nan, nan, 3.0]),
        pitch_settling_s=np.array([1.0, 2.0, 1.5, nan]),
        position_settling_s=np.array([4.0, nan, 5.0, nan]),
        max_abs_pitch_deg=np.array([3.0, 4.0, 2.0, 80.0]),
        max_abs_position_error_m=np.array([0.1, 0.2, 0.3, 0.4]),
        final_position_error_m=np.array([0.01, 0.02, 0.03, 0.04]),
        position_overshoot_m=np.array([0.0, 0.01, 0.02, 0.03]),
        max_waypoint_miss_m=np.full(4, nan),
        cross_track_rms_m=np.full(4, nan),
        robot_steps=4,
    )
    res = aggregate(plan, raw)
    assert res.fell.tolist() == [[False, True]]
    assert res.fell_seeds == [[[], [1]]]
    f = res.figures
    assert f["pitch_settling_s"].tolist() == [[2.0, 1.5]]  # the fallen seed left out
    assert math.isnan(f["position_settling_s"][0, 0])  # seed 1 never settled
    assert f["position_settling_s"][0, 1] == 5.0
    assert f["max_abs_pitch_deg"].tolist() == [[4.0, 2.0]]
    assert math.isnan(f["fell_after_s"][0, 0]) and f["fell_after_s"][0, 1] == 3.0


def _same(a: float | None, b: float | None) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return a == pytest.approx(b, rel=1e-12, abs=1e-12)


@pytest.mark.parametrize(
    ("name", "grid", "kwargs"),
    [
        # Falls and recoveries, two position loops, DC motors.
        ("fig12", ("theta0=20:34:3", "POS_MODE=1:2:2"), {"actuators": "realistic"}),
        # Loop rates that differ cell by cell, a push, the pitch mode, two seeds.
        ("fig16", ("LOOP_RATE=200:300:2", "SIM_PUSH_H=0.3:0.6:2"), {"seeds": 2}),
        # A shaped goto swept in its target and the plant's height.
        ("fig17", ("x_ref=-0.5:1:2", "SIM_L=0.24:0.36:2"), {"seed": 3}),
        # The SYSID chirp, its magnitude swept with the plant's inertia.
        ("sysid", ("SID_MAGNITUDE=1:3:2", "SIM_JB=0:0.4:2"), {}),
    ],
)
def test_every_cell_is_what_a_single_scenario_run_of_it_gives(
    name: str, grid: tuple[str, str], kwargs: dict
) -> None:
    axes = [parse_axis(g) for g in grid]
    plan = plan_sweep(name, axes, duration=6.0, **kwargs)
    doc = sweep_json(run_sweep(plan))
    seeds = doc["seeds"]
    assert len(doc["cells"]) == len(axes[0].values) * len(axes[1].values)
    for cell in doc["cells"]:
        settings: dict = {}
        overrides: dict = {}
        for axis in axes:
            value = cell[axis.name]
            if axis.name == "theta0":
                settings["theta0_deg"] = value
            elif axis.name == "x_ref":
                settings["x_ref"] = value
            else:
                overrides[axis.name] = value
        runs = []
        for seed in seeds:
            run = run_scenario(
                name,
                overrides=overrides,
                duration=6.0,
                actuators=kwargs.get("actuators"),
                seed=seed,
                **settings,
            )
            runs.append(control_metrics(run.telemetry, run.params))
        fell = [m.fell for m in runs]
        assert cell["fell"] == any(fell), cell
        assert cell["fell_seeds"] == [s for s, f in zip(seeds, fell, strict=True) if f]
        stood = [m for m in runs if not m.fell]
        for figure in FIGURES:
            if figure in PATH_FIGURES:
                assert cell[figure] is None, (cell, figure)  # no path, no path figures
                continue
            if figure == "fell_after_s":
                times = [getattr(m, figure) for m in runs if getattr(m, figure) is not None]
                assert _same(cell[figure], min(times) if times else None), (cell, figure)
                continue
            values = [getattr(m, figure) for m in stood]
            worst = None if not values or None in values else max(values)
            assert _same(cell[figure], worst), (cell, figure, values)
