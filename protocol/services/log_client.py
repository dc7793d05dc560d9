"""MAVLink's log protocol, the ground station's side: list, download, erase.

Each operation is a sans-I/O object like the other services: made with a ``send`` and
the time it starts, fed with ``on_message(peer, msg, now)`` and ticked with
``tick(now)``; ``done`` says it finished, ``error`` why it failed.

- :class:`LogListOp`: LOG_REQUEST_LIST, then one LOG_ENTRY per log; the entries that
  were lost are asked for again by id until every id 1..num_logs is in.
- :class:`LogDownloadOp`: the log's 90-byte blocks, asked for from the first missing
  one to the end; when that stream ends (its last block, the robot's empty LOG_DATA at
  the end, or :data:`IDLE_S` without a block) the missing blocks are asked for again, up
  to :data:`RANGES_PER_ROUND` ranges at once, until every block is in. Blocks already
  held (a resumed download) are never asked for. It ends with LOG_REQUEST_END. What
  arrives is handed to ``write(ofs, data)``; the blocks held are ``have``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Final

from protocol.errors import ProtocolError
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
from protocol.services.common import Send
from protocol.services.log_server import TO_END, LogInfo

#: Without a LOG_DATA for this long (s), the blocks still missing are asked for again.
IDLE_S: Final = 0.3
#: Missing ranges asked for in one round.
RANGES_PER_ROUND: Final = 32
#: A list re-asks for its missing entries this often (s), until its deadline.
LIST_RESEND_S: Final = 0.5
LIST_DEADLINE_S: Final = 6.0
#: A download gives up after this long without a new block (s).
STALL_S: Final = 10.0


class LogTransferError(ProtocolError):
    """A log list or download that could not finish (the robot stopped answering)."""


class LogListOp:
    """The robot's logs, from LOG_ENTRY: ``entries`` by id once ``done``."""

    def __init__(self, send: Send, now: float, *, target: tuple[int, int]) -> None:
        self._send = send
        self._target = target
        self.entries: dict[int, LogInfo] = {}
        self.num_logs: int | None = None
        self.done = False
        self.error: str | None = None
        self._start = now
        self._last = now
        self._ask(0, 0xFFFF)

    def _ask(self, start: int, end: int) -> None:
        self._send(LogRequestList(*self._target, start, end), None)

    def on_message(self, peer: Peer, msg: Message, now: float) -> None:
        if self.done or not isinstance(msg, LogEntry):
            return
        if msg.get_srcSystem() != self._target[0]:
            return
        self.num_logs = msg.num_logs
        if msg.num_logs == 0:
            self.done = True
            return
        if 1 <= msg.id <= msg.num_logs:
            self.entries[msg.id] = LogInfo(msg.id, msg.time_utc, msg.size)
        self.done = all(i in self.entries for i in range(1, msg.num_logs + 1))

    def tick(self, now: float) -> None:
        if self.done or self.error is not None:
            return
        if now - self._start > LIST_DEADLINE_S:
            got = (
                "no LOG_ENTRY"
                if self.num_logs is None
                else (f"{len(self.entries)} of {self.num_logs} LOG_ENTRY")
            )
            self.error = f"log list: {got} within {LIST_DEADLINE_S:g} s"
            return
        if now - self._last < LIST_RESEND_S:
            return
        self._last = now
        if self.num_logs is None:
            self._ask(0, 0xFFFF)
            return
        for lo, hi in _runs([i for i in range(1, self.num_logs + 1) if i not in self.entries]):
            self._ask(lo, hi)

    def sorted_entries(self) -> list[LogInfo]:
        return [self.entries[i] for i in sorted(self.entries)]


class LogDownloadOp:
    """Download log ``entry`` (id and size from its LOG_ENTRY) into ``write``.

    ``have``: the blocks (ofs // 90) already held, kept up to date. ``size`` bytes in
    ``blocks`` blocks; ``received`` counts the bytes held, ``last_new`` is when the
    latest new block came."""

    def __init__(
        self,
        send: Send,
        now: float,
        entry: LogInfo,
        write: Callable[[int, bytes], None],
        *,
        target: tuple[int, int],
        have: set[int] | None = None,
    ) -> None:
        self._send = send
        self._target = target
        self.entry = entry
        self.size = entry.size
        self.blocks = -(-entry.size // LOG_BLOCK)
        self.have: set[int] = set() if have is None else {b for b in have if b < self.blocks}
        self.received = sum(self._block_len(b) for b in self.have)
        self._write = write
        self.done = False
        self.error: str | None = None
        self.requests = 0
        self.duplicates = 0
        self._last_block = now
        self.last_new = now
        self._round_end: int | None = None  # the last block of the latest round
        self._ended = False
        if self.finished_blocks:
            self._finish()
        else:
            self._round(now)

    @property
    def finished_blocks(self) -> bool:
        return len(self.have) >= self.blocks

    def _block_len(self, block: int) -> int:
        return min(LOG_BLOCK, self.size - block * LOG_BLOCK)

    def missing(self) -> list[tuple[int, int]]:
        """The missing blocks as (first, last) runs, ascending."""
        return _runs([b for b in range(self.blocks) if b not in self.have])

    def _round(self, now: float) -> None:
        runs = self.missing()
        if not runs:
            return
        first_round = self.requests == 0
        if first_round and len(runs) == 1 and runs[0][1] == self.blocks - 1:
            # A fresh download: the whole log from the first missing block, as MAVProxy.
            self._request(runs[0][0] * LOG_BLOCK, TO_END)
            self._round_end = self.blocks - 1
        else:
            for lo, hi in runs[:RANGES_PER_ROUND]:
                self._request(lo * LOG_BLOCK, (hi - lo + 1) * LOG_BLOCK)
            self._round_end = runs[:RANGES_PER_ROUND][-1][1]
        self._ended = False
        self._last_block = now

    def _request(self, ofs: int, count: int) -> None:
        self.requests += 1
        self._send(LogRequestData(*self._target, self.entry.id, ofs, count), None)

    def on_message(self, peer: Peer, msg: Message, now: float) -> None:
        if self.done or not isinstance(msg, LogData) or msg.id != self.entry.id:
            return
        if msg.get_srcSystem() != self._target[0]:
            return
        self._last_block = now
        if msg.count == 0:
            self._ended = True  # the robot says the end is here
            return
        if msg.ofs % LOG_BLOCK:
            return
        block = msg.ofs // LOG_BLOCK
        want = min(LOG_BLOCK, self.size - msg.ofs)
        # A log still being written has grown since it was listed: its last block may
        # come fuller than the size listed, which is what is kept.
        if block >= self.blocks or msg.count < want:
            return
        if block == self._round_end:
            self._ended = True
        if block in self.have:
            self.duplicates += 1
            return
        self._write(msg.ofs, bytes(msg.data[:want]))
        self.have.add(block)
        self.received += want
        self.last_new = now
        if self.finished_blocks:
            self._finish()

    def _finish(self) -> None:
        self.done = True
        # No answer comes to LOG_REQUEST_END: sent twice, for a lossy link.
        for _ in range(2):
            self._send(LogRequestEnd(*self._target), None)

    def tick(self, now: float) -> None:
        if self.done or self.error is not None:
            return
        if now - self.last_new > STALL_S:
            self.error = (
                f"log {self.entry.id}: no new LOG_DATA for {STALL_S:g} s"
                f" ({self.received} of {self.size} bytes held)"
            )
            return
        if self._ended or now - self._last_block > IDLE_S:
            self._round(now)

    def cancel(self) -> None:
        """Stop: the robot is told the transfer is over."""
        if not self.done:
            self._send(LogRequestEnd(*self._target), None)


def erase_message(target: tuple[int, int]) -> Message:
    """LOG_ERASE for ``target`` (system, component)."""
    return LogErase(*target)


def _runs(items: list[int]) -> list[tuple[int, int]]:
    """Ascending integers as (first, last) runs of consecutive ones."""
    out: list[tuple[int, int]] = []
    for i in items:
        if out and i == out[-1][1] + 1:
            out[-1] = (out[-1][0], i)
        else:
            out.append((i, i))
    return out
