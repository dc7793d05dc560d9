"""Rows of one message type as columns, and the two timelines they are shown on.

- ``robot_time`` (a duration): time since the robot booted, from the message's own
  ``time_usec`` (or ``time_boot_ms``). Plots read in robot time, so a late or bunched
  packet still lands where the robot measured it.
- ``receive_time`` (a timestamp): when the ground station received the message (a live
  feed, or the log time of a ground-station recording). An on-board log has none.

Messages without a time of their own (STATUSTEXT, COMMAND_ACK, PARAM_VALUE, HEARTBEAT)
get the robot time of the latest timed message received before them plus the receive
time elapsed since (:func:`estimate_robot_ns`), so that an event sits on the robot-time
plots within a link latency of when it happened. In an on-board log their log time is
robot time already.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Final

import numpy as np

ROBOT_TIME: Final = "robot_time"
RECEIVE_TIME: Final = "receive_time"

#: Messages whose ``time_usec`` is the robot's clock and steady enough to time others by.
REFERENCE_TYPES: Final = ("BALANCE_STATE", "BALANCE_TRUTH", "BALANCE_SENSORS", "BALANCE_LOOP")


@dataclass(frozen=True)
class Table:
    """The rows of one message type: ``fields`` (dialect names, shape (n,) each) and times.

    ``robot_ns``: int64 ns since boot, shape (n,), or None if unknown for every row.
    ``receive_ns``: int64 ns since the Unix epoch, shape (n,), or None (on-board logs).
    """

    fields: Mapping[str, np.ndarray]
    robot_ns: np.ndarray | None
    receive_ns: np.ndarray | None

    def __len__(self) -> int:
        for times in (self.robot_ns, self.receive_ns):
            if times is not None:
                return len(times)
        return len(next(iter(self.fields.values()))) if self.fields else 0

    def take(self, rows: np.ndarray) -> Table:
        """The rows selected by ``rows`` (a boolean mask or indices)."""
        return Table(
            {k: v[rows] for k, v in self.fields.items()},
            None if self.robot_ns is None else self.robot_ns[rows],
            None if self.receive_ns is None else self.receive_ns[rows],
        )


def own_robot_ns(fields: Mapping[str, np.ndarray]) -> np.ndarray | None:
    """Robot time (int64 ns) from a message's own ``time_usec`` or ``time_boot_ms``."""
    if "time_usec" in fields:
        return np.asarray(fields["time_usec"], dtype=np.int64) * 1000
    if "time_boot_ms" in fields:
        return np.asarray(fields["time_boot_ms"], dtype=np.int64) * 1_000_000
    return None


def estimate_robot_ns(
    receive_ns: np.ndarray, ref_receive_ns: np.ndarray, ref_robot_ns: np.ndarray
) -> np.ndarray:
    """Robot time (int64 ns) of rows received at ``receive_ns``, from reference rows.

    Each row takes the robot time of the latest reference received at or before it, plus
    the receive time elapsed since; a row before every reference is timed from the first.
    ``ref_receive_ns`` must be sorted; all arrays are int64 ns, references non-empty.
    """
    at = np.searchsorted(ref_receive_ns, receive_ns, side="right") - 1
    at = np.clip(at, 0, len(ref_receive_ns) - 1)
    offset = ref_robot_ns[at] - ref_receive_ns[at]
    robot: np.ndarray = np.asarray(receive_ns, dtype=np.int64) + offset
    return robot


def log_tables(tables: Mapping[str, Mapping[str, np.ndarray]], clock: str) -> dict[str, Table]:
    """Tables of a log's columns, timed: ``tables`` maps a message name to its fields,
    each with a ``log_time_ns`` column (int64); ``clock`` is the log's (``boot``: an
    on-board log, log time is robot time; ``unix``: a recording, log time is receive time).
    """
    out: dict[str, Table] = {}
    if clock != "unix":
        for name, cols in tables.items():
            fields = {k: v for k, v in cols.items() if k != "log_time_ns"}
            robot = own_robot_ns(fields)
            if robot is None:
                robot = np.asarray(cols["log_time_ns"], dtype=np.int64)
            out[name] = Table(fields, robot, None)
        return out
    reference = _reference(tables)
    for name, cols in tables.items():
        fields = {k: v for k, v in cols.items() if k != "log_time_ns"}
        receive = np.asarray(cols["log_time_ns"], dtype=np.int64)
        robot = own_robot_ns(fields)
        if robot is None and reference is not None:
            robot = estimate_robot_ns(receive, *reference)
        out[name] = Table(fields, robot, receive)
    return out


def _reference(
    tables: Mapping[str, Mapping[str, np.ndarray]],
) -> tuple[np.ndarray, np.ndarray] | None:
    for name in REFERENCE_TYPES:
        cols = tables.get(name)
        if cols is not None and len(cols.get("log_time_ns", ())):
            receive = np.asarray(cols["log_time_ns"], dtype=np.int64)
            robot = own_robot_ns(cols)
            assert robot is not None
            order = np.argsort(receive, kind="stable")
            return receive[order], robot[order]
    return None
