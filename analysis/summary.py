"""`log summary`: what a run did, from any log, with the metrics of `sim scenario --json`.

The summary of a log has:

- ``run``: :func:`analysis.metrics.control_metrics`, the same definition that `sim
  scenario --json` prints (settling from motors on to the final references);
- ``position_steps`` and ``pitch_steps``: every change of the position reference (in
  the position-holding modes) and of the pitch reference (PITCH mode), each with its
  settling time (2 cm, 0.5 deg bands), overshoot and steady-state error (last second
  before the next change);
- ``holding``: RMS and maximum pitch and position error while holding a position
  (BALANCE mode, constant reference, after settling);
- ``torque``: peak and RMS total torque, peak wheel torque, share of ticks saturated;
- ``falls`` and the ``modes`` timeline;
- ``telemetry``: messages per channel and rate, BALANCE_STATE segments, gaps, samples
  lost and loss %, robot restarts, and the jitter of the receive times (recordings) or
  the robot's own loop timing (BALANCE_LOOP).

Pitch and position come from the plant's truth (BALANCE_TRUTH) where the log has it,
matched to BALANCE_STATE rows by robot time, else from the robot's estimate.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from analysis.info import counted
from analysis.load import Log, load_log
from analysis.metrics import (
    _POSITION_MODES,
    PITCH_BAND_DEG,
    POSITION_BAND_M,
    control_metrics,
    hold_rows,
    max_abs,
    mode_timeline,
    reference_steps,
    rms,
)
from analysis.segments import find_segments, nominal_period_us
from protocol.messages import BalanceMode, StateFlags

SUMMARY_MESSAGES: Final = ("BALANCE_STATE", "BALANCE_TRUTH", "BALANCE_LOOP", "HEARTBEAT")


def _truth_rows(
    log: Log, t_us: NDArray[np.int64]
) -> tuple[NDArray[np.int64], dict[str, NDArray[Any]]] | None:
    truth = log.tables.get("BALANCE_TRUTH")
    if truth is None or len(truth) == 0:
        return None
    from analysis.segments import match_rows

    match = match_rows(t_us, truth.columns["time_usec"])
    found = np.flatnonzero(match >= 0)
    return found, {k: v[match[found]] for k, v in truth.columns.items()}


def telemetry_quality(log: Log) -> dict[str, Any]:
    """Counts and rates per channel; for BALANCE_STATE the segments, gaps and loss."""
    duration = 0.0
    lt = [t.log_time_ns for t in log.tables.values() if len(t)]
    if lt:
        duration = (max(int(x.max()) for x in lt) - min(int(x.min()) for x in lt)) * 1e-9
    out: dict[str, Any] = {
        "clock": log.clock,
        "duration_s": round(duration, 6),
        "channels": {
            c.name: {
                "messages": c.count,
                "rate_hz": round(c.count / duration, 2) if duration > 0 else None,
            }
            for c in log.channels
        },
    }
    state = log.tables.get("BALANCE_STATE")
    if state is not None and len(state):
        t = np.asarray(state.columns["time_usec"], dtype=np.int64)
        period = nominal_period_us(t, log.params)
        segs = find_segments(t, period)
        missing = sum(s.missing for s in segs)
        gaps = [s for s in segs if s.begins_with == "gap"]
        out["balance_state"] = {
            "period_ms": round(period * 1e-3, 6),
            "segments": len(segs),
            "gaps": len(gaps),
            "longest_gap_s": round(max((s.missing + 1) * period * 1e-6 for s in gaps), 6)
            if gaps
            else 0.0,
            "samples_lost": missing,
            "loss_percent": round(100.0 * missing / (missing + len(state)), 3),
            "robot_restarts": sum(1 for s in segs if s.begins_with == "restart"),
        }
        if log.clock == "unix" and len(state) > 2:
            d = np.diff(state.log_time_ns) * 1e-6
            d = d[(d >= 0) & (d < 1.5 * period * 1e-3)]
            if d.size:
                err = np.abs(d - period * 1e-3)
                out["receive_jitter_ms"] = {
                    "std": round(float(np.std(d)), 4),
                    "p99": round(float(np.percentile(err, 99)), 4),
                    "max": round(float(err.max()), 4),
                }
    loop = log.tables.get("BALANCE_LOOP")
    if loop is not None and len(loop):
        c = loop.columns
        out["robot_loop_us"] = {
            "period_err_p99_median": round(float(np.median(c["period_err_p99"])), 2),
            "period_err_max": round(float(np.max(c["period_err_max"])), 2),
            "overruns": int(np.max(c["overruns"])),
        }
    return out


def summarise(
    log: Log | str | Path, *, progress: Callable[[int, int], None] | None = None
) -> dict[str, Any]:
    """The summary of a log (see the module docstring), JSON-serialisable."""
    if not isinstance(log, Log):
        log = load_log(log, SUMMARY_MESSAGES, progress=progress)
    out: dict[str, Any] = {
        "log": log.path,
        "source": log.source,
        "scenario": log.info.get("scenario"),
        "truncated": log.truncated,
        "problems": list(log.problems),
    }
    out["telemetry"] = telemetry_quality(log)
    state = log.tables.get("BALANCE_STATE")
    if state is None or len(state) == 0:
        out["note"] = "no BALANCE_STATE messages: no control metrics"
        return out
    tel = log.telemetry()
    out["run"] = control_metrics(tel, log.params)
    c = state.columns
    t_us = np.asarray(c["time_usec"], dtype=np.int64)
    mode = np.asarray(c["mode"], dtype=np.int64)
    flags = np.asarray(c["flags"], dtype=np.int64)
    rows = np.arange(t_us.size)
    theta, x = np.asarray(c["pitch"], dtype=float), np.asarray(c["x"], dtype=float)
    source = "estimate"
    matched = _truth_rows(log, t_us)
    if matched is not None and matched[0].size:
        rows, truth = matched
        theta, x = np.asarray(truth["theta"], dtype=float), np.asarray(truth["x"], dtype=float)
        source = "truth"
    out["signals"] = source
    t = t_us[rows] * 1e-6
    md = mode[rows]
    x_ref = np.asarray(c["x_ref"], dtype=float)[rows]
    p_ref = np.asarray(c["pitch_ref"], dtype=float)[rows]
    pos_active = np.isin(md, _POSITION_MODES)
    out["position_steps"] = reference_steps(t, x_ref, pos_active, x, POSITION_BAND_M)
    pitch_steps = reference_steps(
        t, p_ref, md == int(BalanceMode.PITCH), theta, math.radians(PITCH_BAND_DEG)
    )
    for s in pitch_steps:
        for key in ("from", "to", "overshoot", "steady_state_error"):
            if s.get(key) is not None:
                s[key] = math.degrees(s[key])
    out["pitch_steps"] = pitch_steps
    hold, unsettled = hold_rows(t, x_ref, md, x, POSITION_BAND_M)
    err_x = (x - x_ref)[hold]
    th = (theta - p_ref)[hold]
    out["holding"] = {
        "seconds": round(
            float(np.count_nonzero(hold)) * (float(np.median(np.diff(t))) if t.size > 1 else 0.0), 3
        ),
        "rms_pitch_error_deg": math.degrees(rms(th)),
        "max_pitch_error_deg": math.degrees(max_abs(th)),
        "rms_position_error_m": rms(err_x),
        "max_position_error_m": max_abs(err_x),
        "stretches_never_settled": unsettled,
    }
    tl = np.asarray(c["torque_left"], dtype=float)
    tr = np.asarray(c["torque_right"], dtype=float)
    on = (flags & int(StateFlags.MOTORS_ON)) != 0
    total = (tl + tr)[on]
    out["torque"] = {
        "peak_total_nm": max_abs(total),
        "rms_total_nm": rms(total),
        "peak_wheel_nm": max(max_abs(tl[on]), max_abs(tr[on])),
        "saturated_fraction": float(np.mean((flags[on] & int(StateFlags.SATURATED)) != 0))
        if on.any()
        else 0.0,
        "motors_on_s": round(
            float(np.count_nonzero(on)) * nominal_period_us(t_us, log.params) * 1e-6, 3
        ),
    }
    timeline = mode_timeline(t_us * 1e-6, mode)
    out["modes"] = timeline
    falls = [m["start_s"] for m in timeline if m["mode"] == BalanceMode.FALLEN.name]
    out["falls"] = {"count": len(falls), "at_s": falls}
    out["texts"] = [
        {"t_s": round(x.log_time_ns * 1e-9, 3), "severity": x.severity, "text": x.text}
        for x in log.texts
    ]
    return out


def _fmt(v: Any, unit: str = "", digits: int = 3) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.{digits}g} {unit}".rstrip()
    return f"{v} {unit}".rstrip()


def describe(summary: dict[str, Any]) -> list[str]:
    """The summary as lines for the terminal."""
    lines = [
        f"{summary['log']}: {summary.get('source')}"
        + (f", scenario {summary['scenario']}" if summary.get("scenario") else "")
    ]
    tq = summary["telemetry"]
    cut = "  (TRUNCATED: the writer did not finish)" if summary.get("truncated") else ""
    lines.append(f"  duration {tq['duration_s']:.2f} s ({tq['clock']} clock){cut}")
    bs = tq.get("balance_state")
    if bs:
        lines.append(
            f"  BALANCE_STATE every {bs['period_ms']:g} ms: {counted(bs['segments'], 'segment')}, "
            f"{counted(bs['gaps'], 'gap')}"
            f" (longest {bs['longest_gap_s']:g} s), {bs['samples_lost']} samples lost "
            f"({bs['loss_percent']:g} %),"
            f" {counted(bs['robot_restarts'], 'robot restart')}"
        )
    if "receive_jitter_ms" in tq:
        j = tq["receive_jitter_ms"]
        lines.append(f"  receive jitter: std {j['std']} ms, p99 {j['p99']} ms, max {j['max']} ms")
    if "robot_loop_us" in tq:
        rl = tq["robot_loop_us"]
        lines.append(
            f"  robot loop: period error p99 {rl['period_err_p99_median']} us (median window), "
            f"max {rl['period_err_max']} us, {rl['overruns']} overruns"
        )
    if "run" not in summary:
        lines.append(f"  {summary.get('note', '')}")
        return lines
    run = summary["run"]
    lines.append(
        f"  signals from the {summary['signals']}; motors on at {_fmt(run.get('t0_s'), 's')}"
    )
    lines.append(
        f"  whole run: pitch settles in {_fmt(run.get('pitch_settling_s'), 's')}, position in"
        f" {_fmt(run.get('position_settling_s'), 's')}, max |pitch| "
        f"{_fmt(run.get('max_abs_pitch_deg'), 'deg')},"
        f" max position error {_fmt(run.get('max_abs_position_error_m'), 'm')}"
    )
    for kind, unit in (("position_steps", "m"), ("pitch_steps", "deg")):
        for s in summary.get(kind, []):
            lines.append(
                f"  {kind.split('_')[0]} step at {s['t_s']:.2f} s: {s['from']:.3g} -> "
                f"{s['to']:.3g} {unit},"
                f" settles in {_fmt(s['settling_s'], 's')}, overshoot {_fmt(s['overshoot'], unit)},"
                f" steady-state error {_fmt(s['steady_state_error'], unit)}"
            )
    h = summary["holding"]
    lines.append(
        f"  holding ({h['seconds']:g} s): pitch error RMS "
        f"{_fmt(h['rms_pitch_error_deg'], 'deg')}, max"
        f" {_fmt(h['max_pitch_error_deg'], 'deg')}; position error RMS "
        f"{_fmt(h['rms_position_error_m'], 'm')},"
        f" max {_fmt(h['max_position_error_m'], 'm')}"
    )
    tqr = summary["torque"]
    lines.append(
        f"  torque: peak {_fmt(tqr['peak_total_nm'], 'N m')} total, "
        f"{_fmt(tqr['peak_wheel_nm'], 'N m')} per wheel,"
        f" RMS {_fmt(tqr['rms_total_nm'], 'N m')}, saturated "
        f"{100 * tqr['saturated_fraction']:.2f} % of {tqr['motors_on_s']:g} s"
    )
    f = summary["falls"]
    lines.append(
        f"  falls: {f['count']}"
        + (f" at {', '.join(f'{v:g} s' for v in f['at_s'])}" if f["count"] else "")
    )
    modes = summary["modes"]
    shown = modes[:12]
    lines.append(
        "  modes: "
        + ", ".join(f"{m['mode']} {m['start_s']:.2f}-{m['end_s']:.2f} s" for m in shown)
        + (" ..." if len(modes) > len(shown) else "")
    )
    for p in summary.get("problems", []):
        lines.append(f"  problem: {p}")
    return lines
