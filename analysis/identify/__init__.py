"""`log identify`: the plant's physical parameters from logs, with a report card.

The fit (:mod:`analysis.identify.fit`) runs the simulator's own plant over short windows
of each log under the logged torques (:mod:`analysis.identify.shooting`) and adjusts the
parameters asked for (``fit``; the others as logged, or as given in ``fixed``) until the
predicted sensors match the logged ones. The report card
(:mod:`analysis.identify.report`) gives the estimates with 95 % intervals, the
correlations, what the log cannot pin down and why, and a validation: the held-out end
of the first log (its last quarter of balancing, never seen by the fit) replayed in
closed loop through the identified plant (:mod:`analysis.whatif.replay`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from analysis.errors import BadValueError, MissingDataError
from analysis.identify import report
from analysis.identify.data import IdentData, read_ident_data
from analysis.identify.fit import (
    CHANNELS,
    HOLDOUT,
    LINEAR,
    Fit,
    build,
    holdout_start_s,
    solve,
)
from analysis.identify.report import Combination, Estimate, Validation
from protocol.log.reader import Progress
from protocol.params import to_values
from sim_robot.params import PARAM_SPECS, RobotParams

#: Parameters a fit may adjust: the plant's (those this plant declares).
FITTABLE: Final = tuple(
    n
    for n in (
        "SIM_MB", "SIM_L", "SIM_MW", "SIM_R", "SIM_JB", "SIM_FRIC_V", "SIM_FRIC_C",
        "SIM_IMU_PITCH", "SIM_IMU_H", "MOT_KT", "MOT_RA", "MOT_IMAX",
    )
    if n in {s.name for s in PARAM_SPECS}
)  # fmt: skip
#: What is fitted unless asked otherwise.
DEFAULT_FIT: Final = tuple(n for n in FITTABLE if n not in ("SIM_IMU_H",))
#: The motors' constants of the fit (fitted apart: :mod:`analysis.identify.motors`).
MOTOR_FIT: Final = tuple(n for n in FITTABLE if n.startswith("MOT_"))
_SPECS: Final = {s.name: s for s in PARAM_SPECS}

__all__ = ["DEFAULT_FIT", "FITTABLE", "Identification", "describe", "identify"]


@dataclass(frozen=True)
class Identification:
    """The answer of :func:`identify`."""

    paths: tuple[str, ...]
    estimates: list[Estimate]
    fixed: dict[str, float]
    correlation: NDArray[np.float64]
    determined: list[Combination]
    undetermined: list[Combination]
    physical: list[report.Derived]
    """The combinations a balancing body determines (M_b L, J_B + M_b L^2, M_b + 3 M_w)."""
    reasons: list[str]
    excitation: dict[str, float]
    validation: Validation | None
    validated: bool
    """Validation was asked for (``validation`` None then: the log cannot be replayed)."""
    fit: Fit
    seconds: float
    """Wall time of the identification (reading aside)."""

    @property
    def names(self) -> list[str]:
        return [e.name for e in self.estimates]

    @property
    def flagged(self) -> list[Estimate]:
        return [e for e in self.estimates if not e.pinned]

    def values(self) -> dict[str, float]:
        """The .parm's values: each pinned estimate and fixed value as SIM_ and as its
        MDL_ counterpart (a parameter the log could not pin down is left out)."""
        out: dict[str, float] = {}
        pinned = {e.name: e.value for e in self.estimates if e.pinned}
        for name, v in {**pinned, **self.fixed}.items():
            out[name] = v
            m = model_name(name)
            if m is not None:
                out[m] = v
        return out

    def parm(self) -> str:
        """The .parm file: the values, then the 95 % box as comments (`sim tune-controller`
        reads them back)."""
        lines = [f"# log identify {' '.join(Path(p).name for p in self.paths)}"]
        for e in self.flagged:
            lines.append(f"# {e.name} not pinned down by the log: left out (give it with --fix)")
        for name, value in self.values().items():
            lines.append(f"{name:<16} {value:.6g}")
        lines += report.box_lines(self.estimates)
        for name, v in self.fixed.items():
            lines.append(f"# box {name} {v:.6g} {v:.6g}")
        return "\n".join(lines) + "\n"

    def as_dict(self) -> dict[str, Any]:
        return {
            "logs": list(self.paths),
            "estimates": {e.name: e.as_dict() for e in self.estimates},
            "fixed": self.fixed,
            "correlation": {
                a: {b: float(self.correlation[i, j]) for j, b in enumerate(self.names)}
                for i, a in enumerate(self.names)
            },
            "determined": [c.as_dict() for c in self.determined],
            "physical": {d.name: d.as_dict() for d in self.physical},
            "undetermined": [c.as_dict() for c in self.undetermined],
            "not_pinned_down": [e.name for e in self.flagged],
            "reasons": self.reasons,
            "excitation": self.excitation,
            "noise": dict(zip(CHANNELS, self.fit.sigma.tolist(), strict=True)),
            "samples": self.fit.samples,
            "windows": self.fit.problem.n_windows,
            "seconds": self.seconds,
            "validation": None if self.validation is None else self.validation.as_dict(),
            "fell_s": {d.path: d.fell_s for d in self.fit.problem.data if d.fell_s is not None},
            "values": self.values(),
        }


def model_name(name: str) -> str | None:
    """The controller's model counterpart (``MDL_*``) of plant parameter ``name``."""
    m = "MDL_" + name.removeprefix("SIM_")
    return m if m in _SPECS else None


def parse_fit(text: Sequence[str] | None) -> tuple[str, ...]:
    """The ``--fit`` names (comma-separated, repeatable), each one of :data:`FITTABLE`."""
    if not text:
        return DEFAULT_FIT
    names: list[str] = []
    for part in text:
        for raw in part.split(","):
            name = raw.strip().upper()
            if not name:
                continue
            if name not in FITTABLE:
                raise BadValueError(
                    f"--fit {name}: not a plant parameter this fit adjusts; choose from"
                    f" {', '.join(FITTABLE)}"
                )
            if name not in names:
                names.append(name)
    if not names:
        raise BadValueError("--fit: no parameter named")
    return tuple(names)


def identify(
    paths: Sequence[str | Path],
    *,
    fit: Sequence[str] = DEFAULT_FIT,
    fixed: Mapping[str, float] | None = None,
    validate: bool = True,
    progress: Progress | None = None,
) -> Identification:
    """Identify the plant from the logs at ``paths`` (see the module docstring).

    ``fit``: the parameters adjusted (:data:`FITTABLE`); ``fixed``: MAVLink name ->
    value, held (a fixed parameter is not fitted). Raises MissingDataError for a log
    without what identification needs, BadValueError for a bad name or value.
    """
    if not paths:
        raise BadValueError("give at least one log")
    fixed = {k.upper(): float(v) for k, v in (fixed or {}).items()}
    for name, v in fixed.items():
        spec = _SPECS.get(name)
        if spec is None:
            raise BadValueError(f"--fix {name}: no such parameter; see `sim params`")
        if not (math.isfinite(v) and spec.minimum <= v <= spec.maximum):
            raise BadValueError(f"--fix {name}={v:g}: outside {spec.describe_range()}")
    names = tuple(n for n in fit if n not in fixed and n not in MOTOR_FIT)
    motor_names = tuple(n for n in fit if n not in fixed and n in MOTOR_FIT)
    if not names and not motor_names:
        raise BadValueError("nothing to fit: every parameter asked for is fixed")
    if not names:
        raise BadValueError("fit at least one plant parameter besides the motors' constants")
    data = [read_ident_data(p, progress=progress) for p in paths]
    started = time.perf_counter()
    from analysis.identify.motors import MIN_CLIPPED, clipped_rows, fit_motors, has_demand

    # Where the motors reached their limits, the plant is driven by the controller's
    # demand through the motors' model: the torque a clipped motor gives changes within
    # a period with the wheel's speed, which the logged mean torque held over the period
    # does not follow (a bias of percents). Their constants, when fitted, start from a
    # fit of the clipped torques alone.
    notes: list[str] = []
    motors = None
    if motor_names:
        if not has_demand(data):
            notes.append(
                "the motors' constants: the log has no torque demand (BALANCE_STATE"
                " torque_demand_left/right), so where the motors clipped it cannot be seen"
            )
        else:
            motors = fit_motors(data, motor_names, {**data[0].params, **fixed})
            if motors is None:
                notes.append(
                    f"the motors' constants: the demand was clipped on {clipped_rows(data)}"
                    f" ticks (fewer than {MIN_CLIPPED}): the log never drove the motors into"
                    " their limits (a larger chirp, a faster move); they are left as logged"
                )
    joint = motors is not None or (
        has_demand(data) and clipped_rows(data) >= MIN_CLIPPED and first_motor_model(data)
    )
    if motors is not None:
        # The motors' constants with the plant's, from the motion itself: the plant
        # simulated under the demand through the motors, starting them from the torque
        # fit, over the training windows and every window in which a motor clipped (the
        # torque fit's speed within a period is only reconstructed; here it is the
        # plant's own, and the constants' intervals hold the plant's uncertainty).
        problem = build(
            data, (*names, *motors.names), fixed, demand=True, start=motors.values,
            clipped_too=True,
        )  # fmt: skip
    else:
        problem = build(data, names, fixed, demand=joint)
    result = solve(problem)
    first = data[0]
    ranges = {n: (_SPECS[n].minimum, _SPECS[n].maximum) for n in names}
    model: dict[str, tuple[str, float] | None] = {}
    for n in names:
        m = model_name(n)
        model[n] = None if m is None else (m, float(first.params.get(m, _SPECS[m].default)))
    plant_logged = _truth_values(first) if first.source == "sim_robot" else {}
    if first.source == "sim_robot":
        plant_logged.update({n: float(first.params[n]) for n in MOTOR_FIT if n in first.params})
    truth: dict[str, float | None] = {n: plant_logged.get(n) for n in names}
    scales = {n: LINEAR.get(n) for n in names}
    rows = report.estimates(names, result.values, result.cov_u, scales, ranges, model, truth)
    if motors is not None:
        m_ranges = {n: (_SPECS[n].minimum, _SPECS[n].maximum) for n in motors.names}
        m_truth: dict[str, float | None] = {}
        if first.source == "sim_robot":
            m_truth = {n: first.params.get(n) for n in motors.names}
        # The motion's answer (the torque fit was its start), its block of the joint
        # covariance.
        k = [problem.fit.index(n) for n in motors.names]
        motors = replace(
            motors,
            values={n: result.values[n] for n in motors.names},
            cov_u=result.cov_u[np.ix_(k, k)],
        )
        rows += report.estimates(
            list(motors.names),
            motors.values,
            motors.cov_u,
            {n: None for n in motors.names},
            m_ranges,
            {n: None for n in motors.names},
            m_truth,
        )
    flagged = [e for e in rows if not e.pinned]
    fitted = list(problem.fit)  # the plant's, then the motors' when fitted with it
    good, bad = report.combinations(
        fitted,
        result.info_u,
        [e.name for e in flagged],
        [n for n in fitted if n not in LINEAR],
    )
    exc = excitation(data)
    why = report.reasons(flagged, len(flagged) == len(rows), exc) + notes
    validation = validate_holdout(first, result.plant, fixed) if validate else None
    return Identification(
        paths=tuple(str(p) for p in paths),
        estimates=rows,
        fixed=fixed,
        correlation=report.correlations(result.cov_u),
        determined=good,
        undetermined=bad,
        physical=report.derived(
            fitted,
            result.values,
            result.info_u,
            [n for n in fitted if n not in LINEAR],
            _truth_values(first) if first.source == "sim_robot" else None,
        ),
        reasons=why,
        excitation=exc,
        validation=validation,
        validated=validate,
        fit=result,
        seconds=time.perf_counter() - started,
    )


def first_motor_model(data: Sequence[IdentData]) -> bool:
    """Whether the first log's robot ran its DC motors' model (MOT_MODEL 1)."""
    return float(data[0].params.get("MOT_MODEL", 1.0)) > 0.5


def _truth_values(data: IdentData) -> dict[str, float]:
    """A simulator's log's plant (its SIM_ values), the body's inertia as the plant has it
    (0: the rod's)."""
    v = {k: float(x) for k, x in data.params.items() if k.startswith("SIM_")}
    if v.get("SIM_JB", 0.0) <= 0.0 and "SIM_MB" in v and "SIM_L" in v:
        v["SIM_JB"] = v["SIM_MB"] * v["SIM_L"] ** 2 / 3.0
    return v


def _clipped(data: Sequence[IdentData]) -> int:
    from analysis.identify.motors import clipped_rows

    return clipped_rows(data)


def excitation(data: Sequence[IdentData]) -> dict[str, float]:
    """How much the logs move the plant: pitch rate and torque RMS where it is free."""
    rate = np.concatenate([d.gyro_rad_s[d.free] - d.bias_rad_s[d.free] for d in data])
    tq = np.concatenate([(d.tq_l_nm + d.tq_r_nm)[d.free] for d in data])
    secs = sum(float(np.count_nonzero(d.free)) * d.dt_s for d in data)
    return {
        "motor_clipped_ticks": float(_clipped(data)),
        "pitch_rate_rms_deg_s": float(np.degrees(np.sqrt(np.mean(rate**2)))) if rate.size else 0.0,
        "torque_rms_nm": float(np.sqrt(np.mean(tq**2))) if tq.size else 0.0,
        "seconds": secs,
    }


def validate_holdout(
    data: IdentData, plant: RobotParams, fixed: Mapping[str, float]
) -> Validation | None:
    """The held-out end of ``data`` replayed through the identified ``plant`` and through
    the controller's model of it; None when the log cannot be replayed (it never
    balances under a reference after its last gap)."""
    from analysis.load import load_log
    from analysis.whatif.replay import params_with, replay, session_inputs

    log = load_log(data.path, ("BALANCE_STATE",))
    tel = log.telemetry()
    logged = params_with(data.params)
    try:
        inputs = session_inputs(tel, logged)
    except MissingDataError:
        return None
    plant_values = {k: v for k, v in to_values(plant).items() if k.startswith("SIM_")}
    plant_values.pop("SIM_NOISE", None)
    mdl = {}
    for spec in PARAM_SPECS:
        if spec.name.startswith("SIM_") and model_name(spec.name) is not None:
            mdl[spec.name] = to_values(logged)[model_name(spec.name) or ""]
    seed = int(log.info.get("seed", "0")) if log.info.get("seed", "0").isdigit() else 0
    runs = {
        "identified": replay(inputs, params_with(data.params, plant_values), seed),
        "model": replay(inputs, params_with(data.params, mdl, fixed), seed),
    }
    # The log's rows the replay covers (from boot, or from where it joins the session).
    state = {k: np.asarray(v)[inputs.first_row :] for k, v in tel["BALANCE_STATE"].items()}
    t = np.asarray(state["time_usec"], dtype=np.float64) * 1e-6
    start = holdout_start_s(data, HOLDOUT)
    on = np.zeros(t.shape, dtype=bool)
    free_t = data.time_s[data.free]
    free_t = free_t[(free_t >= t[0]) & (free_t <= t[-1])]
    on[np.searchsorted(t, free_t)] = True
    use = on & (t >= start)
    if not use.any():
        return None
    lp = np.asarray(state["pitch"], dtype=np.float64)
    lx = np.asarray(state["x"], dtype=np.float64)
    rms_p, rms_x, pred = {}, {}, {}
    for name, run in runs.items():
        rp = run["BALANCE_STATE"]["pitch"]
        rx = run["BALANCE_STATE"]["x"]
        rms_p[name] = float(np.degrees(np.sqrt(np.mean((rp - lp)[use] ** 2))))
        rms_x[name] = float(np.sqrt(np.mean((rx - lx)[use] ** 2)))
        pred[name] = {"pitch": rp[use], "x": rx[use]}
    return Validation(
        start_s=float(t[use][0]),
        end_s=float(t[use][-1]),
        rms_pitch_deg=rms_p,
        rms_position_m=rms_x,
        time_s=t[use],
        logged={"pitch": lp[use], "x": lx[use]},
        predicted=pred,
    )


def describe(result: Identification) -> list[str]:
    """The report card as text lines."""
    lines = [
        f"{', '.join(result.paths)}: {result.fit.samples} samples in"
        f" {result.fit.problem.n_windows} windows of"
        f" {result.fit.problem.length * result.fit.problem.data[0].dt_s:g} s,"
        f" fitted in {result.seconds:.1f} s"
    ]
    for d in result.fit.problem.data:
        if d.fell_s is not None:
            lines.append(
                f"{Path(d.path).name}: the robot fell at {d.fell_s:.2f} s; only the rows"
                " where it balanced under the motors are used"
            )
    have_truth = any(e.logged is not None for e in result.estimates)
    head = ["parameter", "model", "estimate", "95 % interval", "+-", "pinned"]
    if have_truth:
        head.append("plant (log)")
    cells = [head]
    for e in result.estimates:
        row = [
            e.name,
            "-" if e.model_value is None else f"{e.model_name} {e.model_value:.4g}",
            f"{e.value:.4g}",
            f"{e.lo:.4g} .. {e.hi:.4g}",
            _plus_minus(e),
            "yes" if e.pinned else "NO",
        ]
        if have_truth:
            row.append("-" if e.logged is None else f"{e.logged:.4g}")
        cells.append(row)
    lines += _table(cells)
    for name, value in result.fixed.items():
        lines.append(f"{name} fixed at {value:g}")
    if len(result.names) > 1:
        # A parameter the log leaves free has no correlation to show: "-", not "+nan".
        lines.append("correlations (- where a parameter is not pinned down):")
        lines += _table(
            [["", *result.names]]
            + [
                [a, *(_correlation(result.correlation[i, j]) for j in range(len(result.names)))]
                for i, a in enumerate(result.names)
            ]
        )
    if result.flagged:
        lines.append("not pinned down: " + ", ".join(e.name for e in result.flagged))
        for why in result.reasons:
            lines.append(f"  {why}")
        shown = [c for c in result.physical if math.isfinite(c.half_width_rel)]
        for c in shown:
            truth = "" if c.logged is None else f" (plant {c.logged:.4g})"
            lines.append(
                f"  the log determines {c.name} = {c.value:.4g} within"
                f" +-{c.half_width_rel:.1%}{truth}"
            )
        if not shown:
            for comb in result.determined:
                lines.append(
                    f"  the log determines {comb.text()} within +-{report.Z95 * comb.rel_sd:.1%}"
                )
    noise = ", ".join(
        f"{c} {s:.3g}" for c, s in zip(CHANNELS, result.fit.sigma.tolist(), strict=True)
    )
    lines.append(f"sensor noise seen: {noise}")
    v = result.validation
    if v is None and result.validated:
        lines.append(
            "validation: the log cannot be replayed (it never balances under a reference"
            " after its last gap)"
        )
    elif v is None:
        lines.append("validation: not run")
    else:
        lines.append(
            f"validation on the held-out {v.start_s:.1f} .. {v.end_s:.1f} s, replayed in"
            " closed loop: pitch RMS"
            f" {v.rms_pitch_deg['identified']:.3f} deg (controller's model as plant:"
            f" {v.rms_pitch_deg['model']:.3f}), position RMS"
            f" {v.rms_position_m['identified'] * 100:.2f} cm"
            f" ({v.rms_position_m['model'] * 100:.2f})"
        )
    return lines


def _plus_minus(e: Estimate) -> str:
    if not math.isfinite(e.half_width):
        return "inf"
    if e.log_space:
        return f"{e.half_width_rel:.1%}"
    return f"{e.half_width:.2g}"


def _correlation(value: float) -> str:
    return f"{value:+.2f}" if math.isfinite(value) else "-"


def _table(rows: list[list[str]]) -> list[str]:
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return [
        "  " + "  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows
    ]
