"""A scenario run by many robots at once, and each robot's figures.

:func:`run_cells` runs one scenario for many *cells* (each its own parameter table,
settings and seed) on the batch runner (:class:`sim_robot.lockstep.Batch`): every robot
follows exactly the path :func:`sim_robot.scenarios.run_scenario` gives the same cell
(the same hold, the command at the release, the push, the same noise), so the sweep's
map and a single ``sim scenario`` run of one of its cells agree.

Each robot keeps a compact trace of its run (true pitch and position, the position
reference, one column per tick), from which :func:`cell_figures` computes the figures
of ``analysis.metrics.control_metrics`` on the plant's truth, with the same definitions:
times from the release (the first tick with the motors on), a 0.5 deg pitch band around
the final pitch target (the pitch reference in PITCH mode, else 0), a 2 cm position band
around the final position reference. A settling time is measured against the *final*
target, which is only known at the end; the trace is what makes it exact. Cells run in
blocks, so memory stays bounded however many there are.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

from sim_robot import modes
from sim_robot.errors import SettingError
from sim_robot.layout import M_FALLEN, M_PITCH
from sim_robot.lockstep import Batch
from sim_robot.params import RobotParams
from sim_robot.path_figures import path_metrics
from sim_robot.scenarios import ScenarioSettings, run_plan

PITCH_BAND_DEG: Final = 0.5
"""Pitch settling band (deg), as in ``analysis.metrics``."""
POSITION_BAND_M: Final = 0.02
"""Position settling band (m), as in ``analysis.metrics``."""

#: Bytes of trace per robot and tick (true pitch, true position, position reference).
TRACE_BYTES_PER_TICK: Final = 3 * 8
#: Trace memory of one block of robots.
BLOCK_TRACE_BYTES: Final = 256 * 2**20
#: Most robots in one block: enough to keep every core busy, few enough that a block of
#: short runs stays small and a long sweep reports its progress often.
BLOCK_ROBOTS_MAX: Final = 4096
#: Memory per robot of a block besides its trace: state and parameter records, the
#: parameter table, its figures, its noise generator.
ROBOT_BYTES: Final = 16 * 2**10


#: The figures of a robot's run beyond whether it engaged and fell (NaN: none).
FIGURES: Final = (
    "fell_after_s",
    "pitch_settling_s",
    "position_settling_s",
    "max_abs_pitch_deg",
    "max_abs_position_error_m",
    "final_position_error_m",
    "position_overshoot_m",
    "max_waypoint_miss_m",
    "cross_track_rms_m",
)
#: The figures only a scenario with a path has (NaN elsewhere).
PATH_FIGURES: Final = ("max_waypoint_miss_m", "cross_track_rms_m")


@dataclass(frozen=True)
class Cell:
    """One robot of a batch: the parameters in force, the scenario's settings, a seed."""

    params: RobotParams
    settings: ScenarioSettings
    seed: int


@dataclass(frozen=True)
class CellFigures:
    """The figures of every robot of :func:`run_cells`, arrays of shape (n,).

    Times in s from the release; NaN where a figure does not exist (a signal that never
    settles, a robot that never engaged or did not fall, the position in PITCH mode).
    """

    engaged: NDArray[np.bool_]
    """The motors engaged after the start-up hold (False: released beyond FS_TILT)."""
    fell: NDArray[np.bool_]
    fell_after_s: NDArray[np.float64]
    pitch_settling_s: NDArray[np.float64]
    position_settling_s: NDArray[np.float64]
    max_abs_pitch_deg: NDArray[np.float64]
    max_abs_position_error_m: NDArray[np.float64]
    final_position_error_m: NDArray[np.float64]
    position_overshoot_m: NDArray[np.float64]
    max_waypoint_miss_m: NDArray[np.float64]
    """A path's worst waypoint (:mod:`sim_robot.path_figures`, on the truth; NaN: no path)."""
    cross_track_rms_m: NDArray[np.float64]
    robot_steps: int
    """Robots x control ticks simulated."""


def trace_width(cell: Cell) -> int:
    """Ticks a cell's run takes: the start-up hold and the scenario's duration."""
    hold, total, _ = run_plan(cell.settings, cell.params)
    return hold + total


def block_size(width: int) -> int:
    """Robots per block for runs of ``width`` ticks (the trace of a block is bounded)."""
    by_trace = BLOCK_TRACE_BYTES // max(1, width * TRACE_BYTES_PER_TICK)
    return max(1, min(BLOCK_ROBOTS_MAX, by_trace))


def run_cells(cells: Sequence[Cell]) -> CellFigures:
    """Run every cell (one robot each) on the batch runner; their figures, in order."""
    if not cells:
        raise SettingError("no cells to run")
    width = max(trace_width(c) for c in cells)
    size = block_size(width)
    if any(c.settings.path for c in cells):
        # A path needs the mission follower between ticks: one lockstep robot at a time.
        parts = [_run_paths(cells)]
    else:
        parts = [_run_block(cells[i : i + size], width) for i in range(0, len(cells), size)]
    return CellFigures(
        **{
            name: np.concatenate([getattr(p, name) for p in parts])
            for name in CellFigures.__dataclass_fields__
            if name != "robot_steps"
        },
        robot_steps=sum(p.robot_steps for p in parts),
    )


def _run_block(cells: Sequence[Cell], width: int) -> CellFigures:
    plans = [run_plan(c.settings, c.params) for c in cells]
    batch = Batch(
        [c.params for c in cells],
        [c.seed for c in cells],
        theta0_rad=[math.radians(c.settings.theta0_deg) for c in cells],
        start="balance",
        trace_ticks=width,
    )
    hold = np.array([p[0] for p in plans], dtype=np.int64)
    total = np.array([p[1] for p in plans], dtype=np.int64)
    push = np.array([p[2] for p in plans], dtype=np.int64)
    batch.advance(hold)
    engaged = batch.st["release_tick"] >= 0
    for i, cell in enumerate(cells):
        if engaged[i]:
            _command(batch, i, cell)
    pushed = (push >= 0) & (push < total)
    first = np.where(pushed, push, total)
    # A robot released beyond FS_TILT never engages (run_scenario refuses it): it stays
    # where it fell.
    batch.advance(np.where(engaged, first, 0))
    for i, cell in enumerate(cells):
        if engaged[i] and pushed[i]:
            s = cell.settings
            _expect(modes.cmd_push(batch.state(i), s.push_force_n, s.push_duration_s))
    batch.advance(np.where(engaged, total - first, 0))
    return cell_figures(batch, np.where(engaged, hold + total, hold))


def _run_paths(cells: Sequence[Cell]) -> CellFigures:
    """Cells with a path, each run by :func:`sim_robot.scenarios.run_settings` (the
    follower the scenario runs) and measured with the same figures."""
    from sim_robot.scenarios import Scenario, run_settings

    n = len(cells)
    out = {name: np.full(n, math.nan) for name in FIGURES}
    engaged = np.zeros(n, dtype=np.bool_)
    fell = np.zeros(n, dtype=np.bool_)
    steps = 0
    for i, cell in enumerate(cells):
        scenario = Scenario("path", "", cell.settings)
        run = run_settings(scenario, cell.settings, cell.params, cell.seed)
        truth, state = run.telemetry["BALANCE_TRUTH"], run.telemetry["BALANCE_STATE"]
        m = truth["theta"].size
        steps += m
        release = round(run.release_time_s * cell.params.loop_rate_hz)
        fell_at = np.flatnonzero(state["mode"] == M_FALLEN)
        figures, engaged[i], fell[i] = robot_figures(
            cell.params,
            truth["theta"],
            truth["x"],
            state["x_ref"],
            release,
            int(fell_at[0]) if fell_at.size else -1,
            False,
            0.0,
        )
        for name, value in figures.items():
            out[name][i] = value
        if engaged[i]:
            k = release
            path = path_metrics(truth["north"][k:], truth["east"][k:], cell.settings.path)
            out["max_waypoint_miss_m"][i] = path.max_waypoint_miss_m
            out["cross_track_rms_m"][i] = path.cross_track_rms_m
    return CellFigures(engaged=engaged, fell=fell, robot_steps=steps, **out)


def _command(batch: Batch, i: int, cell: Cell) -> None:
    """The scenario's command at the release, as :func:`run_scenario` gives it."""
    s = cell.settings
    if s.sysid:
        _expect(modes.cmd_sysid(batch.state(i), cell.params, {}))
    elif s.pitch_ref_deg is not None:
        _expect(modes.cmd_pitch(batch.state(i), cell.params, s.pitch_ref_deg))
    elif s.x_ref is not None:
        _expect(modes.cmd_goto(batch.state(i), cell.params, s.x_ref, 0.0, not s.shaped))


def _expect(reply: tuple[bool, str]) -> None:
    ok, why = reply
    if not ok:
        raise SettingError(f"command refused: {why}")


def _settling(
    t: NDArray[np.float64], y: NDArray[np.float64], target: float, band: float
) -> float:
    """``analysis.metrics.settling_time`` on one robot's samples from the release (NaN: None)."""
    if t.size == 0:
        return math.nan
    outside = np.flatnonzero(np.abs(y - target) > band)
    if outside.size == 0:
        return 0.0
    last = int(outside[-1])
    if last == t.size - 1:
        return math.nan
    return float(t[last + 1] - t[0])


def robot_figures(
    params: RobotParams,
    th: NDArray[np.float64],
    x: NDArray[np.float64],
    x_ref: NDArray[np.float64],
    k0: int,
    fell_tick: int,
    in_pitch_mode: bool,
    th_ref: float,
) -> tuple[dict[str, float], bool, bool]:
    """One robot's figures from its true pitch ``th`` (rad), position ``x`` and position
    reference ``x_ref`` (m), one a tick from boot, shape (m,); released at tick ``k0``
    (-1: never), fallen at ``fell_tick`` (-1: not), ending in PITCH mode with pitch
    reference ``th_ref`` or not. Returns (figures, engaged, fell)."""
    out: dict[str, float] = {}
    m = th.size
    rate = params.loop_rate_hz
    # The telemetry clock: whole microseconds since boot.
    t = (np.arange(m, dtype=np.int64) * 1_000_000 // rate).astype(np.float64) * 1e-6
    fs_tilt = math.radians(params.fs_tilt_deg)
    beyond = np.abs(th) > fs_tilt
    fell = bool(np.any(beyond)) or fell_tick >= 0
    if k0 < 0 or k0 >= m:
        return out, False, fell
    ts, ths, xs, xrs = t[k0:], th[k0:], x[k0:], x_ref[k0:]
    down = np.flatnonzero(beyond[k0:])
    first_down = int(down[0]) + k0 if down.size else m
    if fell_tick >= 0:
        first_down = min(first_down, max(fell_tick, k0))
    if first_down < m:
        out["fell_after_s"] = t[first_down] - t[k0]
    pitch_target = th_ref if in_pitch_mode else 0.0
    x_target = float(xrs[-1])
    out["pitch_settling_s"] = _settling(ts, ths, pitch_target, math.radians(PITCH_BAND_DEG))
    if not in_pitch_mode:
        out["position_settling_s"] = _settling(ts, xs, x_target, POSITION_BAND_M)
    err = xs - xrs
    out["max_abs_pitch_deg"] = math.degrees(float(np.max(np.abs(ths))))
    out["max_abs_position_error_m"] = float(np.max(np.abs(err)))
    out["final_position_error_m"] = float(abs(err[-1]))
    start = float(xs[0])
    if abs(x_target - start) <= POSITION_BAND_M:
        out["position_overshoot_m"] = 0.0
    else:
        direction = 1.0 if x_target > start else -1.0
        out["position_overshoot_m"] = max(0.0, float(np.max(direction * (xs - x_target))))
    for name in ("fell_after_s", "pitch_settling_s", "position_settling_s"):
        # Times to the microsecond of the telemetry clock, rounded as the metrics round.
        if name in out and not math.isnan(out[name]):
            out[name] = round(float(out[name]), 6)
    return out, True, fell


def cell_figures(batch: Batch, n_ticks: NDArray[np.int64]) -> CellFigures:
    """The figures of every robot of ``batch`` from its trace of ``n_ticks[i]`` ticks."""
    n = len(batch)
    out = {name: np.full(n, math.nan) for name in FIGURES}
    engaged = np.zeros(n, dtype=np.bool_)
    fell = np.zeros(n, dtype=np.bool_)
    st = batch.st
    for i in range(n):
        m = int(n_ticks[i])
        th, x, x_ref = batch.trace[i, 0, :m], batch.trace[i, 1, :m], batch.trace[i, 2, :m]
        figures, engaged[i], fell[i] = robot_figures(
            batch.params[i],
            th,
            x,
            x_ref,
            int(st["release_tick"][i]),
            int(st["fell_tick"][i]),
            int(st["mode"][i]) == M_PITCH,
            float(st["th_ref"][i]),
        )
        for name, value in figures.items():
            out[name][i] = value
    return CellFigures(engaged=engaged, fell=fell, robot_steps=int(np.sum(n_ticks)), **out)
