"""`log info`: what a log holds, without decoding the bulk of it."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from analysis.load import Log, load_log
from protocol.log.segments import find_segments, row_period_us

#: Segments listed one by one up to this many; beyond, only counted.
SHOWN_SEGMENTS = 10


@dataclass(frozen=True)
class ChannelCount:
    """One channel: its topic, message type, encoding, count and mean rate over the log
    (None when the log has no duration)."""

    topic: str
    name: str
    encoding: str
    messages: int
    rate_hz: float | None


@dataclass(frozen=True)
class ParamValueChange:
    """A parameter set to a new value, at ``t_s`` (log time, s)."""

    t_s: float
    name: str
    value: float


@dataclass(frozen=True)
class StateSegment:
    """A stretch of BALANCE_STATE without a gap or a restart (robot time, s)."""

    rows: int
    start_s: float
    end_s: float
    begins_with: str
    missing_before: int


@dataclass(frozen=True)
class StateSegments:
    """The BALANCE_STATE stream: its period, robot time span, segments and losses."""

    period_ms: float
    robot_start_s: float
    robot_end_s: float
    segments: tuple[StateSegment, ...]
    gaps: int
    restarts: int
    samples_lost: int

    def as_dict(self) -> dict[str, Any]:
        """As JSON-ready values (the span as ``robot_time_s``: [start, end])."""
        return {
            "period_ms": self.period_ms,
            "robot_time_s": [self.robot_start_s, self.robot_end_s],
            "segments": [dataclasses.asdict(s) for s in self.segments],
            "gaps": self.gaps,
            "restarts": self.restarts,
            "samples_lost": self.samples_lost,
        }


@dataclass(frozen=True)
class LogInfo:
    """What a log holds (:func:`log_info`); times in seconds, ``start_s`` on the log's
    clock."""

    log: str
    size_bytes: int
    metadata: Mapping[str, str]
    source: str
    clock: str
    start_s: float
    duration_s: float
    truncated: bool
    problems: tuple[str, ...]
    raw_frames: int
    channels: tuple[ChannelCount, ...]
    params: Mapping[str, float]
    """At the start of the log, MAVLink name -> value."""
    param_changes: tuple[ParamValueChange, ...]
    balance_state: StateSegments | None = None

    def as_dict(self) -> dict[str, Any]:
        """What ``log info --json`` prints."""
        out: dict[str, Any] = {
            "log": self.log,
            "size_bytes": self.size_bytes,
            "metadata": dict(self.metadata),
            "source": self.source,
            "clock": self.clock,
            "start_s": self.start_s,
            "duration_s": self.duration_s,
            "truncated": self.truncated,
            "problems": list(self.problems),
            "raw_frames": self.raw_frames,
            "channels": [dataclasses.asdict(c) for c in self.channels],
            "params": dict(self.params),
            "param_changes": [dataclasses.asdict(c) for c in self.param_changes],
        }
        if self.balance_state is not None:
            out["balance_state"] = self.balance_state.as_dict()
        return out


def log_info(path: str | Path, *, progress: Callable[[int, int], None] | None = None) -> LogInfo:
    """Channels (topic, messages, rate), duration, BALANCE_STATE gaps and segments, the
    parameters at the start and their changes, the metadata and what was damaged."""
    log = load_log(path, ("BALANCE_STATE",), progress=progress)
    times = [t.log_time_ns for t in log.tables.values() if len(t)]
    t0 = min((int(t.min()) for t in times), default=0)
    t1 = max((int(t.max()) for t in times), default=0)
    duration = (t1 - t0) * 1e-9
    balance_state = None
    state = log.tables.get("BALANCE_STATE")
    if state is not None and len(state):
        t = state.columns["time_usec"]
        period = row_period_us(t, log.params)
        segs = find_segments(t, period)
        balance_state = StateSegments(
            period_ms=period * 1e-3,
            robot_start_s=float(t[0]) * 1e-6,
            robot_end_s=float(t[-1]) * 1e-6,
            segments=tuple(
                StateSegment(s.rows, s.t0_s, s.t1_s, s.begins_with, s.missing) for s in segs
            ),
            gaps=sum(1 for s in segs if s.begins_with == "gap"),
            restarts=sum(1 for s in segs if s.begins_with == "restart"),
            samples_lost=sum(s.missing for s in segs),
        )
    return LogInfo(
        log=log.path,
        size_bytes=log.size_bytes,
        metadata=log.info,
        source=log.source,
        clock=log.clock,
        start_s=t0 * 1e-9,
        duration_s=duration,
        truncated=log.truncated,
        problems=tuple(log.problems),
        raw_frames=log.raw_frames,
        channels=tuple(
            ChannelCount(
                c.topic,
                c.name,
                c.message_encoding,
                c.count,
                c.count / duration if duration > 0 else None,
            )
            for c in log.channels
        ),
        params=log.params,
        param_changes=tuple(_changes(log)),
        balance_state=balance_state,
    )


def _changes(log: Log) -> list[ParamValueChange]:
    """The PARAM_VALUEs that changed a value (a parameter listing repeats them all)."""
    now = dict(log.params)
    out = []
    for c in log.param_changes:
        old = now.get(c.name)
        if old is None or abs(old - c.value) > 1e-7 * max(1.0, abs(c.value)):
            out.append(ParamValueChange(c.log_time_ns * 1e-9, c.name, c.value))
        now[c.name] = c.value
    return out


def describe(info: LogInfo) -> list[str]:
    """The info as lines for the terminal."""
    lines = [
        f"{info.log}: {info.size_bytes / 1e6:.2f} MB, source {info.source}, clock {info.clock}",
        f"  duration {info.duration_s:.3f} s"
        + ("  (TRUNCATED: the writer did not finish)" if info.truncated else ""),
    ]
    meta = {k: v for k, v in info.metadata.items() if k not in ("source", "clock", "dialect")}
    if meta:
        lines.append("  metadata: " + ", ".join(f"{k}={v}" for k, v in meta.items()))
    lines.append(f"  {'channel':<28} {'messages':>9} {'rate':>10}")
    for c in info.channels:
        rate = f"{c.rate_hz:.1f} Hz" if c.rate_hz else "-"
        lines.append(f"  {c.topic:<28} {c.messages:>9} {rate:>10}")
    if info.raw_frames:
        lines.append(f"  raw frames kept: {info.raw_frames}")
    bs = info.balance_state
    if bs:
        lines.append(
            f"  BALANCE_STATE every {bs.period_ms:g} ms, robot time "
            f"{bs.robot_start_s:.3f} .. {bs.robot_end_s:.3f} s:"
            f" {counted(len(bs.segments), 'segment')}, {counted(bs.gaps, 'gap')}"
            f" ({bs.samples_lost} samples lost), {counted(bs.restarts, 'robot restart')}"
        )
        for s in bs.segments[:SHOWN_SEGMENTS]:
            why = s.begins_with + (f" after {s.missing_before} lost" if s.missing_before else "")
            lines.append(
                f"    {s.start_s:10.3f} .. {s.end_s:10.3f} s  {s.rows:>8} rows  ({why})"
            )
        if len(bs.segments) > SHOWN_SEGMENTS:
            lines.append(f"    ... {len(bs.segments) - SHOWN_SEGMENTS} more")
    kf = {k: v for k, v in info.params.items() if k.startswith(("KF_", "LOOP_", "TEL_"))}
    lines.append(
        f"  {len(info.params)} parameters at the start"
        + (": " + ", ".join(f"{k} {v:g}" for k, v in kf.items()) if kf else "")
    )
    for change in info.param_changes[:20]:
        at = change.t_s - info.start_s
        lines.append(f"    {at:.3f} s after the start: {change.name} = {change.value:g}")
    for p in info.problems:
        lines.append(f"  problem: {p}")
    return lines


def counted(n: int, noun: str) -> str:
    """``1 gap``, ``3 gaps``."""
    return f"{n} {noun}{'' if n == 1 else 's'}"
