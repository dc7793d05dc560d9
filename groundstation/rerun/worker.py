"""The thread that owns a Rerun stream, behind a bounded queue that drops and counts.

Nothing upstream (the link's receive thread, the recorder, the live feed) ever waits on
Rerun: :meth:`RerunWorker.submit` only appends to a queue of at most ``max_batches``
batches, and when the queue is full the oldest batch is dropped and its messages counted.
That is what keeps a slow or absent viewer harmless. rerun-sdk itself does not: with no
viewer at a ``connect`` address it waits 5 s to connect, then buffers about 270 MiB and
blocks ``send_columns`` forever; here only this thread blocks, the queue stays bounded
and the drops are counted.

The sink is opened on this thread too (connecting may take those 5 s), and closed by
:meth:`RerunWorker.close` within a bounded time whatever state the thread is in.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Final

import rerun as rr

from groundstation.rerun.mapping import EntityMapper
from groundstation.rerun.sink import Sink
from protocol.log.table import Table

Tables = Sequence[tuple[str, Table]]
Clock = Callable[[], float]

#: 200 batches of 50 ms: 10 s of telemetry waiting at most (a few MB at 200 Hz).
MAX_BATCHES: Final = 200


@dataclass(frozen=True)
class WorkerStats:
    """What happened to the messages submitted so far.

    Messages (rows) ``submitted`` = ``sent`` (handed to Rerun) + ``dropped`` (the queue
    was full, the sink failed, or closing gave up on them) + ``queued`` (waiting) +
    ``in_flight`` (the send in progress). ``stalled_s``: how long that send has taken (0
    when idle): a viewer that stopped taking data shows as a stall that keeps growing.
    ``error``: why the sink could not be opened (everything is then dropped), or the first
    batch that could not be sent. ``delivered``: once closed, whether the sink took
    everything sent (None before).
    """

    submitted: int
    sent: int
    dropped: int
    queued: int
    in_flight: int
    stalled_s: float
    error: str | None
    delivered: bool | None


class RerunWorker:
    """Owns the sink ``open_sink`` returns; maps and sends submitted tables on its thread."""

    def __init__(
        self,
        open_sink: Callable[[], Sink],
        mapper: EntityMapper,
        *,
        max_batches: int = MAX_BATCHES,
        clock: Clock = time.monotonic,
    ):
        self._open_sink = open_sink
        self._mapper = mapper
        self._max_batches = max_batches
        self._clock = clock
        self._queue: deque[tuple[Tables, int]] = deque()
        self._cond = threading.Condition()
        self._stopping = False
        self._opened = threading.Event()
        self.sink: Sink | None = None
        self._error: str | None = None
        self._submitted = 0
        self._sent = 0
        self._dropped = 0
        self._busy_since: float | None = None
        self._in_flight = 0
        self._delivered: bool | None = None
        self._closed_sink = False
        self._close_timeout_s = 2.0
        self._thread = threading.Thread(target=self._run, name="rerun-worker", daemon=True)
        self._thread.start()

    # -- producer side (never blocks) ----------------------------------------------------

    def submit(self, tables: Tables) -> None:
        """Queue one batch of tables; drops the oldest batch if ``max_batches`` wait."""
        rows = sum(len(t) for _, t in tables)
        if rows == 0:
            return
        with self._cond:
            self._submitted += rows
            if self._stopping or (self._error is not None and self.sink is None):
                self._dropped += rows
                return
            if len(self._queue) >= self._max_batches:
                _, old = self._queue.popleft()
                self._dropped += old
            self._queue.append((tables, rows))
            self._cond.notify()

    @property
    def failed(self) -> bool:
        """The sink could not be opened: nothing will ever be sent."""
        with self._cond:
            return self._error is not None and self.sink is None and self._opened.is_set()

    def discard(self, rows: int) -> None:
        """Count ``rows`` the producer did not batch, as submitted and dropped (the sink
        has :attr:`failed`)."""
        with self._cond:
            self._submitted += rows
            self._dropped += rows

    def stats(self) -> WorkerStats:
        with self._cond:
            busy = self._busy_since
            return WorkerStats(
                submitted=self._submitted,
                sent=self._sent,
                dropped=self._dropped,
                queued=sum(rows for _, rows in self._queue),
                in_flight=self._in_flight,
                stalled_s=0.0 if busy is None else max(0.0, self._clock() - busy),
                error=self._error,
                delivered=self._delivered,
            )

    def wait_open(self, timeout_s: float) -> Sink | None:
        """The sink once open (None if it failed or took longer than ``timeout_s``)."""
        self._opened.wait(timeout_s)
        return self.sink

    # -- the thread ----------------------------------------------------------------------

    def _run(self) -> None:
        try:
            sink = self._open_sink()
            sink.log_static(self._mapper.static())
        except Exception as exc:  # reported through stats(); the producer must not fail
            with self._cond:
                self._error = str(exc) or type(exc).__name__
                self._dropped += sum(rows for _, rows in self._queue)
                self._queue.clear()
            self._opened.set()
            return
        with self._cond:
            self.sink = sink
            late = self._stopping and self._closed_sink
        self._opened.set()
        if late:  # close() gave up waiting for the open: close it here, bounded as ever
            sink.close(self._close_timeout_s)
            return
        while True:
            with self._cond:
                while not self._queue and not self._stopping:
                    self._cond.wait()
                if not self._queue:
                    return
                tables, rows = self._queue.popleft()
                self._busy_since = self._clock()
                self._in_flight = rows
            try:
                for name, table in tables:
                    sink.send(self._mapper.map(name, table))
            except Exception as exc:  # a batch that cannot be shown must not stop the rest
                with self._cond:
                    self._busy_since = None
                    self._in_flight = 0
                    self._dropped += rows
                    self._error = self._error or f"a batch could not be sent: {exc}"
                continue
            with self._cond:
                self._busy_since = None
                self._in_flight = 0
                self._sent += rows

    # -- closing -------------------------------------------------------------------------

    def close(self, timeout_s: float = 2.0) -> WorkerStats:
        """Send what is queued and close the sink, within about ``timeout_s`` (s) each.

        What is still queued after ``timeout_s`` (a viewer too slow or gone) is dropped
        and counted; the sink's own close is bounded too (:meth:`Sink.close`).
        """
        with self._cond:
            self._stopping = True
            self._close_timeout_s = timeout_s
            self._cond.notify_all()
        self._thread.join(timeout_s)
        with self._cond:
            self._dropped += sum(rows for _, rows in self._queue)
            self._queue.clear()
            sink = self.sink
            self._closed_sink = True
        if sink is None:
            if self._thread.is_alive():  # still opening (a connect that waits 5 s)
                rr.unregister_shutdown()  # rerun's exit hook would wait on that stream
            self._delivered = False if self._submitted else None
        else:
            delivered = sink.close(timeout_s)
            with self._cond:
                self._delivered = delivered and not self._thread.is_alive()
        return self.stats()
