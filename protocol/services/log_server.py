"""MAVLink's log protocol, the robot's side, served as ArduPilot serves it.

- LOG_REQUEST_LIST (start, end) is answered by one LOG_ENTRY per log in that id range
  (id, num_logs, last_log_num, time_utc, size), paced a few a tick; with no logs, by one
  LOG_ENTRY of id 0 and num_logs 0. Ids run 1..num_logs, oldest first, so they shift when
  old logs are removed (the time and size say which log an id is).
- LOG_REQUEST_DATA (id, ofs, count) is answered by LOG_DATA of at most 90 bytes each,
  from ``ofs`` for ``count`` bytes (0xFFFFFFFF: to the end), to the requester only. A
  request at or past the end gets one LOG_DATA of count 0 there, so a client knows the
  end. A request for a log that does not exist gets nothing, as from ArduPilot.
- Unlike ArduPilot, which replaces its transfer with each new request, further requests
  for the same log are queued behind the one running (a range already queued is not
  queued twice): MAVProxy asks for up to 20 missing ranges at once, and they are all
  served. A request from offset 0 to the end, or for another log, starts over.
- LOG_REQUEST_END ends the transfer; LOG_ERASE erases every finished log (the log being
  written stays) and ends the transfer.

The bytes come from a :class:`LogStore` the robot gives; how many LOG_DATA go out per
:meth:`LogServer.tick` is the caller's to say (the line's budget), so the service reads
no clock and keeps the robot's loop within its period. The LOG_DATA of one tick go out
together (``send_blocks``), so that a link can carry several in one write.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Final, Protocol

from protocol.links import Peer
from protocol.messages import (
    LOG_BLOCK,
    LogData,
    LogEntry,
    LogErase,
    LogRequestData,
    LogRequestEnd,
    LogRequestList,
    Message,
)
from protocol.services.common import Send, _targets_us

#: LOG_REQUEST_DATA.count meaning "to the end of the log".
TO_END: Final = 0xFFFFFFFF
#: LOG_ENTRY messages sent per tick while a list is answered.
ENTRIES_PER_TICK: Final = 4
#: Ranges of one log queued at most; the oldest are dropped (a client asks again).
MAX_QUEUED: Final = 64
#: A download counts as running this long after its last request (s): a client asks for
#: its gaps after a pause, and the robot's telemetry stays reduced meanwhile.
ACTIVE_AFTER_S: Final = 2.0


@dataclass(frozen=True)
class LogInfo:
    """One on-board log as LOG_ENTRY describes it: ``id`` 1.. oldest first,
    ``time_utc`` its start (Unix s, 0 if unknown), ``size`` bytes; ``writing`` whether
    it is the log being written (its size still grows)."""

    id: int
    time_utc: int
    size: int
    writing: bool = False


class LogStore(Protocol):
    """The robot's logs, as the service reads them."""

    def entries(self) -> list[LogInfo]:
        """Every log, oldest first (ids 1..n)."""
        ...

    def read(self, log_id: int, ofs: int, count: int) -> bytes:
        """Up to ``count`` bytes of log ``log_id`` from ``ofs`` (fewer at its end)."""
        ...

    def erase(self) -> int:
        """Remove every finished log; how many were removed."""
        ...


class NoLogs:
    """A robot without on-board logs: the list is empty (one LOG_ENTRY of id 0)."""

    def entries(self) -> list[LogInfo]:
        return []

    def read(self, log_id: int, ofs: int, count: int) -> bytes:
        return b""

    def erase(self) -> int:
        return 0


@dataclass
class _Transfer:
    peer: Peer
    log_id: int
    size: int
    ranges: deque[tuple[int, int]]  # (ofs, end), bytes


#: LOG_DATA sent together to one peer (the messages in order, the peer).
SendBlocks = Callable[[Sequence[Message], Peer], None]


class LogServer:
    """The log protocol over ``store``; ``send(msg, peer)`` as every service's, and
    ``send_blocks(msgs, peer)`` for the LOG_DATA of a tick (None: each through ``send``)."""

    def __init__(
        self,
        store: LogStore,
        send: Send,
        *,
        system_id: int,
        component_id: int,
        send_blocks: SendBlocks | None = None,
    ) -> None:
        self.store = store
        self._send = send
        self._send_blocks = send_blocks
        self._ids = (system_id, component_id)
        self._listing: deque[tuple[Peer, Message]] = deque()
        self._transfer: _Transfer | None = None
        self._last_request: float | None = None
        self.blocks_sent = 0

    def transferring(self, now: float) -> bool:
        """Whether a download is being served at clock time ``now`` (s): a transfer
        runs, or one was asked for within :data:`ACTIVE_AFTER_S`."""
        if self._transfer is not None:
            return True
        return self._last_request is not None and now - self._last_request < ACTIVE_AFTER_S

    def on_message(self, peer: Peer, msg: Message, now: float) -> None:
        if not isinstance(msg, LogRequestList | LogRequestData | LogRequestEnd | LogErase):
            return
        if not _targets_us(msg, *self._ids):
            return
        if isinstance(msg, LogRequestList):
            self._list(peer, msg.start, msg.end)
        elif isinstance(msg, LogRequestData):
            self._last_request = now
            self._request(peer, msg.id, msg.ofs, msg.count)
        elif isinstance(msg, LogRequestEnd):
            self._transfer = None
            self._last_request = None
        else:
            self._transfer = None
            self._last_request = None
            self.store.erase()

    def _list(self, peer: Peer, start: int, end: int) -> None:
        entries = self.store.entries()
        n = len(entries)
        if start == 0 and end >= 0xFFFF:
            # A new list from the start: what was still queued for this peer is stale.
            self._listing = deque(item for item in self._listing if item[0] != peer)
        if n == 0:
            self._listing.append((peer, LogEntry(0, 0, 0, 0, 0)))
            return
        for e in entries:
            if start <= e.id <= end:
                self._listing.append((peer, LogEntry(e.id, n, n, e.time_utc, e.size)))

    def _request(self, peer: Peer, log_id: int, ofs: int, count: int) -> None:
        found = [e for e in self.store.entries() if e.id == log_id]
        if not found:
            return
        size = found[0].size
        end = size if count == TO_END else min(size, ofs + count)
        t = self._transfer
        if t is None or t.log_id != log_id or t.peer != peer or (ofs == 0 and count == TO_END):
            t = self._transfer = _Transfer(peer, log_id, size, deque())
        t.size = size
        if ofs >= end:
            # At (or past) the end: one empty LOG_DATA says where the end is.
            self._send(LogData(log_id, min(ofs, size), 0, bytes(LOG_BLOCK)), peer)
            if not t.ranges:
                self._transfer = None
            return
        if any(lo <= ofs and end <= hi for lo, hi in t.ranges):
            return
        t.ranges.append((ofs, end))
        while len(t.ranges) > MAX_QUEUED:
            t.ranges.popleft()

    def tick(self, now: float, max_blocks: int) -> int:
        """Send what is due: the list's entries, then up to ``max_blocks`` LOG_DATA.
        Returns the number of LOG_DATA sent."""
        for _ in range(min(ENTRIES_PER_TICK, len(self._listing))):
            peer, msg = self._listing.popleft()
            self._send(msg, peer)
        t = self._transfer
        sent = 0
        while t is not None and t.ranges and sent < max_blocks:
            lo, hi = t.ranges[0]
            want = min(hi - lo, (max_blocks - sent) * LOG_BLOCK)
            data = self.store.read(t.log_id, lo, want)
            if not data:
                # The log shrank or went (erased): nothing more to send from it.
                t.ranges.clear()
                break
            blocks = [
                LogData(t.log_id, lo + i, len(block), block.ljust(LOG_BLOCK, b"\0"))
                for i in range(0, len(data), LOG_BLOCK)
                for block in (data[i : i + LOG_BLOCK],)
            ]
            if self._send_blocks is not None:
                self._send_blocks(blocks, t.peer)
            else:
                for msg in blocks:
                    self._send(msg, t.peer)
            sent += len(blocks)
            lo += len(data)
            if lo >= hi:
                t.ranges.popleft()
            else:
                t.ranges[0] = (lo, hi)
        if t is not None and not t.ranges:
            self._transfer = None
        self.blocks_sent += sent
        return sent
