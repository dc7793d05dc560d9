"""A pty pair for a simulated robot: the master end as a link, the slave's path for a
serial client. A client may open the slave long after the robot started: it gets recent
frames, not the oldest (see :class:`_PtyMasterLink`).
"""

from __future__ import annotations

import contextlib
import os
import termios
import time
import tty

from protocol.errors import LinkError
from protocol.links.link import DEFAULT_MAX_PENDING, Clock, Link, Peer, _reason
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


def open_pty_pair(
    *, max_pending: int = DEFAULT_MAX_PENDING, clock: Clock = time.monotonic
) -> tuple[Link, str]:
    """A new pty: its master end as a Link, and the slave path a serial client opens.

    While nobody reads the slave, what waits is kept to the newest ``max_pending`` bytes
    (and the kernel's own queue), so a client that opens it late starts near the present.
    """
    link = _PtyMasterLink(max_pending=max_pending, clock=clock)
    return link, link.path
