"""Robot time: the one definition of when, on the robot's clock, a logged message was.

- A message with a time of its own (``time_usec``, or ``time_boot_ms``) was at that time.
- In an on-board log (``boot`` clock) the log time is robot time already.
- In a recording (``unix`` clock: log time is receive time), a message without a time of
  its own (STATUSTEXT, COMMAND_ACK, PARAM_VALUE, HEARTBEAT) gets the robot time of the
  latest timed message received before it plus the receive time elapsed since
  (:func:`estimate_robot_ns`), so that an event sits on robot-time plots within a link
  latency of when it happened.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

#: Messages whose ``time_usec`` is the robot's clock and steady enough to time others by.
REFERENCE_TYPES: Final = ("BALANCE_STATE", "BALANCE_TRUTH", "BALANCE_SENSORS", "BALANCE_LOOP")


def own_robot_ns(columns: Mapping[str, NDArray[Any]]) -> NDArray[np.int64] | None:
    """Robot time (int64 ns since boot) from a message's own ``time_usec`` or
    ``time_boot_ms`` column; None for a message type that has neither."""
    if "time_usec" in columns:
        return np.asarray(columns["time_usec"], dtype=np.int64) * 1000
    if "time_boot_ms" in columns:
        return np.asarray(columns["time_boot_ms"], dtype=np.int64) * 1_000_000
    return None


def estimate_robot_ns(
    receive_ns: NDArray[np.int64],
    ref_receive_ns: NDArray[np.int64],
    ref_robot_ns: NDArray[np.int64],
) -> NDArray[np.int64]:
    """Robot time (int64 ns) of rows received at ``receive_ns``, from reference rows.

    Each row takes the robot time of the latest reference received at or before it, plus
    the receive time elapsed since; a row before every reference is timed from the first.
    ``ref_receive_ns`` must be sorted; all arrays are int64 ns, references non-empty.
    """
    at = np.searchsorted(ref_receive_ns, receive_ns, side="right") - 1
    at = np.clip(at, 0, len(ref_receive_ns) - 1)
    offset = ref_robot_ns[at] - ref_receive_ns[at]
    robot: NDArray[np.int64] = np.asarray(receive_ns, dtype=np.int64) + offset
    return robot


def reference(
    tables: Mapping[str, tuple[Mapping[str, NDArray[Any]], NDArray[np.int64]]],
) -> tuple[NDArray[np.int64], NDArray[np.int64]] | None:
    """(receive times sorted, their robot times) of the first reference type present in
    ``tables`` (message name -> (columns, receive times)); None when there is none."""
    for name in REFERENCE_TYPES:
        found = tables.get(name)
        if found is None or not len(found[1]):
            continue
        columns, receive_ns = found
        robot = own_robot_ns(columns)
        if robot is None:
            continue
        receive = np.asarray(receive_ns, dtype=np.int64)
        order = np.argsort(receive, kind="stable")
        return receive[order], robot[order]
    return None


def robot_times(
    tables: Mapping[str, tuple[Mapping[str, NDArray[Any]], NDArray[np.int64]]], clock: str
) -> dict[str, NDArray[np.int64] | None]:
    """Robot time of every row of each table (message name -> (columns, log times)) of a
    log on ``clock``; None for a table whose robot time cannot be known (a recording
    with no timed message to go by)."""
    out: dict[str, NDArray[np.int64] | None] = {}
    ref = reference(tables) if clock == "unix" else None
    for name, (columns, log_time_ns) in tables.items():
        robot = own_robot_ns(columns)
        if robot is None:
            if clock != "unix":
                robot = np.asarray(log_time_ns, dtype=np.int64)
            elif ref is not None:
                robot = estimate_robot_ns(np.asarray(log_time_ns, dtype=np.int64), *ref)
        out[name] = robot
    return out
