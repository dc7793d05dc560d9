"""A pty pair for a simulated robot: the master end as a link, the slave's path for a
serial client. A client may open the slave long after the robot started: it gets recent
frames, not the oldest (see :class:`_PtyMasterLink`).

A pty has no line rate of its own: with a baud rate it gets one (:class:`_PacedPtyLink`),
both ways, as a serial line of that baud would carry.
"""

from __future__ import annotations

import contextlib
import os
import termios
import time
import tty
from collections.abc import Callable

from protocol.errors import LinkError
from protocol.links.line import ByteBudget, line_rate, uart_buffer
from protocol.links.link import _R, _READ_SIZE, _W, DEFAULT_MAX_PENDING, Clock, Link, Peer, _reason
from protocol.links.serial import _fd_writer, _FdLink
from protocol.links.streams import _FreshStream


class _PtyMasterLink(_FdLink):
    """The master end of a pty; the slave's path is what a serial client opens.

    The link holds the slave open, so while no client reads, what is sent piles up in
    the kernel's queue towards the slave and then in the pending buffer. A client that
    comes late must not first read seconds or minutes of old frames: once the pending
    buffer is full, the kernel's queue is flushed (counted in :attr:`stale_flushes`; the
    kernel does not say how much of it a reader had taken, so those bytes are not in
    :attr:`dropped_bytes`) and the oldest pending chunks give way to the new ones. A
    client then reads at most the kernel's queue and the pending buffer of old data.
    """

    def __init__(self, *, max_pending: int, clock: Clock):
        try:
            master, slave = os.openpty()
        except OSError as exc:
            raise LinkError(f"cannot open a pty: {_reason(exc)}") from None
        try:
            # Raw mode: no echo, no line editing, no CR/LF translation; bytes pass unchanged.
            tty.setraw(slave, termios.TCSANOW)
            os.set_blocking(master, False)
            path = os.ttyname(slave)
        except OSError as exc:
            os.close(master)
            os.close(slave)
            raise LinkError(f"cannot set up a pty: {_reason(exc)}") from None
        super().__init__(f"pty:{path}", Peer("pty", path), max_pending=max_pending, clock=clock)
        # Holding the slave open keeps the pty alive while no client has it open, so the
        # master never sees a hang-up and a client can come and go.
        self._slave = slave
        self._master = master
        self.path = path
        #: How often the kernel's queue of unread data was discarded as stale.
        self.stale_flushes = 0
        self._attach(master)
        self._stream = _FreshStream(_fd_writer(master), max_pending, self._flush_stale)

    def _flush_stale(self) -> None:
        # Written to the master, the data waits in the slave's input queue: TCIFLUSH on
        # the slave discards it (TCOFLUSH on the master does not).
        with contextlib.suppress(OSError):
            termios.tcflush(self._slave, termios.TCIFLUSH)
            self.stale_flushes += 1

    def describe(self) -> str:
        return f"pty master, serial clients open {self.path}"

    def _close_locked(self) -> None:
        self._detach()
        os.close(self._master)
        os.close(self._slave)


class _PacedStream(_FreshStream):
    """The robot's end of a paced pty: a UART's transmit buffer in front of the line.

    Bytes go to the master no faster than the line carries them. When the buffer is full,
    a new chunk is dropped whole (a UART driver whose ring is full takes nothing more;
    firmware that checks the free space first does not send the frame), unless the
    kernel itself refused bytes, which means that nobody reads the slave: then the oldest
    give way, as on an unpaced pty, so a late client starts near the present.
    """

    __slots__ = ("budget", "stalled")

    def __init__(
        self, fd: int, limit: int, on_full: Callable[[], None], budget: ByteBudget, clock: Clock
    ):
        def paced(data: bytes | bytearray) -> int:
            n = budget.available(clock())
            if n <= 0:
                raise BlockingIOError
            try:
                done = os.write(fd, memoryview(data)[:n])
            except BlockingIOError:
                self.stalled = True
                raise
            self.stalled = False
            budget.spend(done)
            return done

        super().__init__(paced, limit, on_full)
        self.budget = budget
        self.stalled = False

    def offer(self, data: bytes) -> int:
        if not self.stalled and len(self.pending) + len(data) > self.limit:
            return len(data)
        return super().offer(data)


class _PacedPtyLink(_PtyMasterLink):
    """A pty that carries at most ``baud`` / 10 bytes a second each way.

    Towards the client, what the robot sends waits in a UART-like buffer of
    ``max_pending`` bytes and leaves at the line's rate; what does not fit is dropped,
    whole frames, and counted in :attr:`dropped_bytes` (:class:`_PacedStream`). From the
    client, the robot reads no faster than the line carries: what the client writes
    beyond that waits in the kernel's queue, and a client that keeps writing faster
    finds its writes refused, as a serial driver's full transmit buffer refuses them.
    """

    def __init__(self, baud: int, *, max_pending: int, clock: Clock):
        super().__init__(max_pending=max_pending, clock=clock)
        self.baud = baud
        rate = line_rate(baud)
        now = clock()
        self._out = _PacedStream(
            self._master, max_pending, self._flush_stale, ByteBudget(rate, now), clock
        )
        self._stream = self._out
        self._in = ByteBudget(rate, now)
        # Wake-ups while the line is busy come this often at most: a few bytes' time.
        self._step = max(1, int(rate * 0.002))

    def describe(self) -> str:
        return f"pty master at {self.baud} baud, serial clients open {self.path}"

    def _prepare(self, now: float) -> float:
        if self._stream is None:
            return float("inf")
        out = self._out
        wait = float("inf")
        if out.pending:
            try:
                out.flush()
            except OSError as exc:
                self._gone(now, _reason(exc))
                return float("inf")
        mask = 0
        if out.pending:
            if out.stalled:
                mask |= _W  # the kernel's queue is full: it says when it takes more
            else:
                out.budget.available(now)
                wait = out.budget.wait(min(len(out.pending), self._step))
        if self._in.available(now) > 0:
            mask |= _R
        else:
            wait = min(wait, self._in.wait(self._step))
        self._watch(self._fd, mask)
        return wait

    def _service(self, ready: dict[int, int], now: float) -> list[tuple[Peer, bytes]]:
        if self._stream is None:
            return []
        events = ready.get(self._fd, 0)
        try:
            if events & _W or self._out.pending:
                self._out.flush()
            if events & _R:
                n = self._in.available(now)
                if n <= 0:
                    return []
                data = os.read(self._fd, min(n, _READ_SIZE))
                if not data:
                    self._gone(now, "device returned no data (unplugged?)")
                    return []
                self._in.spend(len(data))
                return [(self._peer, data)]
        except BlockingIOError:
            pass
        except OSError as exc:
            self._gone(now, _reason(exc))
        return []


def open_pty_pair(
    *,
    max_pending: int | None = None,
    clock: Clock = time.monotonic,
    baud: int | None = None,
) -> tuple[Link, str]:
    """A new pty: its master end as a Link, and the slave path a serial client opens.

    While nobody reads the slave, what waits is kept to the newest ``max_pending`` bytes
    (and the kernel's own queue), so a client that opens it late starts near the present.
    With ``baud``, the pty carries at most baud / 10 bytes a second each way, behind a
    transmit buffer of ``max_pending`` bytes (default half a second of the line, at
    least 1 KiB): see :class:`_PacedPtyLink`.
    """
    link: _PtyMasterLink
    if baud is None:
        limit = max_pending if max_pending is not None else DEFAULT_MAX_PENDING
        link = _PtyMasterLink(max_pending=limit, clock=clock)
    else:
        limit = max_pending if max_pending is not None else uart_buffer(line_rate(baud))
        link = _PacedPtyLink(baud, max_pending=limit, clock=clock)
    return link, link.path
