"""`sim tune-controller`: balance and position gains for an identified plant, robust
over its uncertainty.

The plant is the identified one (a `log identify` .parm: its values and its 95 % box);
a parameter the log could not pin down must be given (``fixed``), or the tuning stops
(:class:`~analysis.errors.MissingDataError` naming it). The gains tuned are the balance
law's (BAL_K1, BAL_K2, BAL_C1) and the speed-aware cascade's (POS_SPD_KP, POS_X_KP,
POS_BRAKE; POS_MODE 2). A candidate runs fig17 (a shaped move to 0.8 m on the DC motors,
with sensor noise; the motors' torque and speed limits are the plant's) at every corner
of the box and at its centre; its score is the worst corner's position settling time
plus :data:`OVERSHOOT_WEIGHT_S_PER_M` times its overshoot, and a candidate that falls at
any corner, never settles, or overshoots by more than :data:`OVERSHOOT_MAX_M` anywhere is
out. The search is a cross-entropy method in log space around the current gains
(seeded), each generation's runs at once on the batch runner or on Dask.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any, Final

import numpy as np

from analysis.errors import BadValueError, MissingDataError
from analysis.identify.report import Box
from analysis.simulations import CellRunner
from protocol.errors import ParamError
from protocol.params import from_values, to_values
from sim_robot.params import PARAM_SPECS, RobotParams
from sim_robot.position_design import position_design
from sim_robot.scenario_batch import Cell, CellFigures
from sim_robot.scenarios import get_scenario, scenario_params

GAINS: Final = ("BAL_K1", "BAL_K2", "BAL_C1", "POS_SPD_KP", "POS_X_KP", "POS_BRAKE")
SCENARIO: Final = "fig17"
OVERSHOOT_MAX_M: Final = 0.1
OVERSHOOT_WEIGHT_S_PER_M: Final = 20.0
#: How far from the current gains the search goes (a factor either way).
SPAN: Final = 4.0
_SPECS: Final = {s.name: s for s in PARAM_SPECS}


@dataclass(frozen=True)
class Scored:
    """A set of gains and its figures over the box (worst corner)."""

    gains: dict[str, float]
    score: float
    """Worst corner's settling time + weight x overshoot (s); inf: out."""
    fell_corners: int
    settling_s: float
    """Worst corner's position settling time (s; inf: a corner never settles)."""
    overshoot_m: float
    pitch_settling_s: float
    max_abs_pitch_deg: float

    def as_dict(self) -> dict[str, Any]:
        return {
            "gains": self.gains,
            "score_s": self.score,
            "fell_corners": self.fell_corners,
            "worst_position_settling_s": self.settling_s,
            "worst_overshoot_m": self.overshoot_m,
            "worst_pitch_settling_s": self.pitch_settling_s,
            "worst_max_abs_pitch_deg": self.max_abs_pitch_deg,
        }


@dataclass(frozen=True)
class Tuning:
    """The answer of :func:`tune_controller`."""

    plant: dict[str, float]
    """The plant at the box's centre (MAVLink names)."""
    corners: list[dict[str, float]]
    model: dict[str, float]
    """The controller's model the gains were tuned with (MDL_*; empty: the robot's own)."""
    current: Scored
    tuned: Scored
    simulations: int
    robot_steps: int
    seconds: float

    def parm(self) -> str:
        lines = [
            "# sim tune-controller: gains robust over the identified 95 % box",
            f"# worst corner: settles in {self.tuned.settling_s:.3g} s"
            f" (current gains {self.current.settling_s:.3g} s), overshoot"
            f" {self.tuned.overshoot_m * 100:.2g} cm",
        ]
        lines += [f"{k:<16} {v:.6g}" for k, v in self.tuned.gains.items()]
        lines += [f"{k:<16} {v:.6g}" for k, v in self.model.items()]
        return "\n".join(lines) + "\n"

    def as_dict(self) -> dict[str, Any]:
        return {
            "plant": self.plant,
            "corners": self.corners,
            "model": self.model,
            "current": self.current.as_dict(),
            "tuned": self.tuned.as_dict(),
            "simulations": self.simulations,
            "robot_steps": self.robot_steps,
            "seconds": self.seconds,
        }


def plant_box(
    values: Mapping[str, float], box: Box, fixed: Mapping[str, float]
) -> tuple[dict[str, float], list[dict[str, float]]]:
    """The plant's centre values and the corners of its box (MAVLink names): the .parm's
    values, each boxed parameter at the ends of its interval, ``fixed`` ones as given.
    MissingDataError when a parameter the log could not pin down is not ``fixed``."""
    missing = [n for n in box.unpinned if n not in fixed]
    if missing:
        which = ", ".join(
            f"{n} (95 %: {box.unpinned[n][0]:.4g} .. {box.unpinned[n][1]:.4g})" for n in missing
        )
        raise MissingDataError(
            f"the log could not pin down {which}: give it with --fix NAME=VALUE (measured),"
            " or identify again with what a scale or a ruler measures given (`log identify"
            " --fix SIM_MB=KG ...`), to tune over a box that holds the robot"
        )
    unknown = sorted(n for n in [*values, *fixed] if n not in _SPECS)
    if unknown:
        raise BadValueError(f"{', '.join(unknown)}: no such parameter of the plant")
    centre = dict(values)
    centre.update(fixed)
    ranged = {n: r for n, r in box.ranges.items() if n not in fixed and r[1] > r[0]}
    corners = []
    for ends in itertools.product(*[(lo, hi) for lo, hi in ranged.values()]):
        c = dict(centre)
        c.update(dict(zip(ranged, ends, strict=True)))
        corners.append(c)
    return centre, corners


def current_gains(params: RobotParams) -> dict[str, float]:
    """The gains in force, the speed-aware loop's automatic ones (0) as their values."""
    d = position_design(params)
    v = to_values(params)
    return {
        "BAL_K1": v["BAL_K1"],
        "BAL_K2": v["BAL_K2"],
        "BAL_C1": v["BAL_C1"],
        "POS_SPD_KP": math.degrees(d.speed_kp_rad_s_m),
        "POS_X_KP": d.position_kp_1_s,
        "POS_BRAKE": d.brake_m_s2,
    }


def tune_controller(
    values: Mapping[str, float],
    box: Box,
    *,
    fixed: Mapping[str, float] | None = None,
    base: Mapping[str, float] | None = None,
    generations: int = 6,
    population: int = 24,
    seed: int = 0,
    scheduler: str | None = None,
    workers: int | None = None,
    local: bool | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Tuning:
    """Tune the gains (see the module docstring). ``values``: the .parm's values;
    ``box``: its 95 % box; ``fixed``: values for what the log could not pin down;
    ``base``: other parameters in force (the robot's: its model, its current gains).
    Runs in this process unless ``scheduler`` or ``local=False`` (a Dask LocalCluster)."""
    import time

    started = time.perf_counter()
    centre, corners = plant_box(values, box, fixed or {})
    plants = [centre, *corners]
    settings = get_scenario(SCENARIO).settings
    try:
        robots = [scenario_params(settings, {**(base or {}), **p}) for p in plants]
    except ParamError as exc:
        raise BadValueError(str(exc)) from None
    start = current_gains(robots[0])
    lo = np.array([max(_SPECS[g].minimum, start[g] / SPAN, 1e-3) for g in GAINS])
    hi = np.array([min(_SPECS[g].maximum, start[g] * SPAN) for g in GAINS])
    rng = np.random.default_rng(seed)
    mean = np.log(np.clip([start[g] for g in GAINS], lo, hi))
    sd = np.full(len(GAINS), 0.5)
    n_elite = max(2, population // 4)
    sims = 0
    steps = 0
    use_local = scheduler is None if local is None else local
    total = generations + 1
    with CellRunner(scheduler=scheduler, workers=workers, local=use_local) as runner:

        def score(sets: Sequence[dict[str, float]]) -> list[Scored]:
            nonlocal sims, steps
            cells = [Cell(_with_gains(r, g), settings, seed) for g in sets for r in robots]
            figs = runner.run(cells)
            sims += len(cells)
            steps += figs.robot_steps
            return [_scored(g, figs, i * len(robots), len(robots)) for i, g in enumerate(sets)]

        current = score([start])[0]
        best = current
        if progress is not None:
            progress(1, total)
        for gen in range(generations):
            z = mean + sd * rng.standard_normal((population, len(GAINS)))
            z = np.clip(z, np.log(lo), np.log(hi))
            sets = [dict(zip(GAINS, np.exp(row).tolist(), strict=True)) for row in z]
            if gen == 0:
                sets[0] = dict(start)
            scored = score(sets)
            order = np.argsort([s.score for s in scored])
            ok = [i for i in order if math.isfinite(scored[i].score)]
            if ok and scored[ok[0]].score < best.score:
                best = scored[ok[0]]
            elite = z[ok[:n_elite]] if len(ok) >= 2 else z[order[:n_elite]]
            mean = elite.mean(axis=0)
            sd = np.maximum(0.7 * sd + 0.3 * elite.std(axis=0), 0.03)
            if progress is not None:
                progress(gen + 2, total)
    return Tuning(
        plant=centre,
        corners=corners,
        model={k: float(v) for k, v in (base or {}).items() if k.startswith("MDL_")},
        current=current,
        tuned=best,
        simulations=sims,
        robot_steps=steps,
        seconds=time.perf_counter() - started,
    )


def _with_gains(params: RobotParams, gains: Mapping[str, float]) -> RobotParams:
    # As the .parm writes them: the gains a robot is given are these.
    return from_values(RobotParams, {k: float(f"{v:.6g}") for k, v in gains.items()}, base=params)


def _scored(gains: dict[str, float], figs: CellFigures, i0: int, n: int) -> Scored:
    sl = slice(i0, i0 + n)
    fell = figs.fell[sl] | ~figs.engaged[sl]
    settle = np.where(np.isnan(figs.position_settling_s[sl]), np.inf, figs.position_settling_s[sl])
    over = np.nan_to_num(figs.position_overshoot_m[sl], nan=np.inf)
    pitch = np.where(np.isnan(figs.pitch_settling_s[sl]), np.inf, figs.pitch_settling_s[sl])
    worst_settle = float(settle.max())
    worst_over = float(over.max())
    out = bool(fell.any()) or worst_over > OVERSHOOT_MAX_M or not math.isfinite(worst_settle)
    score = math.inf if out else float(np.max(settle + OVERSHOOT_WEIGHT_S_PER_M * over))
    return Scored(
        gains=dict(gains),
        score=score,
        fell_corners=int(fell.sum()),
        settling_s=worst_settle,
        overshoot_m=worst_over,
        pitch_settling_s=float(pitch.max()),
        max_abs_pitch_deg=float(np.nanmax(figs.max_abs_pitch_deg[sl])),
    )


def describe(t: Tuning) -> list[str]:
    """The tuning as text lines: the gains, then the worst corner's figures."""
    lines = [
        f"{SCENARIO} on the identified plant at {len(t.corners)} corners of its 95 % box and"
        f" its centre: {t.simulations} simulations ({t.robot_steps:,} robot-steps) in"
        f" {t.seconds:.1f} s"
    ]
    rows = [["", "current", "tuned"]]
    for g in GAINS:
        rows.append([g, f"{t.current.gains[g]:.4g}", f"{t.tuned.gains[g]:.4g}"])
    for label, of in (
        ("worst position settling [s]", lambda s: s.settling_s),
        ("worst overshoot [cm]", lambda s: s.overshoot_m * 100),
        ("worst pitch settling [s]", lambda s: s.pitch_settling_s),
        ("worst max |pitch| [deg]", lambda s: s.max_abs_pitch_deg),
        ("corners fallen", lambda s: float(s.fell_corners)),
    ):
        rows.append([label, f"{of(t.current):.4g}", f"{of(t.tuned):.4g}"])
    widths = [max(len(r[i]) for r in rows) for i in range(3)]
    lines += [
        "  " + "  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows
    ]
    if t.tuned is t.current or t.tuned.gains == t.current.gains:
        lines.append("no gains found that do better than the current ones over the whole box")
    return lines


__all__ = ["GAINS", "Scored", "Tuning", "describe", "plant_box", "replace", "tune_controller"]
