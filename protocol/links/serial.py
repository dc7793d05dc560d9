"""Serial devices (``DEVICE[,BAUD]``), reopened when they disappear and come back, and the
file-descriptor link they share with the pty.
"""

from __future__ import annotations

import contextlib
import errno
import os
from collections.abc import Callable
from typing import Any

from protocol.errors import LinkError
from protocol.links.link import (
    _R,
    _READ_SIZE,
    _RETRY_MAX,
    _RETRY_MIN,
    _W,
    Clock,
    Link,
    Peer,
    _reason,
)
from protocol.links.streams import _Stream
from protocol.links.url import LinkSpec


def _fd_writer(fd: int) -> Callable[[bytes | bytearray], int]:
    def write(data: bytes | bytearray) -> int:
        return os.write(fd, data)

    return write


class _FdLink(Link):
    """A link over one file descriptor (a serial device or a pty master), one peer."""

    def __init__(self, url: str, peer: Peer, *, max_pending: int, clock: Clock):
        super().__init__(url, max_pending=max_pending, clock=clock)
        self._peer = peer
        self._fd = -1
        self._stream: _Stream | None = None

    def _attach(self, fd: int) -> None:
        self._fd = fd
        self._stream = _Stream(_fd_writer(fd), self.max_pending)

    def _detach(self) -> None:
        if self._stream is not None:
            self.dropped_bytes += len(self._stream.pending)
        if self._fd >= 0:
            self._watch(self._fd, 0)
        self._fd = -1
        self._stream = None

    def _gone(self, now: float, why: str) -> None:
        """The device failed; subclasses reopen it or give up."""
        self._detach()
        self.last_error = why

    def peers(self) -> list[Peer]:
        return [self._peer] if self._stream is not None else []

    def _send_locked(self, data: bytes, peer: Peer | None) -> None:
        if self._stream is None or (peer is not None and peer != self._peer):
            self.dropped_bytes += len(data)
            return
        try:
            self.dropped_bytes += self._stream.offer(data)
        except OSError as exc:
            self.dropped_bytes += len(data)
            self._gone(self._clock(), _reason(exc))

    def _prepare(self, now: float) -> float:
        if self._stream is None:
            return float("inf")
        self._watch(self._fd, _R | (_W if self._stream.pending else 0))
        return float("inf")

    def _service(self, ready: dict[int, int], now: float) -> list[tuple[Peer, bytes]]:
        if self._stream is None:
            return []
        events = ready.get(self._fd, 0)
        try:
            if events & _W:
                self._stream.flush()
            if events & _R:
                data = os.read(self._fd, _READ_SIZE)
                if not data:
                    self._gone(now, "device returned no data (unplugged?)")
                    return []
                return [(self._peer, data)]
        except BlockingIOError:
            pass
        except OSError as exc:
            self._gone(now, _reason(exc))
        return []

    def _pending_locked(self) -> int:
        return len(self._stream.pending) if self._stream is not None else 0


class _SerialLink(_FdLink):
    """A serial device opened with pyserial, reopened when it disappears and comes back."""

    def __init__(self, spec: LinkSpec, *, max_pending: int, clock: Clock, exclusive: bool = False):
        peer = Peer("serial", spec.device)
        super().__init__(spec.url, peer, max_pending=max_pending, clock=clock)
        self._spec = spec
        # An exclusive lock (flock) keeps a second program from reading half the bytes.
        self._exclusive = exclusive
        self._serial: Any = None
        self._retry_at = 0.0
        self._backoff = _RETRY_MIN
        try:
            self._open()
        except BaseException:
            self._abandon()
            raise

    def _open(self) -> None:
        import serial

        try:
            port = serial.Serial(
                port=self._spec.device,
                baudrate=self._spec.baud,
                timeout=0,
                write_timeout=0,
                exclusive=self._exclusive or None,
            )
        except serial.SerialException as exc:
            why = _reason(exc) if isinstance(exc.errno, int) else str(exc)
            hint = " (is the user in the dialout group?)" if exc.errno == errno.EACCES else ""
            if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK) and self._exclusive:
                why, hint = "in use", " (another program holds it)"
            raise LinkError(f"cannot open serial device {self._spec.device}: {why}{hint}") from None
        except (ValueError, OSError) as exc:
            raise LinkError(f"cannot open serial device {self._spec.url}: {exc}") from None
        self._serial = port
        self._attach(port.fileno())  # pyserial leaves the descriptor non-blocking
        self._backoff = _RETRY_MIN

    def describe(self) -> str:
        if self._stream is not None:
            return f"{self._url} (open)"
        return f"{self._url} (waiting for the device: {self.last_error})"

    def _gone(self, now: float, why: str) -> None:
        super()._gone(now, why)
        if self._serial is not None:
            with contextlib.suppress(Exception):
                self._serial.close()
        self._serial = None
        self._retry_at = now + self._backoff

    def _prepare(self, now: float) -> float:
        if self._stream is None:
            if now < self._retry_at:
                return self._retry_at - now
            try:
                self._open()
            except LinkError as exc:
                self.last_error = str(exc)
                self._retry_at = now + self._backoff
                self._backoff = min(self._backoff * 2, _RETRY_MAX)
                return self._retry_at - now
        return super()._prepare(now)

    def _close_locked(self) -> None:
        self._detach()
        if self._serial is not None:
            with contextlib.suppress(Exception):
                self._serial.close()
        self._serial = None
