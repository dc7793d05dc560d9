"""The write side of a non-blocking byte stream, with its bounded pending buffer."""

from __future__ import annotations

from collections import deque
from collections.abc import Callable


class _Stream:
    """Write side of one non-blocking byte stream, with its bounded pending buffer."""

    __slots__ = ("limit", "pending", "write")

    def __init__(self, write: Callable[[bytes | bytearray], int], limit: int):
        self.write = write
        self.limit = limit
        self.pending = bytearray()

    def offer(self, data: bytes) -> int:
        """Write or queue ``data``; return the bytes dropped. Raises OSError if broken."""
        if self.pending:
            if len(self.pending) + len(data) > self.limit:
                return len(data)
            self.pending += data
            self.flush()
            return 0
        try:
            n = self.write(data)
        except BlockingIOError:
            n = 0
        if n < len(data):
            # The tail of a chunk that started to go out is kept even past the limit:
            # dropping it would leave a torn frame in the stream.
            self.pending += data[n:]
        return 0

    def flush(self) -> None:
        """Write what is pending as far as the stream takes it. Raises OSError if broken."""
        while self.pending:
            try:
                n = self.write(self.pending)
            except BlockingIOError:
                return
            if n <= 0:
                return
            del self.pending[:n]


class _FreshStream(_Stream):
    """A stream that keeps the newest data: when the pending buffer is full, the oldest
    whole chunks give way, and ``on_full()`` is called first to discard what the device
    itself still holds (for a pty master: the kernel's queue towards the slave).

    Meant for a reader that may be absent for a long time: it should find the present
    when it comes, not what was sent when it left.
    """

    __slots__ = ("head_sent", "on_full", "sizes")

    def __init__(
        self, write: Callable[[bytes | bytearray], int], limit: int, on_full: Callable[[], None]
    ):
        super().__init__(write, limit)
        self.on_full = on_full
        self.sizes: deque[int] = deque()  # the chunks in ``pending``, oldest first
        self.head_sent = 0  # bytes of the oldest chunk already written

    def offer(self, data: bytes) -> int:
        if not self.pending:
            try:
                n = self.write(data)
            except BlockingIOError:
                n = 0
            if n < len(data):
                self.pending += data[n:]
                self.sizes.append(len(data))
                self.head_sent = n
            return 0
        dropped = 0
        if len(self.pending) + len(data) > self.limit:
            self.on_full()
            if self.head_sent:
                # The start of this chunk was just discarded with the device's queue:
                # the rest alone would be a torn frame.
                size = self.sizes.popleft()
                del self.pending[: size - self.head_sent]
                self.head_sent = 0
                dropped += size
            while self.pending and len(self.pending) + len(data) > self.limit:
                size = self.sizes.popleft()
                del self.pending[:size]
                dropped += size
        self.pending += data
        self.sizes.append(len(data))
        self.flush()
        return dropped

    def flush(self) -> None:
        while self.pending:
            try:
                n = self.write(self.pending)
            except BlockingIOError:
                return
            if n <= 0:
                return
            del self.pending[:n]
            sizes = self.sizes
            n += self.head_sent
            while sizes and n >= sizes[0]:
                n -= sizes.popleft()
            self.head_sent = n
