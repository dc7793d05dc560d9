"""A whole log in Rerun: each entity's whole column in one ``send_columns`` call.

The log is read by the one reader (:func:`protocol.log.read_log`), only the message
types the views show; its tables go through the same
:class:`~groundstation.rerun.mapping.EntityMapper` as the live feed.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Final

import rerun.blueprint as rrb

from groundstation.rerun.blueprint import default_blueprint
from groundstation.rerun.errors import RerunUsageError
from groundstation.rerun.mapping import FIELDS, MAPPED_TYPES, EntityMapper
from groundstation.rerun.plane import log_extent
from groundstation.rerun.robot3d import RobotGeometry
from groundstation.rerun.sink import Sink
from protocol.errors import LogError
from protocol.log import Log, Table, read_log

#: The channel every view but the events needs.
REQUIRED: Final = "BALANCE_STATE"


@dataclass(frozen=True)
class LogView:
    """A log ready to show: its timed tables (message name -> Table), what it is, and the
    robot's dimensions from its parameters."""

    path: Path
    contents: Log
    tables: Mapping[str, Table]
    geometry: RobotGeometry
    counts: Mapping[str, int] = field(default_factory=dict)
    """Messages per type in the whole log, shown or not."""
    notes: list[str] = field(default_factory=list)
    """What will not be shown, and why (one line each)."""


def load_log(path: Path) -> LogView:
    """Read a log for viewing. Raises RerunUsageError (a usage error) for a file that is
    not a readable log, and for one without a usable BALANCE_STATE (naming what it does have); other
    message types without the fields the views read are left out, with a note."""
    try:
        contents = read_log(path, MAPPED_TYPES)
    except LogError as exc:  # missing, unreadable or not MCAP: a file it cannot use
        raise RerunUsageError(str(exc)) from None
    counts = contents.counts()
    if REQUIRED not in counts:
        has = ", ".join(sorted(counts)) or "no messages"
        raise RerunUsageError(
            f"{path}: no {REQUIRED} messages, which the pitch, position, yaw, torque, filter"
            f" and 3D views need (the log has {has})"
        )
    tables = {n: t for n, t in contents.tables.items() if n in MAPPED_TYPES and len(t)}
    notes = []
    for name in list(tables):
        missing = [f for f in FIELDS[name] if f not in tables[name].columns]
        if not missing:
            continue
        what = f"{path}: {name} has no field {', '.join(missing)} (another dialect version?)"
        if name == REQUIRED:
            raise RerunUsageError(what)
        notes.append(f"{what}: not shown")
        del tables[name]
    geometry = RobotGeometry.from_params(contents.params)
    return LogView(path, contents, tables, geometry, counts, notes)


def view_blueprint(log: LogView) -> rrb.Blueprint:
    """The project's layout for ``log``: the view from above framed on where its plane
    lies (its track, and the path and fence it holds)."""
    return default_blueprint(plane=log_extent(log.tables, log.contents.params))


def send_log(sink: Sink, log: LogView) -> dict[str, int]:
    """Send a whole log to ``sink``; the messages sent per type."""
    mapper = EntityMapper(log.geometry, log.contents.params)
    sink.log_static(mapper.static())
    sent: dict[str, int] = {}
    for name, table in log.tables.items():
        sink.send(mapper.map(name, table))
        sent[name] = len(table)
    return sent
