"""The columns of one message type: the one shape every consumer of telemetry takes.

A :class:`Table` is what the log reader returns per message type, what the Rerun feed
batches from the live link, and what the displays map; :data:`Telemetry` (message name
-> dialect field -> column) is the shape of a simulator run's columns and of
:meth:`protocol.log.reader.Log.telemetry`, so metrics and figures take a run and a log
alike.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from protocol.log.layout import Clock
from protocol.log.robot_time import own_robot_ns

Columns = dict[str, NDArray[Any]]
"""Dialect field -> column, shape (n,) each."""

Telemetry = dict[str, Columns]
"""Message name -> dialect field -> column (one row per message)."""


@dataclass
class Table:
    """The messages of one type, in file (or arrival) order.

    ``columns[field]`` shape (n,): float64 for float fields (holding the float32 values
    the wire carried), int64 for integers, object arrays for strings and arrays.
    ``log_time_ns`` and ``sequence`` shape (n,): the MCAP log time (on ``clock``: robot
    time since boot, or receive time since the Unix epoch) and sequence of each message.
    :attr:`robot_ns`: robot time of each row (int64 ns since boot), the one definition
    of :mod:`protocol.log.robot_time`; ``given_robot_ns`` holds it where it is not the
    rows' own (estimated from the messages that have one, or given with a live batch).
    """

    name: str
    columns: Columns
    log_time_ns: NDArray[np.int64]
    sequence: NDArray[np.int64]
    clock: Clock = "boot"
    given_robot_ns: NDArray[np.int64] | None = None
    topic: str = ""

    def __len__(self) -> int:
        return int(self.log_time_ns.shape[0])

    @property
    def robot_ns(self) -> NDArray[np.int64] | None:
        """Robot time of each row (int64 ns since boot): as given, else the rows' own
        (``time_usec``, ``time_boot_ms``), else, in an on-board log, the log time; None
        where it cannot be known (untimed rows of a recording with nothing to go by).
        Computed when asked, so a long log does not hold a copy of its clock."""
        if self.given_robot_ns is not None:
            return self.given_robot_ns
        own = own_robot_ns(self.columns)
        if own is not None:
            return own
        return self.log_time_ns if self.clock == "boot" else None

    @property
    def receive_ns(self) -> NDArray[np.int64] | None:
        """When the ground station received each row (ns since the Unix epoch); None for
        an on-board log, which has no receive time."""
        return self.log_time_ns if self.clock == "unix" else None

    @property
    def robot_time_us(self) -> NDArray[np.int64] | None:
        """The message's own robot time (us since boot), from ``time_usec`` or
        ``time_boot_ms``; None for a message type that carries neither."""
        own = own_robot_ns(self.columns)
        return None if own is None else own // 1000

    def take(self, rows: NDArray[Any] | slice) -> Table:
        """The table restricted to ``rows`` (an index array, a mask or a slice)."""
        return dataclasses.replace(
            self,
            columns={k: v[rows] for k, v in self.columns.items()},
            log_time_ns=self.log_time_ns[rows],
            sequence=self.sequence[rows],
            given_robot_ns=None if self.given_robot_ns is None else self.given_robot_ns[rows],
        )


def timed_table(
    columns: Columns,
    robot_ns: NDArray[np.int64] | None,
    receive_ns: NDArray[np.int64] | None,
    name: str = "",
) -> Table:
    """A table of rows known by their times alone (a live batch, a test's rows): robot
    time and, when given, receive time (which makes the table a ``unix``-clock one); one
    of the two must be given. The rows have no MCAP sequence (zeros)."""
    clock: Clock = "unix" if receive_ns is not None else "boot"
    log_time = receive_ns if receive_ns is not None else robot_ns
    if log_time is None:
        raise ValueError("a table needs robot or receive times")
    log_time = np.asarray(log_time, dtype=np.int64)
    robot = None if robot_ns is None else np.asarray(robot_ns, dtype=np.int64)
    sequence = np.zeros(log_time.shape[0], dtype=np.int64)
    return Table(name, dict(columns), log_time, sequence, clock, robot)
