"""Several logs overlaid in one Rerun recording: ``log compare FILE... --rerun MODE``.

Each run goes through the same :class:`~groundstation.rerun.mapping.EntityMapper` as
``log view``, under an entity prefix of its own, ``/runs/<name>`` (the file's stem,
made a valid path part and unique), so that one plot shows every run's pitch, another
every run's position, each run in its own colour and named in the legend. Time is
counted from when each run's motors engaged (its first BALANCE_STATE with MOTORS_ON),
as ``log compare``'s table and figure count it, so runs started at different moments
line up on ``robot_time``; the receive time is left out, since it would not. The 3D
robot is left out too: one robot per run on one floor reads as a crowd, not a
comparison.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any, Final

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from groundstation.rerun import entities as e
from groundstation.rerun.mapping import EntityMapper
from groundstation.rerun.offline import REQUIRED, LogView
from groundstation.rerun.sink import Sink
from groundstation.rerun.timebase import ROBOT_TIME
from protocol.log.table import Table, timed_table
from protocol.messages import StateFlags

RUNS: Final = "/runs"
#: One colour per run, in order (repeating after six), readable on Rerun's dark theme.
RUN_COLORS: Final[tuple[e.Color, ...]] = (
    (80, 160, 255),
    (255, 165, 40),
    (90, 210, 110),
    (240, 90, 90),
    (190, 130, 255),
    (230, 220, 90),
)
#: The series each run shows, by plot: (view name, entity suffixes).
PLOTS: Final = (
    ("Pitch [deg]", (e.PITCH.path, e.PITCH_TRUE.path, e.PITCH_REF.path)),
    ("Position [m]", (e.POSITION.path, e.POSITION_TRUE.path, e.POSITION_REF.path)),
    ("Yaw [deg]", (e.YAW.path, e.YAW_TRUE.path)),
    ("Wheel torque [N m]", (e.TORQUE_LEFT.path, e.TORQUE_RIGHT.path)),
    ("Filter innovation [deg]", (e.INNOVATION.path,)),
)
_SHOWN: Final = {s for _name, paths in PLOTS for s in paths}


@dataclass(frozen=True)
class Run:
    """One log in the overlay: its entity prefix, legend label and colour."""

    prefix: str
    label: str
    color: e.Color


def runs_of(logs: Sequence[LogView]) -> list[Run]:
    """The prefix, label and colour of each log, in order; prefixes are unique."""
    out: list[Run] = []
    taken: set[str] = set()
    for i, log in enumerate(logs):
        base = re.sub(r"[^A-Za-z0-9_-]+", "_", log.path.stem) or "run"
        name, k = base, 2
        while name in taken:
            name, k = f"{base}_{k}", k + 1
        taken.add(name)
        out.append(Run(f"{RUNS}/{name}", log.path.name, RUN_COLORS[i % len(RUN_COLORS)]))
    return out


def engaged_ns(log: LogView) -> int:
    """Robot time (ns) when the motors engaged: the first BALANCE_STATE with MOTORS_ON,
    else the first BALANCE_STATE."""
    state = log.tables[REQUIRED]
    assert state.robot_ns is not None  # BALANCE_STATE carries its own time_usec
    flags = np.asarray(state.columns["flags"], dtype=np.int64)
    on = np.flatnonzero(flags & int(StateFlags.MOTORS_ON))
    return int(state.robot_ns[on[0]] if on.size else state.robot_ns[0])


def _aligned(table: Table, t0_ns: int) -> Table | None:
    if table.robot_ns is None:
        return None
    return timed_table(table.columns, table.robot_ns - t0_ns, None, table.name)


def _dim(color: e.Color, share: float) -> e.Color:
    r, g, b = (round(c * share) for c in color)
    return (r, g, b)


def _static(run: Run) -> list[tuple[str, Any]]:
    """Each shown series of ``run`` in its colour: the estimate bold, truth thinner, the
    reference dimmed."""
    out: list[tuple[str, Any]] = []
    for s in e.SERIES:
        if s.path not in _SHOWN:
            continue
        color, width = run.color, 2.0
        if s in (e.PITCH_REF, e.POSITION_REF, e.YAW_REF, e.TORQUE_RIGHT):
            color, width = _dim(run.color, 0.6), 1.5
        elif s in (e.PITCH_TRUE, e.POSITION_TRUE, e.YAW_TRUE):
            width = 1.0
        series = rr.SeriesLines(names=f"{run.label}: {s.name}", colors=[color], widths=[width])
        out.append((run.prefix + s.path, series))
    return out


def send_runs(sink: Sink, logs: Sequence[LogView]) -> dict[str, int]:
    """Send each log under its own prefix (see the module docstring); the BALANCE_STATE
    rows sent per run prefix."""
    sent: dict[str, int] = {}
    for run, log in zip(runs_of(logs), logs, strict=True):
        mapper = EntityMapper(log.geometry, log.contents.params)
        lanes = [(run.prefix + path, arch) for path, arch in mapper.static() if path == e.MODE]
        sink.log_static(_static(run) + lanes)
        t0 = engaged_ns(log)
        for name, table in log.tables.items():
            aligned = _aligned(table, t0)
            if aligned is None:
                continue
            batches = [
                replace(b, entity=run.prefix + b.entity)
                for b in mapper.map(name, aligned)
                if not b.entity.startswith(e.WORLD)
            ]
            sink.send(batches)
            if name == REQUIRED:
                sent[run.prefix] = len(aligned)
    return sent


def compare_blueprint(runs: Sequence[Run]) -> rrb.Blueprint:
    """One plot per quantity with every run in it, the runs' mode lanes and events."""
    axis = rrb.TimeAxis(link="LinkToGlobal")
    plots = [
        rrb.TimeSeriesView(
            name=name,
            origin=RUNS,
            contents=[r.prefix + p for r in runs for p in paths],
            axis_x=axis,
            plot_legend=rrb.PlotLegend(corner="LeftTop"),
        )
        for name, paths in PLOTS
    ]
    side = rrb.Vertical(
        rrb.StateTimelineView(
            name="Mode", origin=RUNS, contents=[r.prefix + e.MODE for r in runs], time_view=axis
        ),
        rrb.TextLogView(
            name="Events",
            origin=RUNS,
            contents=[f"{r.prefix}{e.EVENTS}/**" for r in runs],
        ),
        row_shares=[1, 2],
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                *plots[:2], rrb.Horizontal(*plots[2:4]), plots[4], row_shares=[3, 3, 2, 2]
            ),
            side,
            column_shares=[3, 1],
        ),
        rrb.TimePanel(state="collapsed", timeline=ROBOT_TIME),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        auto_views=False,
    )
