"""`log info`: what a log holds, without decoding the bulk of it."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from analysis.load import Log, load_log
from analysis.segments import find_segments, nominal_period_us

#: Segments listed one by one up to this many; beyond, only counted.
SHOWN_SEGMENTS = 10


def log_info(
    path: str | Path, *, progress: Callable[[int, int], None] | None = None
) -> dict[str, Any]:
    """Channels (topic, messages, rate), duration, BALANCE_STATE gaps and segments, the
    parameters at the start and their changes, the metadata and what was damaged."""
    log = load_log(path, ("BALANCE_STATE",), progress=progress)
    times = [t.log_time_ns for t in log.tables.values() if len(t)]
    t0 = min((int(t.min()) for t in times), default=0)
    t1 = max((int(t.max()) for t in times), default=0)
    duration = (t1 - t0) * 1e-9
    out: dict[str, Any] = {
        "log": log.path,
        "size_bytes": log.size_bytes,
        "metadata": log.info,
        "source": log.source,
        "clock": log.clock,
        "start_s": t0 * 1e-9,
        "duration_s": duration,
        "truncated": log.truncated,
        "problems": log.problems,
        "raw_frames": log.raw_frames,
        "channels": [
            {
                "topic": c.topic,
                "name": c.name,
                "encoding": c.message_encoding,
                "messages": c.count,
                "rate_hz": c.count / duration if duration > 0 else None,
            }
            for c in log.channels
        ],
        "params": log.params,
        "param_changes": _changes(log),
    }
    state = log.tables.get("BALANCE_STATE")
    if state is not None and len(state):
        t = state.columns["time_usec"]
        period = nominal_period_us(t, log.params)
        segs = find_segments(t, period)
        out["balance_state"] = {
            "period_ms": period * 1e-3,
            "robot_time_s": [float(t[0]) * 1e-6, float(t[-1]) * 1e-6],
            "segments": [
                {
                    "rows": s.rows,
                    "start_s": s.t0_s,
                    "end_s": s.t1_s,
                    "begins_with": s.begins_with,
                    "missing_before": s.missing,
                }
                for s in segs
            ],
            "gaps": sum(1 for s in segs if s.begins_with == "gap"),
            "restarts": sum(1 for s in segs if s.begins_with == "restart"),
            "samples_lost": sum(s.missing for s in segs),
        }
    return out


def _changes(log: Log) -> list[dict[str, Any]]:
    """The PARAM_VALUEs that changed a value (a parameter listing repeats them all)."""
    now = dict(log.params)
    out = []
    for c in log.param_changes:
        old = now.get(c.name)
        if old is None or abs(old - c.value) > 1e-7 * max(1.0, abs(c.value)):
            out.append({"t_s": c.log_time_ns * 1e-9, "name": c.name, "value": c.value})
        now[c.name] = c.value
    return out


def describe(info: dict[str, Any]) -> list[str]:
    """The info as lines for the terminal."""
    lines = [
        f"{info['log']}: {info['size_bytes'] / 1e6:.2f} MB, source {info['source']}, clock "
        f"{info['clock']}",
        f"  duration {info['duration_s']:.3f} s"
        + ("  (TRUNCATED: the writer did not finish)" if info["truncated"] else ""),
    ]
    meta = {k: v for k, v in info["metadata"].items() if k not in ("source", "clock", "dialect")}
    if meta:
        lines.append("  metadata: " + ", ".join(f"{k}={v}" for k, v in meta.items()))
    lines.append(f"  {'channel':<28} {'messages':>9} {'rate':>10}")
    for c in info["channels"]:
        rate = f"{c['rate_hz']:.1f} Hz" if c["rate_hz"] else "-"
        lines.append(f"  {c['topic']:<28} {c['messages']:>9} {rate:>10}")
    if info["raw_frames"]:
        lines.append(f"  raw frames kept: {info['raw_frames']}")
    bs = info.get("balance_state")
    if bs:
        lines.append(
            f"  BALANCE_STATE every {bs['period_ms']:g} ms, robot time "
            f"{bs['robot_time_s'][0]:.3f} .. {bs['robot_time_s'][1]:.3f} s:"
            f" {counted(len(bs['segments']), 'segment')}, {counted(bs['gaps'], 'gap')}"
            f" ({bs['samples_lost']} samples lost), {counted(bs['restarts'], 'robot restart')}"
        )
        for s in bs["segments"][:SHOWN_SEGMENTS]:
            why = s["begins_with"] + (
                f" after {s['missing_before']} lost" if s["missing_before"] else ""
            )
            lines.append(
                f"    {s['start_s']:10.3f} .. {s['end_s']:10.3f} s  {s['rows']:>8} rows  ({why})"
            )
        if len(bs["segments"]) > SHOWN_SEGMENTS:
            lines.append(f"    ... {len(bs['segments']) - SHOWN_SEGMENTS} more")
    kf = {k: v for k, v in info["params"].items() if k.startswith(("KF_", "LOOP_", "TEL_"))}
    lines.append(
        f"  {len(info['params'])} parameters at the start"
        + (": " + ", ".join(f"{k} {v:g}" for k, v in kf.items()) if kf else "")
    )
    for c in info["param_changes"][:20]:
        at = c["t_s"] - info["start_s"]
        lines.append(f"    {at:.3f} s after the start: {c['name']} = {c['value']:g}")
    for p in info["problems"]:
        lines.append(f"  problem: {p}")
    return lines


def counted(n: int, noun: str) -> str:
    """``1 gap``, ``3 gaps``."""
    return f"{n} {noun}{'' if n == 1 else 's'}"
