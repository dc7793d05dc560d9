"""A robustness map: one scenario over a grid of two parameters, many robots at once.

An axis is ``NAME=LO:HI:N``: N values evenly spaced from LO to HI, where NAME is any
declared parameter (MAVLink name, validated against its range and kind) or a scenario
setting, ``theta0`` (initial tilt, deg) or ``x_ref`` (position reference, m; on a
scenario with a pitch reference it replaces it, as ``sim scenario --x-ref`` does). Every
cell of the grid runs the scenario with its two values (and the caller's other
overrides) for each seed, on the batch runner (:mod:`sim_robot.scenario_batch`): the
figures of a cell are exactly those ``sim scenario`` gives the same cell and seed. Over
several seeds a cell reports the worst: it fell if any seed fell, and its other figures
are the worst over the seeds that did not fall.

Everything is validated before anything runs, and a grid whose robots would not fit
in the memory available is refused with the figures.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any, Final

import numpy as np

from protocol.errors import ParamError
from protocol.params import unknown_message
from sim_robot.errors import SettingError
from sim_robot.params import PARAM_SPECS, RobotParams
from sim_robot.scenario_batch import (
    FIGURES,
    PITCH_BAND_DEG,
    POSITION_BAND_M,
    ROBOT_BYTES,
    TRACE_BYTES_PER_TICK,
    Cell,
    CellFigures,
    block_size,
    run_cells,
    trace_width,
)
from sim_robot.scenarios import (
    Scenario,
    ScenarioSettings,
    describe_settings,
    get_scenario,
    override_settings,
    scenario_params,
    settings_dict,
)

#: Scenario settings an axis may sweep, with their units.
SETTING_AXES: Final = {"theta0": "deg", "x_ref": "m"}

_UNITS: Final = {
    "fell_after_s": "s",
    "pitch_settling_s": "s",
    "position_settling_s": "s",
    "max_abs_pitch_deg": "deg",
    "max_abs_position_error_m": "m",
    "final_position_error_m": "m",
    "position_overshoot_m": "m",
}
#: Most values one axis may take.
MAX_AXIS_VALUES: Final = 10_000


@dataclass(frozen=True)
class Axis:
    """One axis of the grid: a parameter (MAVLink name) or a setting, and its values."""

    name: str
    values: tuple[float, ...]
    unit: str

    @property
    def is_setting(self) -> bool:
        """A scenario setting (theta0, x_ref) rather than a parameter."""
        return self.name in SETTING_AXES

    @property
    def label(self) -> str:
        """``NAME [unit]`` for a figure's axis."""
        return f"{self.name} [{self.unit}]" if self.unit and self.unit != "-" else self.name


def parse_axis(text: str) -> Axis:
    """Parse ``NAME=LO:HI:N`` into an :class:`Axis`, validated (SettingError, ParamError)."""
    name, sep, spec = text.partition("=")
    name = name.strip()
    parts = spec.split(":")
    if not sep or not name or len(parts) != 3:
        raise SettingError(f"--grid {text!r}: expected NAME=LO:HI:N, e.g. SIM_L=0.24:0.36:7")
    try:
        lo, hi = float(parts[0]), float(parts[1])
    except ValueError:
        raise SettingError(f"--grid {text!r}: LO and HI must be numbers") from None
    try:
        count = int(parts[2])
    except ValueError:
        raise SettingError(f"--grid {text!r}: N must be a whole number") from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise SettingError(f"--grid {text!r}: LO and HI must be finite")
    if count < 1:
        raise SettingError(f"--grid {text!r}: an empty axis (N = {count}); N must be >= 1")
    if count > MAX_AXIS_VALUES:
        raise SettingError(f"--grid {text!r}: N = {count} is more than {MAX_AXIS_VALUES:,}")
    if count == 1 and lo != hi:
        raise SettingError(f"--grid {text!r}: one value (N = 1) needs LO = HI")
    values = tuple(float(v) for v in np.linspace(lo, hi, count))
    key = name.lower().replace("-", "_")
    if key in SETTING_AXES:
        return Axis(key, values, SETTING_AXES[key])
    specs = {s.name: s for s in PARAM_SPECS}
    spec_ = specs.get(name.upper())
    if spec_ is None:
        raise ParamError(
            f"--grid {text!r}: {unknown_message(name, [*specs, *SETTING_AXES])}"
        )
    for v in (lo, hi):
        if not spec_.minimum <= v <= spec_.maximum:
            raise ParamError(
                f"--grid {text!r}: {v:g} is outside {spec_.name}'s range"
                f" {spec_.describe_range()}"
            )
    if spec_.kind == "int":
        bad = [v for v in values if v != round(v)]
        if bad:
            raise ParamError(
                f"--grid {text!r}: {spec_.name} takes whole numbers; {bad[0]:g} is not"
                " (choose N so that the steps are whole)"
            )
        values = tuple(float(round(v)) for v in values)
    return Axis(spec_.name, values, spec_.unit)


@dataclass(frozen=True)
class SweepPlan:
    """A validated sweep: the scenario, its base settings, the axes and every cell."""

    scenario: Scenario
    settings: ScenarioSettings
    """The scenario's settings with the caller's changes (the axes aside)."""
    params: RobotParams
    """The base parameters (the caller's overrides; the axes aside)."""
    overrides: Mapping[str, float]
    axes: tuple[Axis, Axis]
    seeds: tuple[int, ...]
    cells: tuple[Cell, ...]
    """Every robot: axis 0 outermost, then axis 1, then the seeds."""

    @property
    def shape(self) -> tuple[int, int]:
        """Values on axis 0 and on axis 1."""
        return len(self.axes[0].values), len(self.axes[1].values)


def available_memory() -> int:
    """Bytes of memory available to a new allocation (MemAvailable), or all of it."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))


def memory_needed(n_robots: int, width: int) -> int:
    """Bytes a sweep of ``n_robots`` runs of ``width`` ticks needs (one block's trace)."""
    return n_robots * ROBOT_BYTES + min(n_robots, block_size(width)) * width * (
        TRACE_BYTES_PER_TICK
    )


def plan_sweep(
    name: str,
    axes: Sequence[Axis],
    *,
    overrides: Mapping[str, float] | None = None,
    theta0_deg: float | None = None,
    x_ref: float | None = None,
    pitch_ref_deg: float | None = None,
    duration: float | None = None,
    actuators: str | None = None,
    seed: int = 0,
    seeds: int = 1,
    memory_bytes: int | None = None,
) -> SweepPlan:
    """Validate a sweep of scenario ``name`` over two ``axes`` and build its cells.

    The keyword arguments are those of :func:`sim_robot.scenarios.run_scenario`; ``seeds``
    runs each cell with seeds ``seed`` .. ``seed + seeds - 1``. ``memory_bytes``: the
    memory the sweep may use (default: what the machine has available). Raises
    UnknownScenarioError, SettingError, ParamError.
    """
    scenario = get_scenario(name)
    if len(axes) != 2:
        raise SettingError(f"a sweep takes two --grid axes, not {len(axes)}")
    if axes[0].name == axes[1].name:
        raise SettingError(f"both axes sweep {axes[0].name}: give two different names")
    if seeds < 1 or seed < 0:
        raise SettingError(f"seeds {seeds} from {seed}: need at least one seed, from 0")
    given = {k.upper(): float(v) for k, v in (overrides or {}).items()}
    fixed = {"theta0": theta0_deg, "x_ref": x_ref}
    for axis in axes:
        if axis.name in given:
            raise SettingError(f"{axis.name} is both set (--set) and swept (--grid)")
        if axis.is_setting and fixed[axis.name] is not None:
            raise SettingError(f"{axis.name} is both given and swept (--grid)")
    if pitch_ref_deg is not None and any(a.name == "x_ref" for a in axes):
        raise SettingError("a sweep over x_ref takes no pitch reference")
    base = override_settings(
        scenario.settings, theta0_deg, x_ref, pitch_ref_deg, duration, actuators
    )
    params = scenario_params(base, given)
    n_cells = len(axes[0].values) * len(axes[1].values)
    n_robots = n_cells * seeds
    # The longest run is at a corner (loop rate and hold enter linearly).
    corners = [
        _cell(scenario, base, given, ((axes[0], v0), (axes[1], v1)))
        for v0 in (axes[0].values[0], axes[0].values[-1])
        for v1 in (axes[1].values[0], axes[1].values[-1])
    ]
    width = max(trace_width(Cell(table, settings, seed)) for settings, table in corners)
    need = memory_needed(n_robots, width)
    have = available_memory() if memory_bytes is None else memory_bytes
    if need > have:
        raise SettingError(
            f"a grid of {n_cells:,} cells x {seeds} seed(s) needs about"
            f" {need / 2**30:.1f} GiB of memory; {have / 2**30:.1f} GiB are available:"
            " use fewer values per axis or fewer seeds"
        )
    cells: list[Cell] = []
    for v0 in axes[0].values:
        for v1 in axes[1].values:
            settings, table = _cell(scenario, base, given, ((axes[0], v0), (axes[1], v1)))
            cells.extend(Cell(table, settings, seed + k) for k in range(seeds))
    return SweepPlan(
        scenario=scenario,
        settings=base,
        params=params,
        overrides=given,
        axes=(axes[0], axes[1]),
        seeds=tuple(range(seed, seed + seeds)),
        cells=tuple(cells),
    )


def _cell(
    scenario: Scenario,
    base: ScenarioSettings,
    given: Mapping[str, float],
    values: tuple[tuple[Axis, float], tuple[Axis, float]],
) -> tuple[ScenarioSettings, RobotParams]:
    settings = base
    changes = dict(given)
    for axis, value in values:
        if axis.name == "theta0":
            if not abs(value) < 89.0:
                raise SettingError(f"theta0 {value:g} deg must be within -89 .. 89")
            settings = replace(settings, theta0_deg=value)
        elif axis.name == "x_ref":
            settings = replace(settings, x_ref=value, pitch_ref_deg=None)
        else:
            changes[axis.name] = value
    try:
        return settings, scenario_params(settings, changes)
    except ParamError as exc:
        where = ", ".join(f"{a.name}={v:g}" for a, v in values)
        raise ParamError(f"{scenario.name} cell {where}: {exc}") from None


@dataclass(frozen=True)
class SweepResult:
    """A finished sweep: per cell (axis 0 index, axis 1 index) the worst over its seeds."""

    plan: SweepPlan
    fell: np.ndarray
    """Shape (n0, n1): a seed fell (or never engaged)."""
    fell_seeds: list[list[list[int]]]
    figures: dict[str, np.ndarray]
    """Figure name -> shape (n0, n1); NaN where it does not exist or every seed fell."""
    robot_steps: int


def run_sweep(plan: SweepPlan) -> SweepResult:
    """Run every cell of ``plan`` on the batch runner."""
    raw = run_cells(plan.cells)
    return aggregate(plan, raw)


def aggregate(plan: SweepPlan, raw: CellFigures) -> SweepResult:
    """Per cell, the worst over its seeds of the robots' figures ``raw``."""
    n0, n1 = plan.shape
    k = len(plan.seeds)
    fell_r = (raw.fell | ~raw.engaged).reshape(n0, n1, k)
    stood = ~fell_r
    figures: dict[str, np.ndarray] = {}
    for name in FIGURES:
        values = getattr(raw, name).reshape(n0, n1, k)
        if name == "fell_after_s":
            # The first fall among the seeds.
            first = np.where(np.isnan(values), np.inf, values).min(axis=2)
            figures[name] = np.where(np.isinf(first), np.nan, first)
            continue
        # The worst (largest) over the seeds that stood; a figure that does not exist on
        # one of them (a time that never comes) is the worst of all.
        missing = np.any(np.isnan(values) & stood, axis=2) | ~np.any(stood, axis=2)
        worst = np.where(stood, np.nan_to_num(values, nan=-np.inf), -np.inf).max(axis=2)
        figures[name] = np.where(missing, np.nan, worst)
    seeds = [
        [[plan.seeds[s] for s in range(k) if fell_r[i, j, s]] for j in range(n1)]
        for i in range(n0)
    ]
    return SweepResult(
        plan=plan,
        fell=np.any(fell_r, axis=2),
        fell_seeds=seeds,
        figures=figures,
        robot_steps=raw.robot_steps,
    )


def default_figure(plan: SweepPlan) -> str:
    """The figure a map shows unless told: position settling when the scenario moves to a
    position, pitch settling when it tracks a pitch or recovers a tilt, else the worst
    pitch (an equilibrium)."""
    swept = {a.name for a in plan.axes}
    s = plan.settings
    if s.x_ref is not None or "x_ref" in swept:
        return "position_settling_s"
    if s.pitch_ref_deg is not None or s.theta0_deg != 0.0 or "theta0" in swept:
        return "pitch_settling_s"
    return "max_abs_pitch_deg"


def figure_unit(name: str) -> str:
    """The unit of a per-cell figure."""
    return _UNITS[name]


def describe_plan(plan: SweepPlan) -> str:
    """What a sweep runs, in ``; ``-separated groups (as a scenario run's description)."""
    swept = [a.name for a in plan.axes if a.is_setting]
    text = describe_settings(plan.settings, plan.params, plan.seeds[0], swept)
    if len(plan.seeds) > 1:
        text = text.replace(
            f"seed {plan.seeds[0]}", f"seeds {plan.seeds[0]}-{plan.seeds[-1]} (worst)"
        )
    grid = " x ".join(
        f"{a.name} {a.values[0]:g} .. {a.values[-1]:g} ({len(a.values)})" for a in plan.axes
    )
    return f"{text}; grid {grid}"


def _json_value(v: float) -> float | None:
    return None if math.isnan(v) else float(v)


def sweep_json(result: SweepResult) -> dict[str, Any]:
    """The sweep as JSON values: what was run, the axes, and a row per cell."""
    plan = result.plan
    a0, a1 = plan.axes
    cells = []
    for i, v0 in enumerate(a0.values):
        for j, v1 in enumerate(a1.values):
            row: dict[str, Any] = {a0.name: v0, a1.name: v1}
            row["fell"] = bool(result.fell[i, j])
            row["fell_seeds"] = result.fell_seeds[i][j]
            for name in FIGURES:
                row[name] = _json_value(float(result.figures[name][i, j]))
            cells.append(row)
    return {
        "scenario": plan.scenario.name,
        "description": describe_plan(plan),
        "settings": settings_dict(plan.settings),
        "overrides": dict(plan.overrides),
        "seeds": list(plan.seeds),
        "axes": [{"name": a.name, "unit": a.unit, "values": list(a.values)} for a in plan.axes],
        "pitch_band_deg": PITCH_BAND_DEG,
        "position_band_m": POSITION_BAND_M,
        "cells_fell": int(result.fell.sum()),
        "robot_steps": result.robot_steps,
        "cells": cells,
    }
