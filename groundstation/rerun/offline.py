"""A whole log in Rerun: each entity's whole column in one ``send_columns`` call.

The input is a log's columns (message name -> field -> numpy array, shape (n,), plus a
``log_time_ns`` column), as :func:`protocol.mcaplog.read_log` and
:func:`protocol.mcaplog.columns` give them; :func:`load_log` builds them from a file. They
go through the same :class:`~groundstation.rerun.mapping.EntityMapper` as the live feed.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Final

import numpy as np

from groundstation.rerun.errors import RerunUsageError
from groundstation.rerun.mapping import FIELDS, MAPPED_TYPES, EntityMapper
from groundstation.rerun.robot3d import RobotGeometry
from groundstation.rerun.sink import Sink
from groundstation.rerun.timebase import Table, log_tables
from protocol.mcaplog import LogContents, LogRecord, columns, read_log

#: The channel every view but the events needs.
REQUIRED: Final = "BALANCE_STATE"


@dataclass(frozen=True)
class LogView:
    """A log ready to show: its timed tables (message name -> Table), what it is, and the
    robot's dimensions from its parameters."""

    path: Path
    contents: LogContents
    tables: Mapping[str, Table]
    geometry: RobotGeometry
    counts: Mapping[str, int] = field(default_factory=dict)
    """Messages per type in the whole log, shown or not."""
    notes: list[str] = field(default_factory=list)
    """What will not be shown, and why (one line each)."""


def log_columns(
    records: list[LogRecord], names: tuple[str, ...]
) -> dict[str, dict[str, np.ndarray]]:
    """The columns of each message type in ``names`` that the records hold, each with its
    ``log_time_ns`` (int64 ns) beside the dialect's fields."""
    out: dict[str, dict[str, np.ndarray]] = {}
    for name in names:
        cols = columns(records, name)
        if cols:
            cols["log_time_ns"] = np.asarray(
                [r.log_time_ns for r in records if r.name == name], dtype=np.int64
            )
            out[name] = cols
    return out


def load_log(path: Path) -> LogView:
    """Read a log for viewing. Raises LogError for a file that is not a readable log and
    RerunUsageError for one without a usable BALANCE_STATE (naming what it does have); other
    message types without the fields the views read are left out, with a note."""
    contents, records = read_log(path)
    counts: dict[str, int] = {}
    for r in records:
        counts[r.name] = counts.get(r.name, 0) + 1
    if REQUIRED not in counts:
        has = ", ".join(sorted(counts)) or "no messages"
        raise RerunUsageError(
            f"{path}: no {REQUIRED} messages, which the pitch, position, yaw, torque, filter"
            f" and 3D views need (the log has {has})"
        )
    cols = log_columns(records, MAPPED_TYPES)
    notes = []
    for name in list(cols):
        missing = [f for f in FIELDS[name] if f not in cols[name]]
        if not missing:
            continue
        what = f"{path}: {name} has no field {', '.join(missing)} (another dialect version?)"
        if name == REQUIRED:
            raise RerunUsageError(what)
        notes.append(f"{what}: not shown")
        del cols[name]
    tables = log_tables(cols, contents.info.get("clock", "boot"))
    geometry = RobotGeometry.from_params(contents.params)
    return LogView(path, contents, tables, geometry, counts, notes)


def send_log(sink: Sink, log: LogView) -> dict[str, int]:
    """Send a whole log to ``sink``; the messages sent per type."""
    mapper = EntityMapper(log.geometry, log.contents.params)
    sink.log_static(mapper.static())
    sent: dict[str, int] = {}
    for name, table in log.tables.items():
        sink.send(mapper.map(name, table))
        sent[name] = len(table)
    return sent
