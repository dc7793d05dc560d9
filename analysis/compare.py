"""`log compare`: several runs (or re-filterings of one) side by side.

Each log becomes a :class:`Run`: pitch and position against robot time (the plant's
truth where the log has it, else the estimate), the references, and the re-filtered
pitch when the log is the output of `log refilter`. Time is counted from when the
motors engaged, so runs started at different moments line up. The table is the
:func:`analysis.metrics.control_metrics` of each run.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from analysis.errors import BadValueError
from analysis.load import Log, load_log
from analysis.metrics import ControlMetrics, control_metrics
from analysis.refilter import SCHEMA_NAME
from protocol.messages import StateFlags

MESSAGES = ("BALANCE_STATE", "BALANCE_TRUTH", SCHEMA_NAME)


@dataclass
class Run:
    """One log's signals for an overlay; arrays of shape (n,), SI (rad, m)."""

    label: str
    time_s: NDArray[np.float64]
    pitch: NDArray[np.float64]
    pitch_is_truth: bool
    x: NDArray[np.float64]
    x_is_truth: bool
    x_ref: NDArray[np.float64]
    t0_s: float
    refiltered: NDArray[np.float64] | None
    metrics: ControlMetrics
    t1_s: float = float("inf")
    """End of the controlled run on ``time_s``: the last tick with the motors on when
    they were switched off (the robot then falls over loose), else the end."""


def run_of(log: Log, label: str | None = None) -> Run:
    """The overlay signals of a loaded log (its BALANCE_STATE is required)."""
    state = log.table("BALANCE_STATE")
    c = state.columns
    t_us = np.asarray(c["time_usec"], dtype=np.int64)
    pitch, x = np.asarray(c["pitch"], dtype=float), np.asarray(c["x"], dtype=float)
    truth_p = truth_x = False
    truth = log.tables.get("BALANCE_TRUTH")
    if truth is not None and len(truth):
        from protocol.log.segments import match_rows

        idx = match_rows(t_us, truth.columns["time_usec"])
        if np.any(idx >= 0):
            # Truth where it came (a link may drop some), a break in the line elsewhere.
            hit = idx >= 0
            pitch = np.where(hit, truth.columns["theta"][np.maximum(idx, 0)], np.nan)
            x = np.where(hit, truth.columns["x"][np.maximum(idx, 0)], np.nan)
            truth_p = truth_x = True
    on = np.flatnonzero((np.asarray(c["flags"], dtype=np.int64) & int(StateFlags.MOTORS_ON)) != 0)
    # Robot time, or for a recording its receive time (which goes on across restarts).
    if log.clock == "unix":
        t = np.asarray((state.log_time_ns - state.log_time_ns[0]) * 1e-9, dtype=np.float64)
    else:
        t = np.asarray(t_us * 1e-6, dtype=np.float64)
    t0 = float(t[on[0]]) if on.size else float(t[0])
    metrics = control_metrics(log.telemetry(), log.params)
    t1 = float(t[on[-1]]) if on.size and metrics.t1_s is not None else float("inf")
    ref = None
    est = log.tables.get(SCHEMA_NAME)
    if est is not None and len(est) == len(state):
        ref = np.asarray(est.columns["pitch"], dtype=float)
    name = label or Path(log.path).name
    scen = log.info.get("scenario")
    if label is None and scen:
        name = f"{name} ({scen})"
    return Run(
        label=name,
        time_s=t,
        pitch=np.asarray(pitch, dtype=float),
        pitch_is_truth=truth_p,
        x=np.asarray(x, dtype=float),
        x_is_truth=truth_x,
        x_ref=np.asarray(c["x_ref"], dtype=float),
        t0_s=t0,
        refiltered=ref,
        metrics=metrics,
        t1_s=t1,
    )


def compare(paths: Sequence[str | Path]) -> list[Run]:
    """The runs of several logs, in the order given (at least one)."""
    if not paths:
        raise BadValueError("give at least one log to compare")
    return [run_of(load_log(p, MESSAGES)) for p in paths]


COLUMNS: tuple[tuple[str, Callable[[ControlMetrics], float | bool | None]], ...] = (
    ("pitch settles [s]", lambda m: m.pitch_settling_s),
    ("position settles [s]", lambda m: m.position_settling_s),
    ("max |pitch| [deg]", lambda m: m.max_abs_pitch_deg),
    ("RMS pitch [deg]", lambda m: m.rms_pitch_deg),
    ("max pos. error [m]", lambda m: m.max_abs_position_error_m),
    ("peak torque [N m]", lambda m: m.peak_torque_nm),
    ("fell", lambda m: m.fell),
)


def table_rows(runs: Sequence[Run]) -> list[list[str]]:
    """The comparison as text cells: a header and one row per run."""
    rows = [["log", *[label for label, _of in COLUMNS]]]
    for r in runs:
        cells = [r.label]
        for _label, of in COLUMNS:
            v = of(r.metrics)
            if isinstance(v, bool):
                cells.append("yes" if v else "no")
            elif isinstance(v, float) and math.isfinite(v):
                cells.append(f"{v:.4g}")
            else:
                cells.append("-")
        rows.append(cells)
    return rows
