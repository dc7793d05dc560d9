"""A downloaded on-board log and a recording of the same session, joined on robot time.

The robot's on-board log (``log download``) has every tick while it was armed; the
ground station's recording has what the link carried, before, between and after the
armings too. :func:`join_on_robot_time` makes one log of them: for each message type,
the on-board rows, and the recording's rows at robot times the on-board log lacks, in
robot time (the recording's receive times are dropped: the joined log's clock is the
robot's). Parameters, their changes and the robot's texts are the on-board log's, whose
stamps are robot time. The on-board log's file order is kept (its sequence numbers,
scaled by :data:`SPREAD`, with the recording's rows numbered in between), so a parameter
change applies from the same row as in the on-board log alone.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from analysis.errors import MissingDataError
from analysis.load import Log, Table
from protocol.log.reader import Wanted

_ROBOT_SIDE = ("PARAM_VALUE", "STATUSTEXT")
#: The on-board log's sequence numbers are multiplied by this in the joined log.
SPREAD = 1_000_000


def _span_s(log: Log) -> tuple[float, float] | None:
    table = log.tables.get("BALANCE_STATE")
    if table is None or len(table) == 0 or "time_usec" not in table.columns:
        return None
    t = np.asarray(table.columns["time_usec"], dtype=np.int64)
    return float(t.min()) * 1e-6, float(t.max()) * 1e-6


def join_on_robot_time(onboard: Log, recording: Log) -> Log:
    """One log of ``onboard`` (clock ``boot``) and ``recording`` (clock ``unix``) of the
    same session. Raises MissingDataError when they are not those, or do not overlap in
    robot time (not one session, or the robot restarted between them)."""
    if onboard.clock != "boot" or recording.clock != "unix":
        onboard, recording = recording, onboard
    if onboard.clock != "boot" or recording.clock != "unix":
        raise MissingDataError(
            f"{onboard.path}, {recording.path}: give the robot's on-board log (clock boot)"
            " and a ground-station recording (clock unix) of the same session"
        )
    a, b = _span_s(onboard), _span_s(recording)
    if a is None or b is None or a[1] < b[0] or b[1] < a[0]:
        where = ", ".join(
            f"{log.path} {s[0]:.1f}-{s[1]:.1f} s" if s else f"{log.path} no BALANCE_STATE"
            for log, s in ((onboard, a), (recording, b))
        )
        raise MissingDataError(f"not one session: their robot times do not overlap ({where})")
    tables: dict[str, Table] = {}
    for name in sorted(set(onboard.tables) | set(recording.tables)):
        on, rec = onboard.tables.get(name), recording.tables.get(name)
        if name in _ROBOT_SIDE:
            if on is not None:
                tables[name] = on
            continue
        tables[name] = _merge(name, on, rec)
    return Log(
        path=f"{onboard.path} + {recording.path}",
        info={**onboard.info, "joined_with": recording.path},
        params=dict(onboard.params) or dict(recording.params),
        tables=tables,
        channels=onboard.channels,
        param_changes=[
            dataclasses.replace(c, sequence=c.sequence * SPREAD) for c in onboard.param_changes
        ],
        texts=onboard.texts,
        size_bytes=onboard.size_bytes + recording.size_bytes,
    )


def _merge(name: str, on: Table | None, rec: Table | None) -> Table:
    parts: list[tuple[Table, np.ndarray]] = []
    for table in (on, rec):
        if table is None or len(table) == 0:
            continue
        robot = table.robot_ns
        if robot is None:
            continue
        parts.append((table, np.asarray(robot, dtype=np.int64)))
    if not parts:
        base = on if on is not None else rec
        assert base is not None
        return base
    first, first_t = parts[0]
    keep_t = [first_t]
    keep = [first]
    from_first = [np.ones(first_t.size, dtype=np.bool_)]
    for table, t in parts[1:]:
        new = ~np.isin(t, first_t)
        keep.append(table.take(new))
        keep_t.append(t[new])
        from_first.append(np.zeros(int(new.sum()), dtype=np.bool_))
    names = [c for c in first.columns if all(c in k.columns for k in keep)]
    t = np.concatenate(keep_t)
    order = np.argsort(t, kind="stable")
    cols = {c: np.concatenate([np.asarray(k.columns[c]) for k in keep])[order] for c in names}
    robot = t[order]
    mine = np.concatenate(from_first)[order]
    seq = np.zeros(robot.size, dtype=np.int64)
    seq[mine] = first.sequence.astype(np.int64) * SPREAD if first is on else 0
    # The recording's rows: numbered after the on-board row before them.
    last = np.maximum.accumulate(np.where(mine, seq, 0))
    count = np.arange(robot.size) - np.maximum.accumulate(np.where(mine, np.arange(robot.size), -1))
    seq = np.where(mine, seq, last + count)
    return Table(name, cols, robot, seq, clock="boot", topic=first.topic)


def load_joined(a: str | Path, b: str | Path, messages: Wanted = None) -> Log:
    """Two logs of one session read and joined (:func:`join_on_robot_time`)."""
    from analysis.load.streamed import load_streamed

    return join_on_robot_time(load_streamed(a, messages), load_streamed(b, messages))
