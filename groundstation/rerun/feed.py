"""The live Rerun feed: decoded messages in, a batch of columns out every 50 ms.

:class:`RerunFeed` has the shape of :mod:`protocol.services`: it is fed
``Received(time, peer, msg)`` items (:meth:`~RerunFeed.on_message`), does its timed work
in :meth:`~RerunFeed.tick` and has no socket or thread of its own. It keeps each message
type's rows as columns and, every ``interval_s``, hands them as
:class:`~protocol.log.Table` s to ``submit`` (a
:class:`~groundstation.rerun.worker.RerunWorker`'s, which never blocks). Each row carries
its receive time and its robot time (its own ``time_usec``, or for untimed messages the
latest timed message's robot time plus the receive time since, by
:func:`protocol.log.robot_time.estimate_robot_ns`, as a log's tables are; before any
timed message, none).

:class:`LiveRerun` is the shell around one: the worker, and the consumer's shape
(``feed``, ``tick``, ``close``) that a ground-station session pumps messages into; or a
thread of its own that drains a :class:`~protocol.client.Subscription` (which itself
drops the oldest when it falls behind, so the link never waits).
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np

from groundstation.rerun.blueprint import default_blueprint
from groundstation.rerun.mapping import MAPPED_TYPES, EntityMapper
from groundstation.rerun.mode import RerunMode, SinkKind
from groundstation.rerun.robot3d import RobotGeometry
from groundstation.rerun.sink import Sink, open_sink
from groundstation.rerun.worker import MAX_BATCHES, RerunWorker, Tables, WorkerStats
from protocol.client import Received, Subscription
from protocol.log.robot_time import REFERENCE_TYPES, estimate_robot_ns
from protocol.log.table import Table, timed_table
from protocol.messages import message_classes

#: How often the feed hands a batch over (s): 10 rows of a 200 Hz stream, for a viewer.
INTERVAL_S: Final = 0.05
#: For a file nobody watches live: each chunk costs rerun about 1.5 KB and a call, so a
#: second's rows in one chunk make the file about ten times smaller.
FILE_INTERVAL_S: Final = 1.0
Clock = Callable[[], float]


@dataclass
class _Rows:
    """One message type's rows so far, column by column."""

    names: list[str]
    dtypes: list[Any]
    values: list[list[Any]]
    robot_ns: list[int]
    receive_ns: list[int]


class RerunFeed:
    """Sans-I/O: batches decoded messages into timed tables (see the module docstring).

    ``types`` are the message names kept (the mapping's, by default); ``fed`` counts the
    messages kept per type.
    """

    def __init__(
        self,
        submit: Callable[[Tables], None],
        *,
        interval_s: float = INTERVAL_S,
        types: Iterable[str] = MAPPED_TYPES,
    ):
        self._submit = submit
        self.interval_s = interval_s
        classes = message_classes()
        self._types = {name: classes[name] for name in types}
        self._rows: dict[str, _Rows] = {}
        # The timed messages to time the others by: the latest of earlier batches, then
        # this batch's, as (receive, robot) ns.
        self._refs: list[tuple[int, int]] = []
        self._last_flush: float | None = None
        self.fed: dict[str, int] = {}

    def on_message(self, item: Received) -> None:
        """Keep one received message (other types are ignored)."""
        msg = item.msg
        name = msg.get_type()
        cls = self._types.get(name)
        if cls is None:
            return
        rows = self._rows.get(name)
        if rows is None:
            names = list(cls.fieldnames)
            rows = self._rows[name] = _Rows(
                names,
                [_dtype(t) for t in cls.fieldtypes],
                [[] for _ in names],
                [],
                [],
            )
        for column, field in zip(rows.values, rows.names, strict=True):
            column.append(getattr(msg, field))
        receive_ns = round(item.time * 1e9)
        rows.receive_ns.append(receive_ns)
        own = getattr(msg, "time_usec", None)
        robot_ns = -1  # untimed: estimated from the references at the flush
        if own is not None:
            robot_ns = int(own) * 1000
            if name in REFERENCE_TYPES:
                self._refs.append((receive_ns, robot_ns))
        rows.robot_ns.append(robot_ns)
        self.fed[name] = self.fed.get(name, 0) + 1

    def tick(self, now: float) -> None:
        """Hand over the rows kept so far if ``interval_s`` passed since the last time."""
        if self._last_flush is None:
            self._last_flush = now
        elif now - self._last_flush >= self.interval_s:
            self._last_flush = now
            self.flush()

    def flush(self) -> None:
        """Hand over every row kept so far, now."""
        tables: list[tuple[str, Table]] = []
        refs = np.asarray(sorted(self._refs), dtype=np.int64).reshape(-1, 2)
        self._refs = [(int(refs[-1, 0]), int(refs[-1, 1]))] if len(refs) else []
        for name, rows in self._rows.items():
            if not rows.receive_ns:
                continue
            fields = {
                n: np.asarray(v, dtype=d)
                for n, v, d in zip(rows.names, rows.values, rows.dtypes, strict=True)
            }
            table = timed_table(
                fields,
                np.asarray(rows.robot_ns, dtype=np.int64),
                np.asarray(rows.receive_ns, dtype=np.int64),
                name,
            )
            robot = table.given_robot_ns
            assert robot is not None and table.receive_ns is not None
            untimed = robot < 0
            if untimed.any() and len(refs):
                # Timed from the references received at or before them; none before the first.
                after = untimed & (table.receive_ns >= refs[0, 0])
                robot[after] = estimate_robot_ns(table.receive_ns[after], refs[:, 0], refs[:, 1])
            known = robot >= 0
            if not known.all():
                unknown = table.take(~known)
                tables.append((name, dataclasses.replace(unknown, given_robot_ns=None)))
                table = table.take(known)
            if len(table):
                tables.append((name, table))
            for column in rows.values:
                column.clear()
            rows.robot_ns.clear()
            rows.receive_ns.clear()
        if tables:
            self._submit(tables)


def _dtype(ftype: str) -> Any:
    base = ftype.split("[")[0]
    if "[" in ftype and base != "char":
        return object
    if base.startswith(("float", "double")):
        return np.float64
    if base == "char":
        return object
    return np.int64


def follow(
    sub: Subscription,
    feed: RerunFeed,
    stop: threading.Event,
    clock: Clock = time.monotonic,
    worker: RerunWorker | None = None,
) -> None:
    """Feed ``feed`` from ``sub`` until ``stop`` is set or the subscription closes; then
    feed what is still queued and flush.

    It wakes once per ``feed.interval_s`` and takes everything queued since, not once per
    message: a batch goes out per interval anyway, and beside a dashboard and a recorder
    each wake-up costs a thread switch and the GIL (a 200 Hz robot sends ~270 messages/s).
    Once ``worker`` could not open its sink (no viewer there), what comes is counted as
    dropped straight away rather than batched for nobody.
    """
    while True:
        stopping = stop.wait(feed.interval_s)
        items = sub.drain()
        if worker is not None and worker.failed:
            worker.discard(len(items))
        else:
            for item in items:
                feed.on_message(item)
        if stopping or sub.closed:
            break
        feed.tick(clock())
    feed.flush()


class LiveRerun:
    """Live messages streamed to Rerun: a :class:`RerunFeed` handing batches to a
    :class:`RerunWorker` that opens ``mode``'s sink.

    It has the shape of a ground-station consumer (``feed(item)``, ``tick(now)``,
    ``close()``), for whatever pumps messages into it; :meth:`follow` pumps a plain
    :class:`~protocol.client.Subscription` on a thread of its own. Feed and tick it from
    one thread. The sink is opened on the worker's thread: :meth:`wait_open` tells where
    the data goes (and any note, such as spawn saving for want of a display), ``stats()``
    why it could not be opened, and the counts (final once :meth:`close`, which is bounded,
    returns).
    ``interval_s`` defaults to :data:`INTERVAL_S` for a viewer and :data:`FILE_INTERVAL_S`
    for a file (``save``, or ``spawn`` saving for want of a display).
    """

    def __init__(
        self,
        mode: RerunMode,
        *,
        fallback: Path,
        recording_name: str,
        geometry: RobotGeometry | None = None,
        params: Mapping[str, float] | None = None,
        check: bool = True,
        interval_s: float | None = None,
        max_batches: int = MAX_BATCHES,
    ):
        chosen = interval_s
        if interval_s is None:
            interval_s = FILE_INTERVAL_S if mode.kind is SinkKind.SAVE else INTERVAL_S
        blueprint = default_blueprint(live=True)

        def opener() -> Sink:
            sink = open_sink(
                mode,
                blueprint=blueprint,
                fallback=fallback,
                recording_name=recording_name,
                check=check,
            )
            if chosen is None and sink.kind is SinkKind.SAVE:  # spawn saving, too
                self.rows.interval_s = FILE_INTERVAL_S
            return sink

        mapper = EntityMapper(geometry or RobotGeometry.from_params(params or {}), params)
        # The feed first: the worker's thread opens the sink (and may set the feed's
        # interval) as soon as it starts.
        self.rows = RerunFeed(lambda tables: self.worker.submit(tables), interval_s=interval_s)
        self.worker = RerunWorker(opener, mapper, max_batches=max_batches)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # -- the consumer's shape ------------------------------------------------------------

    def feed(self, item: Received) -> None:
        """One decoded message with its receive time (never blocks)."""
        self.rows.on_message(item)

    def tick(self, now: float) -> None:
        """Hand over a batch if one is due (``now``: any clock in seconds)."""
        self.rows.tick(now)

    def close(self, timeout_s: float = 2.0) -> None:
        """Stop following, send what is batched and close the sink (each step bounded);
        :meth:`stats` then holds the final counts."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
        else:
            self.rows.flush()
        self.worker.close(timeout_s)

    # -- on its own ----------------------------------------------------------------------

    def follow(self, sub: Subscription) -> None:
        """Feed from ``sub`` on a thread of its own until :meth:`close`."""
        self._thread = threading.Thread(
            target=follow,
            args=(sub, self.rows, self._stop, time.monotonic, self.worker),
            name="rerun-feed",
            daemon=True,
        )
        self._thread.start()

    def wait_open(self, timeout_s: float = 10.0) -> Sink | None:
        return self.worker.wait_open(timeout_s)

    def stats(self) -> WorkerStats:
        return self.worker.stats()

    def __enter__(self) -> LiveRerun:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
