"""`log summary`: what a run did, from any log, with the metrics of `sim scenario --json`.

The summary of a log (:class:`Summary`) has:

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
- ``fence``: where the robot's fence stopped it or found it outside
  (:mod:`analysis.fence_events`, from its STATUSTEXTs);
- ``legs``: each leg of a mission run, its time, cross-track error RMS and max and its
  overshoot at the point (:mod:`analysis.legs`);
- ``telemetry``: messages per channel and rate, BALANCE_STATE segments, gaps, samples
  lost and loss %, robot restarts, and the jitter of the receive times (recordings) or
  the robot's own loop timing (BALANCE_LOOP).

Pitch and position come from the plant's truth (BALANCE_TRUTH) where the log has it,
matched to BALANCE_STATE rows by robot time, else from the robot's estimate.
:meth:`Summary.as_dict` is what ``log summary --json`` prints.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from analysis.fence_events import FenceEvents, fence_events
from analysis.info import counted
from analysis.legs import MissionLegs, describe_legs, mission_legs
from analysis.load import Log
from analysis.load.streamed import load_streamed, topic_counts
from analysis.metrics import (
    _POSITION_MODES,
    PITCH_BAND_DEG,
    POSITION_BAND_M,
    ControlMetrics,
    ModeStretch,
    Step,
    control_metrics,
    float_column,
    hold_rows,
    mode_timeline,
    reference_steps,
    rms_max_of_difference,
    torque_use,
)
from protocol.log.layout import topic_of
from protocol.log.reader import Wanted
from protocol.log.segments import find_segments, match_rows, row_period_us, same_rows
from protocol.messages import BalanceMode, StateFlags

#: What the summary reads: only these fields are decoded, so an hour's log costs less.
SUMMARY_MESSAGES: Final = {
    "BALANCE_STATE": (
        "time_usec",
        "pitch",
        "pitch_ref",
        "x",
        "x_ref",
        "torque_left",
        "torque_right",
        "mode",
        "flags",
        "north",
        "east",
    ),
    "BALANCE_TRUTH": ("time_usec", "theta", "x", "north", "east"),
    "BALANCE_LOOP": ("time_usec", "period_err_p99", "period_err_max", "overruns"),
    "HEARTBEAT": None,
    # A mission's legs (analysis.legs).
    "MISSION_ITEM_INT": None,
    "MISSION_ITEM_REACHED": None,
    "MISSION_CURRENT": None,
}
NO_STATE: Final = "no BALANCE_STATE messages: no control metrics"
#: The pose in the plane, which only a mission's legs read (:func:`mission_legs`).
_PLANE: Final = ("north", "east")


def summary_messages(path: str | Path) -> Wanted:
    """What the summary reads of the log at ``path``: :data:`SUMMARY_MESSAGES`, without
    the pose in the plane when the file's summary says that no mission item was reached
    (no legs to measure: an hour's four columns less). A file without a summary (one cut
    short) is read for all of it."""
    counts = topic_counts(path)
    if not counts or counts.get(topic_of("MISSION_ITEM_REACHED"), 0) > 0:
        return SUMMARY_MESSAGES
    return {
        name: None if fields is None else tuple(f for f in fields if f not in _PLANE)
        for name, fields in SUMMARY_MESSAGES.items()
    }


# ---------------------------------------------------------------- the result
@dataclass(frozen=True)
class ChannelRate:
    """Messages on one channel, and their mean rate over the log (None if it has no
    duration)."""

    name: str
    messages: int
    rate_hz: float | None


@dataclass(frozen=True)
class StateQuality:
    """The BALANCE_STATE stream: its period, segments, gaps and what was lost."""

    period_ms: float
    segments: int
    gaps: int
    longest_gap_s: float
    samples_lost: int
    loss_percent: float
    robot_restarts: int


@dataclass(frozen=True)
class ReceiveJitter:
    """Spread of the receive times of a recording's BALANCE_STATE (ms): the standard
    deviation of the intervals, the 99th percentile and the largest error of an interval
    against the period."""

    std_ms: float
    p99_ms: float
    max_ms: float


@dataclass(frozen=True)
class RobotLoop:
    """The robot's own loop timing from BALANCE_LOOP (us)."""

    period_err_p99_median_us: float
    period_err_max_us: float
    overruns: int


@dataclass(frozen=True)
class TelemetryQuality:
    """What came, at which rate, and what was lost (:func:`telemetry_quality`)."""

    clock: str
    duration_s: float
    channels: tuple[ChannelRate, ...]
    balance_state: StateQuality | None = None
    receive_jitter: ReceiveJitter | None = None
    robot_loop: RobotLoop | None = None

    def as_dict(self) -> dict[str, Any]:
        """As JSON-ready values; the parts a log lacks are left out."""
        out: dict[str, Any] = {
            "clock": self.clock,
            "duration_s": self.duration_s,
            "channels": {
                c.name: {"messages": c.messages, "rate_hz": c.rate_hz} for c in self.channels
            },
        }
        if self.balance_state is not None:
            out["balance_state"] = dataclasses.asdict(self.balance_state)
        if self.receive_jitter is not None:
            j = self.receive_jitter
            out["receive_jitter_ms"] = {"std": j.std_ms, "p99": j.p99_ms, "max": j.max_ms}
        if self.robot_loop is not None:
            rl = self.robot_loop
            out["robot_loop_us"] = {
                "period_err_p99_median": rl.period_err_p99_median_us,
                "period_err_max": rl.period_err_max_us,
                "overruns": rl.overruns,
            }
        return out


@dataclass(frozen=True)
class Holding:
    """Errors while holding a position (BALANCE, constant reference, after settling)."""

    duration_s: float
    rms_pitch_error_deg: float
    max_pitch_error_deg: float
    rms_position_error_m: float
    max_position_error_m: float
    stretches_never_settled: int

    def as_dict(self) -> dict[str, Any]:
        """As JSON-ready values (the time held as ``seconds``)."""
        out = dataclasses.asdict(self)
        return {"seconds": out.pop("duration_s"), **out}


@dataclass(frozen=True)
class TorqueUse:
    """Torque while the motors were on."""

    peak_total_nm: float
    rms_total_nm: float
    peak_wheel_nm: float
    saturated_fraction: float
    motors_on_s: float


@dataclass(frozen=True)
class Falls:
    """How often the robot reported FALLEN, and when (s, robot time)."""

    count: int
    at_s: tuple[float | None, ...]


@dataclass(frozen=True)
class TextLine:
    """A STATUSTEXT: when (s, log time), its severity and its text."""

    t_s: float
    severity: int
    text: str


@dataclass(frozen=True)
class Summary:
    """The summary of a log (see the module docstring). Without BALANCE_STATE the
    control part (``run`` to ``falls``) is None and ``note`` says why."""

    log: str
    source: str
    scenario: str | None
    truncated: bool
    problems: tuple[str, ...]
    telemetry: TelemetryQuality
    note: str | None = None
    run: ControlMetrics | None = None
    signals: str | None = None
    """"truth" or "estimate": where pitch and position came from."""
    position_steps: tuple[Step, ...] = ()
    """In m."""
    pitch_steps: tuple[Step, ...] = ()
    """In deg."""
    holding: Holding | None = None
    torque: TorqueUse | None = None
    modes: tuple[ModeStretch, ...] = ()
    falls: Falls | None = None
    texts: tuple[TextLine, ...] = ()
    fence: FenceEvents = field(default_factory=FenceEvents)
    legs: MissionLegs | None = None
    """A mission's legs (:mod:`analysis.legs`); None without BALANCE_STATE."""

    def as_dict(self) -> dict[str, Any]:
        """What ``log summary --json`` prints."""
        out: dict[str, Any] = {
            "log": self.log,
            "source": self.source,
            "scenario": self.scenario,
            "truncated": self.truncated,
            "problems": list(self.problems),
            "telemetry": self.telemetry.as_dict(),
            "fence": self.fence.as_dict(),
        }
        if self.run is None or self.holding is None or self.torque is None or self.falls is None:
            out["note"] = self.note
            return out
        out["run"] = self.run.as_dict()
        out["signals"] = self.signals
        out["position_steps"] = [s.as_dict() for s in self.position_steps]
        out["pitch_steps"] = [s.as_dict() for s in self.pitch_steps]
        out["holding"] = self.holding.as_dict()
        out["torque"] = dataclasses.asdict(self.torque)
        out["modes"] = [m.as_dict() for m in self.modes]
        out["falls"] = {"count": self.falls.count, "at_s": list(self.falls.at_s)}
        out["texts"] = [dataclasses.asdict(t) for t in self.texts]
        if self.legs is not None:
            out["mission_legs"] = self.legs.as_dict()
        return out


# ---------------------------------------------------------------- the analysis
def _truth_rows(
    log: Log, t_us: NDArray[np.int64]
) -> tuple[NDArray[np.intp] | slice, dict[str, NDArray[Any]]] | None:
    """The BALANCE_STATE rows that have their truth (all of them: a slice), and the
    truth's pitch and position at those rows; None without BALANCE_TRUTH rows."""
    truth = log.tables.get("BALANCE_TRUTH")
    if truth is None or len(truth) == 0:
        return None
    wanted = {k: v for k, v in truth.columns.items() if k in ("theta", "x")}
    tt = truth.columns["time_usec"]
    if same_rows(t_us, tt):
        # Each row's truth is the row of the same number (an on-board log's), as
        # match_rows would find without the searches' whole-length arrays.
        return slice(None), wanted
    match = match_rows(t_us, tt)
    found = np.flatnonzero(match >= 0)
    at = match[found]
    del match
    if found.size == 0:
        return None
    # The pitch and position alone: what the summary reads of the truth.
    return found, {k: v[at] for k, v in wanted.items()}


def telemetry_quality(log: Log) -> TelemetryQuality:
    """Counts and rates per channel; for BALANCE_STATE the segments, gaps and loss."""
    duration = 0.0
    lt = [t.log_time_ns for t in log.tables.values() if len(t)]
    if lt:
        duration = (max(int(x.max()) for x in lt) - min(int(x.min()) for x in lt)) * 1e-9
    channels = tuple(
        ChannelRate(c.name, c.count, round(c.count / duration, 2) if duration > 0 else None)
        for c in log.channels
    )
    balance_state: StateQuality | None = None
    jitter: ReceiveJitter | None = None
    robot_loop: RobotLoop | None = None
    state = log.tables.get("BALANCE_STATE")
    if state is not None and len(state):
        t = np.asarray(state.columns["time_usec"], dtype=np.int64)
        period = row_period_us(t, log.params)
        segs = find_segments(t, period)
        missing = sum(s.missing for s in segs)
        gaps = [s for s in segs if s.begins_with == "gap"]
        balance_state = StateQuality(
            period_ms=round(period * 1e-3, 6),
            segments=len(segs),
            gaps=len(gaps),
            longest_gap_s=round(max((s.missing + 1) * period * 1e-6 for s in gaps), 6)
            if gaps
            else 0.0,
            samples_lost=missing,
            loss_percent=round(100.0 * missing / (missing + len(state)), 3),
            robot_restarts=sum(1 for s in segs if s.begins_with == "restart"),
        )
        if log.clock == "unix" and len(state) > 2:
            d = np.diff(state.log_time_ns) * 1e-6
            d = d[(d >= 0) & (d < 1.5 * period * 1e-3)]
            if d.size:
                err = np.abs(d - period * 1e-3)
                jitter = ReceiveJitter(
                    std_ms=round(float(np.std(d)), 4),
                    p99_ms=round(float(np.percentile(err, 99)), 4),
                    max_ms=round(float(err.max()), 4),
                )
    loop = log.tables.get("BALANCE_LOOP")
    if loop is not None and len(loop):
        c = loop.columns
        # In float64: the median of two float32 middles, averaged in float32, is not
        # the whole log's.
        p99 = np.asarray(c["period_err_p99"], dtype=np.float64)
        robot_loop = RobotLoop(
            period_err_p99_median_us=round(float(np.median(p99)), 2),
            period_err_max_us=round(float(np.max(c["period_err_max"])), 2),
            overruns=int(np.max(c["overruns"])),
        )
    return TelemetryQuality(
        clock=log.clock,
        duration_s=round(duration, 6),
        channels=channels,
        balance_state=balance_state,
        receive_jitter=jitter,
        robot_loop=robot_loop,
    )


def _in_degrees(step: Step) -> Step:
    """A pitch step in rad as one in deg."""
    sse = step.steady_state_error
    return dataclasses.replace(
        step,
        start=math.degrees(step.start),
        target=math.degrees(step.target),
        overshoot=math.degrees(step.overshoot),
        steady_state_error=None if sse is None else math.degrees(sse),
    )


def summarise(
    log: Log | str | Path, *, progress: Callable[[int, int], None] | None = None
) -> Summary:
    """The summary of a log (see the module docstring)."""
    if not isinstance(log, Log):
        log = load_streamed(log, summary_messages(log), progress=progress, sequences=False)
    about = Summary(
        log=log.path,
        source=log.source,
        scenario=log.info.get("scenario"),
        truncated=log.truncated,
        problems=tuple(log.problems),
        telemetry=telemetry_quality(log),
        fence=fence_events(log.texts),
    )
    state = log.tables.get("BALANCE_STATE")
    if state is None or len(state) == 0:
        return dataclasses.replace(about, note=NO_STATE)
    tel = log.telemetry()
    run = control_metrics(tel, log.params)
    c = state.columns
    t_us = np.asarray(c["time_usec"], dtype=np.int64)
    # Compared and masked only: as stored (one byte a row in a compact log).
    mode = np.asarray(c["mode"])
    flags = np.asarray(c["flags"])
    if mode.dtype.kind not in "iu":
        mode = mode.astype(np.int64)
    if flags.dtype.kind not in "iu":
        flags = flags.astype(np.int64)
    rows: NDArray[np.intp] | slice = slice(None)
    source = "estimate"
    # The float columns as stored (float32 in a compact log): each measure converts the
    # rows it computes with, so an hour's summary holds no float64 copy of each.
    matched = _truth_rows(log, t_us)
    if matched is not None:
        rows, truth = matched
        theta, x = float_column(truth["theta"]), float_column(truth["x"])
        del truth, matched
        source = "truth"
    else:
        theta, x = float_column(c["pitch"]), float_column(c["x"])
    t = t_us[rows] * 1e-6
    md = mode[rows]
    x_ref = float_column(c["x_ref"])[rows]
    p_ref = float_column(c["pitch_ref"])[rows]
    pos_active = np.zeros(md.size, dtype=bool)
    for m in _POSITION_MODES:  # np.isin would make int64 temporaries of an hour's modes
        pos_active |= md == m
    position_steps = reference_steps(t, x_ref, pos_active, x, POSITION_BAND_M)
    del pos_active
    pitch_steps = reference_steps(
        t, p_ref, md == int(BalanceMode.PITCH), theta, math.radians(PITCH_BAND_DEG)
    )
    hold, unsettled = hold_rows(t, x_ref, md, x, POSITION_BAND_M)
    rms_x, max_x = rms_max_of_difference(x, x_ref, hold)
    rms_th, max_th = rms_max_of_difference(theta, p_ref, hold)
    held = float(np.count_nonzero(hold))
    del md, x_ref, p_ref, theta, x, hold
    if t.size > 1:
        period = np.diff(t)
        del t
        median_period = float(np.median(period, overwrite_input=True))
        del period
    else:
        median_period = 0.0
    holding = Holding(
        duration_s=round(held * median_period, 3),
        rms_pitch_error_deg=math.degrees(rms_th),
        max_pitch_error_deg=math.degrees(max_th),
        rms_position_error_m=rms_x,
        max_position_error_m=max_x,
        stretches_never_settled=unsettled,
    )
    on = (flags & int(StateFlags.MOTORS_ON)) != 0
    use = torque_use(c["torque_left"], c["torque_right"], on, flags)
    torque = TorqueUse(
        peak_total_nm=use.peak_total,
        rms_total_nm=use.rms_total,
        peak_wheel_nm=use.peak_wheel,
        saturated_fraction=use.saturated_fraction,
        motors_on_s=round(float(np.count_nonzero(on)) * row_period_us(t_us, log.params) * 1e-6, 3),
    )
    del on
    timeline = tuple(mode_timeline(t_us * 1e-6, mode))
    falls = tuple(m.start_s for m in timeline if m.mode == BalanceMode.FALLEN.name)
    return dataclasses.replace(
        about,
        run=run,
        signals=source,
        position_steps=tuple(position_steps),
        pitch_steps=tuple(_in_degrees(s) for s in pitch_steps),
        holding=holding,
        torque=torque,
        modes=timeline,
        falls=Falls(len(falls), falls),
        texts=tuple(
            TextLine(round(x.log_time_ns * 1e-9, 3), x.severity, x.text) for x in log.texts
        ),
        legs=mission_legs(log),
    )


def _fmt(v: Any, unit: str = "", digits: int = 3) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.{digits}g} {unit}".rstrip()
    return f"{v} {unit}".rstrip()


def describe(summary: Summary) -> list[str]:
    """The summary as lines for the terminal."""
    lines = [
        f"{summary.log}: {summary.source}"
        + (f", scenario {summary.scenario}" if summary.scenario else "")
    ]
    tq = summary.telemetry
    cut = "  (TRUNCATED: the writer did not finish)" if summary.truncated else ""
    lines.append(f"  duration {tq.duration_s:.2f} s ({tq.clock} clock){cut}")
    bs = tq.balance_state
    if bs:
        lines.append(
            f"  BALANCE_STATE every {bs.period_ms:g} ms: {counted(bs.segments, 'segment')}, "
            f"{counted(bs.gaps, 'gap')}"
            f" (longest {bs.longest_gap_s:g} s), {bs.samples_lost} samples lost "
            f"({bs.loss_percent:g} %),"
            f" {counted(bs.robot_restarts, 'robot restart')}"
        )
    if tq.receive_jitter is not None:
        j = tq.receive_jitter
        lines.append(f"  receive jitter: std {j.std_ms} ms, p99 {j.p99_ms} ms, max {j.max_ms} ms")
    if tq.robot_loop is not None:
        rl = tq.robot_loop
        lines.append(
            f"  robot loop: period error p99 {rl.period_err_p99_median_us} us (median window), "
            f"max {rl.period_err_max_us} us, {rl.overruns} overruns"
        )
    run, h, tqr, f = summary.run, summary.holding, summary.torque, summary.falls
    if run is None or h is None or tqr is None or f is None:
        lines.append(f"  {summary.note or ''}")
        return lines + summary.fence.describe()
    lines.append(f"  signals from the {summary.signals}; motors on at {_fmt(run.t0_s, 's')}")
    lines.append(
        f"  whole run: pitch settles in {_fmt(run.pitch_settling_s, 's')}, position in"
        f" {_fmt(run.position_settling_s, 's')}, max |pitch| "
        f"{_fmt(run.max_abs_pitch_deg, 'deg')},"
        f" max position error {_fmt(run.max_abs_position_error_m, 'm')}"
    )
    for kind, unit, steps in (
        ("position", "m", summary.position_steps),
        ("pitch", "deg", summary.pitch_steps),
    ):
        for s in steps:
            lines.append(
                f"  {kind} step at {s.t_s:.2f} s: {s.start:.3g} -> "
                f"{s.target:.3g} {unit},"
                f" settles in {_fmt(s.settling_s, 's')}, overshoot {_fmt(s.overshoot, unit)},"
                f" steady-state error {_fmt(s.steady_state_error, unit)}"
            )
    lines.append(
        f"  holding ({h.duration_s:g} s): pitch error RMS "
        f"{_fmt(h.rms_pitch_error_deg, 'deg')}, max"
        f" {_fmt(h.max_pitch_error_deg, 'deg')}; position error RMS "
        f"{_fmt(h.rms_position_error_m, 'm')},"
        f" max {_fmt(h.max_position_error_m, 'm')}"
    )
    lines.append(
        f"  torque: peak {_fmt(tqr.peak_total_nm, 'N m')} total, "
        f"{_fmt(tqr.peak_wheel_nm, 'N m')} per wheel,"
        f" RMS {_fmt(tqr.rms_total_nm, 'N m')}, saturated "
        f"{100 * tqr.saturated_fraction:.2f} % of {tqr.motors_on_s:g} s"
    )
    lines.append(
        f"  falls: {f.count}" + (f" at {', '.join(f'{v:g} s' for v in f.at_s)}" if f.count else "")
    )
    shown = summary.modes[:12]
    lines.append(
        "  modes: "
        + ", ".join(f"{m.mode} {m.start_s:.2f}-{m.end_s:.2f} s" for m in shown)
        + (" ..." if len(summary.modes) > len(shown) else "")
    )
    lines += summary.fence.describe()
    if summary.legs is not None:
        lines += describe_legs(summary.legs)
    for p in summary.problems:
        lines.append(f"  problem: {p}")
    return lines
