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

import json
import math
import os
from collections import deque
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any, Final

import numpy as np

from protocol.errors import ParamError
from protocol.params import unknown_message
from sim_robot.errors import SettingError, SweepTooLargeError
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
    chirp_duration,
    describe_settings,
    figure8_path,
    get_scenario,
    override_settings,
    scenario_params,
    settings_dict,
)

#: Scenario settings an axis may sweep, with their units (``radius``: figure8's circles).
SETTING_AXES: Final = {"theta0": "deg", "x_ref": "m", "radius": "m"}

_UNITS: Final = {
    "fell_after_s": "s",
    "pitch_settling_s": "s",
    "position_settling_s": "s",
    "max_abs_pitch_deg": "deg",
    "max_abs_position_error_m": "m",
    "final_position_error_m": "m",
    "position_overshoot_m": "m",
    "max_waypoint_miss_m": "m",
    "cross_track_rms_m": "m",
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
    """A validated sweep: the scenario, its base settings, the axes; its cells on demand.

    The robots are numbered axis 0 outermost, then axis 1, then the seeds; a block of
    them is built when it runs (:meth:`cells`), so a large grid is never held whole.
    """

    scenario: Scenario
    settings: ScenarioSettings
    """The scenario's settings with the caller's changes (the axes aside)."""
    params: RobotParams
    """The base parameters (the caller's overrides; the axes aside)."""
    overrides: Mapping[str, float]
    axes: tuple[Axis, Axis]
    seeds: tuple[int, ...]
    width: int
    """Ticks of the longest run (the start-up hold and the duration)."""
    kept: tuple[Cell, ...] | None = None
    """Every robot's cell, kept from the check while they are few (else None)."""

    @property
    def shape(self) -> tuple[int, int]:
        """Values on axis 0 and on axis 1."""
        return len(self.axes[0].values), len(self.axes[1].values)

    @property
    def n_robots(self) -> int:
        """Cells x seeds."""
        n0, n1 = self.shape
        return n0 * n1 * len(self.seeds)

    def cells(self, start: int, stop: int) -> list[Cell]:
        """The robots ``start`` .. ``stop - 1`` in their order (validated by the plan)."""
        if self.kept is not None:
            return list(self.kept[start:stop])
        return list(_build_cells(self, start, stop))


def _build_cells(plan: SweepPlan, start: int, stop: int) -> Iterator[Cell]:
    k = len(plan.seeds)
    n1 = len(plan.axes[1].values)
    a0, a1 = plan.axes
    given = dict(plan.overrides)
    for c in range(start // k, -(-stop // k)):
        i, j = divmod(c, n1)
        settings, table = _cell(
            plan.scenario, plan.settings, given, ((a0, a0.values[i]), (a1, a1.values[j]))
        )
        for s in range(max(start - c * k, 0), min(stop - c * k, k)):
            yield Cell(table, settings, plan.seeds[s])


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


#: Bytes a sweep keeps per robot: its figures (two flags, seven floats) and their
#: reduction over the seeds.
KEPT_BYTES_PER_ROBOT: Final = 128
#: Bytes a sweep keeps per cell: the worst figures, the seeds that fell, the map as a
#: table line, a figure's image or a JSON row.
KEPT_BYTES_PER_CELL: Final = 512
#: Bytes of one robot's cell while its block runs (its parameter table and settings).
CELL_BYTES: Final = 2 * 2**10
#: Robots whose cells the check keeps for the run (beyond, each block builds its own).
KEEP_ROBOTS_MAX: Final = 16_384


def memory_needed(n_robots: int, width: int, n_cells: int | None = None) -> int:
    """Bytes a sweep of ``n_robots`` runs of ``width`` ticks over ``n_cells`` cells (default:
    one robot a cell) needs: what it keeps of every robot and cell, and one block running."""
    cells = n_robots if n_cells is None else n_cells
    block = min(n_robots, block_size(width))
    return (
        n_robots * KEPT_BYTES_PER_ROBOT
        + cells * KEPT_BYTES_PER_CELL
        + min(n_robots, KEEP_ROBOTS_MAX) * CELL_BYTES
        + block * (ROBOT_BYTES + CELL_BYTES + width * TRACE_BYTES_PER_TICK)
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
    progress: Callable[[int, int], None] | None = None,
) -> SweepPlan:
    """Validate a sweep of scenario ``name`` over two ``axes``, every cell of it.

    The keyword arguments are those of :func:`sim_robot.scenarios.run_scenario`; ``seeds``
    runs each cell with seeds ``seed`` .. ``seed + seeds - 1``. ``memory_bytes``: the
    memory the sweep may use (default: what the machine has available); a grid that needs
    more is refused before any cell is built (SweepTooLargeError). ``progress(done,
    total)`` is told of the cells checked. Raises UnknownScenarioError, SettingError,
    ParamError.
    """
    scenario = get_scenario(name)
    if len(axes) != 2:
        raise SettingError(f"a sweep takes two --grid axes, not {len(axes)}")
    if axes[0].name == axes[1].name:
        raise SettingError(f"both axes sweep {axes[0].name}: give two different names")
    if seeds < 1 or seed < 0:
        raise SettingError(f"seeds {seeds} from {seed}: need at least one seed, from 0")
    given = {k.upper(): float(v) for k, v in (overrides or {}).items()}
    fixed = {"theta0": theta0_deg, "x_ref": x_ref, "radius": None}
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
    if duration is None:
        base = chirp_duration(base, params)  # the chirp of the SID_ values set, not swept
    n0, n1 = len(axes[0].values), len(axes[1].values)
    n_robots = n0 * n1 * seeds
    # The longest run is at a corner (loop rate and hold enter linearly).
    corners = [
        _cell(scenario, base, given, ((axes[0], v0), (axes[1], v1)))
        for v0 in (axes[0].values[0], axes[0].values[-1])
        for v1 in (axes[1].values[0], axes[1].values[-1])
    ]
    width = max(trace_width(Cell(table, settings, seed)) for settings, table in corners)
    need = memory_needed(n_robots, width, n0 * n1)
    have = available_memory() if memory_bytes is None else memory_bytes
    if need > have:
        raise SweepTooLargeError(
            f"a {n0:,} x {n1:,} grid ({n0 * n1:,} cells x {seeds} seed(s)) needs about"
            f" {need / 2**30:.1f} GiB of memory; this machine has {have / 2**30:.1f} GiB"
            " available: use a smaller grid or fewer seeds"
        )
    plan = SweepPlan(
        scenario=scenario,
        settings=base,
        params=params,
        overrides=given,
        axes=(axes[0], axes[1]),
        seeds=tuple(range(seed, seed + seeds)),
        width=width,
    )
    # Every cell is built once before anything runs, so that a contradiction anywhere in
    # the grid is found first; they are kept for the run while they are few.
    keep = n_robots <= KEEP_ROBOTS_MAX
    kept: list[Cell] = []
    step = max(seeds, block_size(width) // seeds * seeds)
    for start in range(0, n_robots, step):
        stop = min(start + step, n_robots)
        block = _build_cells(plan, start, stop)
        if keep:
            kept.extend(block)
        else:
            deque(block, maxlen=0)
        if progress is not None:
            progress(stop // seeds, n0 * n1)
    return replace(plan, kept=tuple(kept)) if keep else plan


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
        elif axis.name == "radius":
            if scenario.name != "figure8":
                raise SettingError(f"radius sweeps figure8's circles, not {scenario.name}")
            if not 0.2 <= value <= 20.0:
                raise SettingError(f"radius {value:g} m must be within 0.2 .. 20")
            settings = replace(settings, path=figure8_path(value))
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


def run_sweep(
    plan: SweepPlan,
    progress: Callable[[int, int], None] | None = None,
    run_block: Callable[[list[Cell]], CellFigures] = run_cells,
) -> SweepResult:
    """Run every cell of ``plan`` on the batch runner, a block of robots at a time.

    Of each block only its robots' figures are kept (its traces go with it), so memory
    stays bounded by one block however large the grid. ``progress(done, total)`` is told
    of the robots run after each block. ``run_block`` runs a block (the batch runner on
    every core here, or a Dask cluster's workers: the same figures).
    """
    n = plan.n_robots
    flags = {name: np.zeros(n, dtype=np.bool_) for name in ("engaged", "fell")}
    values = {name: np.full(n, math.nan) for name in FIGURES}
    steps = 0
    size = block_size(plan.width)
    if progress is not None:
        progress(0, n)
    for start in range(0, n, size):
        stop = min(start + size, n)
        part = run_block(plan.cells(start, stop))
        for name, column in (flags | values).items():
            column[start:stop] = getattr(part, name)
        steps += part.robot_steps
        if progress is not None:
            progress(stop, n)
    raw = CellFigures(
        engaged=flags["engaged"], fell=flags["fell"], robot_steps=steps, **values
    )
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
    """The figure a map shows unless told: the worst waypoint on a path, position
    settling when the scenario moves to a position, pitch settling when it tracks a
    pitch or recovers a tilt, else the worst pitch (an equilibrium)."""
    swept = {a.name for a in plan.axes}
    s = plan.settings
    if s.path:
        return "max_waypoint_miss_m"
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


def _json_head(result: SweepResult) -> dict[str, Any]:
    plan = result.plan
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
    }


def _json_rows(result: SweepResult) -> Iterator[dict[str, Any]]:
    a0, a1 = result.plan.axes
    for i, v0 in enumerate(a0.values):
        for j, v1 in enumerate(a1.values):
            row: dict[str, Any] = {a0.name: v0, a1.name: v1}
            row["fell"] = bool(result.fell[i, j])
            row["fell_seeds"] = result.fell_seeds[i][j]
            for name in FIGURES:
                row[name] = _json_value(float(result.figures[name][i, j]))
            yield row


def sweep_json(result: SweepResult) -> dict[str, Any]:
    """The sweep as JSON values: what was run, the axes, and a row per cell."""
    return {**_json_head(result), "cells": list(_json_rows(result))}


def sweep_json_text(result: SweepResult, rows_per_chunk: int = 1024) -> Iterator[str]:
    """``json.dumps(sweep_json(result), indent=2)`` in pieces, a few rows at a time, so
    that a large grid's JSON is never held whole."""
    head = json.dumps({**_json_head(result), "cells": []}, indent=2)
    empty = "[]\n}"
    if not head.endswith(empty):  # pragma: no cover - json's own layout
        raise AssertionError("unexpected JSON layout")
    piece = [head[: -len(empty)] + "["]
    for n, row in enumerate(_json_rows(result)):
        text = json.dumps(row, indent=2).replace("\n", "\n    ")
        piece.append(("\n    " if n == 0 else ",\n    ") + text)
        if len(piece) >= rows_per_chunk:
            yield "".join(piece)
            piece = []
    piece.append("\n  ]\n}")
    yield "".join(piece)
