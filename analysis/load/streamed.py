"""A log read chunk by chunk into compact columns: what a long log's analysis holds.

:func:`load_streamed` is :func:`analysis.load.load_log` in less memory: it walks the log
with :func:`protocol.log.stream_log`, one chunk decoded at a time, and keeps of each
chunk only the fields asked for, a float column as float32 where every value of it is
one (the wire's float32 fields, which the reader holds as float64), an integer column
but for a time in the smallest integer that holds its values (:func:`narrow_int`), so an
hour's columns take about half of what the whole-log reader's do, and none of its
doubling buffers.
Each consumer converts what it computes with to float64 (``np.asarray(c, dtype=float)``)
as it does for the reader's columns: the values are the same, so are the results.
"""

from __future__ import annotations

from collections.abc import Collection
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from analysis.errors import LogFileError
from protocol.errors import LogError
from protocol.log import reader
from protocol.log.reader import Progress, Wanted
from protocol.log.table import Table


def compact(column: NDArray[Any]) -> NDArray[Any]:
    """``column`` as float32 when it is a float64 column of float32 values (NaN kept),
    else as it is."""
    if column.dtype != np.float64:
        return column
    narrow = column.astype(np.float32)
    same = np.array_equal(narrow, column, equal_nan=True)
    return narrow if same else column


def narrow_int(name: str, column: NDArray[Any]) -> NDArray[Any]:
    """An int64 column in the smallest signed integer that holds its values (a mode, a
    set of flags: one byte, not eight), but for a time (``time_usec``, ``time_boot_ms``),
    which a consumer scales; any other column as it is."""
    if column.dtype != np.int64 or column.size == 0 or "time" in name:
        return column
    lo, hi = int(column.min()), int(column.max())
    for t in (np.int8, np.int16, np.int32):
        info = np.iinfo(t)
        if info.min <= lo and hi <= info.max:
            return column.astype(t)
    return column


def _empty(n: int, dtype: np.dtype[Any]) -> NDArray[Any]:
    return np.full(n, np.nan, dtype=dtype) if dtype.kind == "f" else np.zeros(n, dtype=dtype)


class _Columns:
    """The rows of one message type, written chunk by chunk into columns allocated once
    for the count the file's summary gives (grown by doubling past it, or without one):
    a column is one block of memory, not a chunk's worth of small ones that the
    allocator could not give back."""

    def __init__(self, first: Table, capacity: int, sequences: bool = True) -> None:
        self.name, self.topic, self.clock = first.name, first.topic, first.clock
        self.n = 0
        self.cap = max(capacity, len(first), 16)
        self.cols: dict[str, NDArray[Any]] = {}
        self.log_time = np.empty(self.cap, dtype=np.int64)
        self.sequences = sequences
        # Without sequences, zeros that are never written: pages the process never touches.
        self.sequence = (np.empty if sequences else np.zeros)(self.cap, dtype=np.int64)
        self.robot: NDArray[np.int64] | None = (
            np.empty(self.cap, dtype=np.int64) if first.given_robot_ns is not None else None
        )

    def _grow(self, need: int) -> None:
        cap = max(2 * self.cap, need)

        def grown(a: NDArray[Any]) -> NDArray[Any]:
            out = np.empty(cap, dtype=a.dtype)
            out[: self.n] = a[: self.n]
            return out

        self.cols = {k: grown(v) for k, v in self.cols.items()}
        self.log_time = grown(self.log_time)
        self.sequence = grown(self.sequence) if self.sequences else np.zeros(cap, np.int64)
        if self.robot is not None:
            self.robot = grown(self.robot)
        self.cap = cap

    def add(self, t: Table) -> None:
        m = len(t)
        if self.n + m > self.cap:
            self._grow(self.n + m)
        lo, hi = self.n, self.n + m
        for k, v in t.columns.items():
            part = narrow_int(k, compact(v))
            col = self.cols.get(k)
            if col is None:
                # A field first seen here: the rows before had none.
                col = self.cols[k] = _empty(self.cap, part.dtype)
            elif col.dtype != part.dtype:
                # A value the column's type cannot hold (float32, a narrow integer): the
                # column is of the wider type from now on.
                wide = np.promote_types(col.dtype, part.dtype)
                if wide != col.dtype:
                    col = self.cols[k] = col.astype(wide)
            col[lo:hi] = part
        for k, col in self.cols.items():
            if k not in t.columns:
                col[lo:hi] = _empty(m, col.dtype)
        self.log_time[lo:hi] = t.log_time_ns
        if self.sequences:
            self.sequence[lo:hi] = t.sequence
        if self.robot is not None:
            if t.given_robot_ns is None:
                self.robot = None
            else:
                self.robot[lo:hi] = t.given_robot_ns
        self.n = hi

    def table(self) -> Table:
        n = self.n

        def done(a: NDArray[Any]) -> NDArray[Any]:
            return a if a.shape[0] == n else a[:n].copy()

        cols = {k: done(self.cols.pop(k)) for k in list(self.cols)}
        return Table(
            self.name,
            cols,
            done(self.log_time),
            done(self.sequence) if self.sequences else np.zeros(n, dtype=np.int64),
            self.clock,
            None if self.robot is None else done(self.robot),
            self.topic,
        )


def topic_counts(path: str | Path) -> dict[str, int]:
    """Messages per topic in the file's summary (empty without one), at most one a byte:
    a damaged count must not ask for more memory than the file could hold."""
    from protocol.log.records import file_size, read_summary

    try:
        with open(path, "rb") as f:
            size = file_size(f)
            summary = read_summary(f, size)
    except OSError:
        return {}
    if summary is None:
        return {}
    out: dict[str, int] = {}
    for cid, count in summary.message_counts.items():
        ch = summary.channels.get(cid)
        if ch is not None:
            out[ch.topic] = out.get(ch.topic, 0) + min(count, size)
    return out


def load_streamed(
    path: str | Path,
    messages: Wanted = None,
    *,
    progress: Progress | None = None,
    sequences: bool | Collection[str] = True,
) -> Any:
    """The :class:`~analysis.load.Log` of :func:`~analysis.load.load_log`, read chunk by
    chunk into compact columns (see the module docstring). Raises as load_log does.

    ``sequences`` False (or the names of the only message types whose sequences are
    wanted) for a consumer that never looks at the rows' MCAP sequence: the other
    tables' ``sequence`` is zeros (as a table of timed rows has), which take no memory."""
    from analysis.load import Log

    joined: dict[str, _Columns] = {}
    counts = topic_counts(path)
    chunks = reader.stream_log(path, messages, progress=progress)
    try:
        while True:
            try:
                tables = next(chunks)
            except StopIteration as done:
                whole: reader.Log = done.value
                break
            for name, t in tables.items():
                if name not in joined:
                    keep = sequences if isinstance(sequences, bool) else name in sequences
                    joined[name] = _Columns(t, counts.get(t.topic, 0), keep)
                joined[name].add(t)
    except LogError as exc:
        raise LogFileError(str(exc)) from None
    log = Log(**{f: getattr(whole, f) for f in _LOG_FIELDS})
    log.tables = {name: joined.pop(name).table() for name in list(joined)}
    log.param_changes = whole.param_changes
    log.texts = whole.texts
    return log


_LOG_FIELDS = (
    "path",
    "info",
    "params",
    "tables",
    "channels",
    "raw_frames",
    "truncated",
    "problems",
    "bad_messages",
    "size_bytes",
    "max_channel_id",
    "max_schema_id",
    "metadata",
)
