"""The :class:`Link` interface every kind of link implements, and the :class:`Peer` it
names the other end with.

A link never blocks its caller on send: what the socket or device cannot take now waits in
a bounded per-peer buffer, and once that is full whole chunks are dropped and counted in
:attr:`Link.dropped_bytes` (a torn chunk would corrupt the frame stream, so a chunk that
has started to go out is always finished). ``send`` may be called from any thread;
``recv`` from one thread at a time. No thread runs inside a link.
"""

from __future__ import annotations

import abc
import os
import selectors
import socket
import threading
from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType
from typing import Any, Final

from protocol.errors import LinkError

Clock = Callable[[], float]

#: Bytes a peer may have waiting before further chunks are dropped.
DEFAULT_MAX_PENDING: Final = 65536
#: Seconds of silence after which a udpin peer is forgotten.
DEFAULT_PEER_TIMEOUT: Final = 10.0
_READ_SIZE: Final = 65536
_RETRY_MIN: Final = 0.05  # s, first reconnect delay
_RETRY_MAX: Final = 2.0  # s, longest reconnect delay


@dataclass(frozen=True)
class Peer:
    """The other end of a link: ``kind`` (udp, tcp, serial, pty) and its address."""

    kind: str
    address: str

    def __str__(self) -> str:
        return f"{self.kind}:{self.address}"


def _join_host(host: str) -> str:
    return f"[{host}]" if ":" in host else host


def _reason(exc: OSError) -> str:
    """A short lower-case reason for an OS error ('address already in use')."""
    if exc.errno is not None:
        return os.strerror(exc.errno).lower()
    return str(exc) or type(exc).__name__


def _format_addr(addr: Any) -> str:
    return f"{_join_host(str(addr[0]))}:{addr[1]}"


class Link(abc.ABC):
    """A byte link to one or more peers. Use as a context manager, or call :meth:`close`."""

    def __init__(self, url: str, *, max_pending: int, clock: Clock):
        self._url = url
        self.max_pending = max_pending
        self._clock = clock
        self._lock = threading.Lock()
        self._closed = False
        self._sel = selectors.DefaultSelector()
        self._masks: dict[int, int] = {}
        #: Bytes dropped because a peer's pending buffer was full or its stream had failed.
        self.dropped_bytes = 0
        #: The last error the link recovered from (a reconnect, a vanished device), or "".
        self.last_error = ""

    # -- public interface ---------------------------------------------------------------

    @property
    def url(self) -> str:
        """The link's URL, with the port the OS chose when it was 0."""
        return self._url

    @property
    def closed(self) -> bool:
        return self._closed

    def send(self, data: bytes, peer: Peer | None = None) -> None:
        """Send ``data`` to ``peer``, or to every connected peer if None. Never blocks."""
        if not data:
            return
        with self._lock:
            if self._closed:
                raise LinkError(f"{self._url}: link is closed")
            self._send_locked(data, peer)

    def recv(self, timeout: float) -> list[tuple[Peer, bytes]]:
        """Wait at most ``timeout`` seconds for data; return the chunks read, per peer."""
        with self._lock:
            if self._closed:
                raise LinkError(f"{self._url}: link is closed")
            wait = min(max(timeout, 0.0), self._prepare(self._clock()))
        try:
            events = self._sel.select(max(wait, 0.0))
        except (OSError, ValueError):
            if self._closed:  # closed by another thread while waiting
                return []
            raise
        with self._lock:
            if self._closed:
                return []
            ready = {key.fd: mask for key, mask in events}
            return self._service(ready, self._clock())

    @abc.abstractmethod
    def peers(self) -> list[Peer]:
        """The peers a broadcast send reaches now."""

    @abc.abstractmethod
    def describe(self) -> str:
        """One line for humans: the URL and the link's state."""

    def pending_bytes(self) -> int:
        """Bytes accepted by send that wait for the socket or device."""
        with self._lock:
            return self._pending_locked()

    def close(self) -> None:
        """Close every socket or device of the link. Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._close_locked()
            self._masks.clear()
            self._sel.close()

    def __enter__(self) -> Link:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.describe()}>"

    # -- what each kind of link implements, called with the lock held ---------------------

    @abc.abstractmethod
    def _send_locked(self, data: bytes, peer: Peer | None) -> None: ...

    @abc.abstractmethod
    def _prepare(self, now: float) -> float:
        """Set up selector interests before waiting; return the longest wait (s)."""

    @abc.abstractmethod
    def _service(self, ready: dict[int, int], now: float) -> list[tuple[Peer, bytes]]:
        """Handle the ready file descriptors (fd -> selector events); return data read."""

    @abc.abstractmethod
    def _pending_locked(self) -> int: ...

    @abc.abstractmethod
    def _close_locked(self) -> None: ...

    # -- helpers ---------------------------------------------------------------------------

    def _abandon(self, *socks: socket.socket | None) -> None:
        """Release what a failed constructor had opened, before it raises: nothing leaks."""
        for sock in socks:
            if sock is not None:
                sock.close()
        self._sel.close()

    def _watch(self, fd: int, mask: int) -> None:
        """Make the selector watch ``fd`` for ``mask`` (0 stops watching)."""
        old = self._masks.get(fd, 0)
        if mask == old:
            return
        if old == 0:
            self._sel.register(fd, mask)
        elif mask == 0:
            self._sel.unregister(fd)
        else:
            self._sel.modify(fd, mask)
        if mask:
            self._masks[fd] = mask
        else:
            self._masks.pop(fd, None)


_R = selectors.EVENT_READ
_W = selectors.EVENT_WRITE
