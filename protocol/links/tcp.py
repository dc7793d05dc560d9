"""TCP links: ``tcpin`` accepts many connections, ``tcp`` connects and reconnects."""

from __future__ import annotations

import contextlib
import errno
import os
import socket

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
    _format_addr,
    _join_host,
    _reason,
)
from protocol.links.streams import _Stream
from protocol.links.url import LinkSpec, _resolve


class _Conn:
    """One TCP connection of a tcpin link."""

    __slots__ = ("peer", "sock", "stream")

    def __init__(self, sock: socket.socket, peer: Peer, limit: int):
        self.sock = sock
        self.peer = peer
        self.stream = _Stream(sock.send, limit)


def _tune_tcp(sock: socket.socket) -> None:
    sock.setblocking(False)
    # Frames are small and latency matters more than packet count.
    with contextlib.suppress(OSError):
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)


class _TcpServerLink(Link):
    """tcpin: accept many connections; broadcast to all, reply to one."""

    def __init__(self, spec: LinkSpec, *, max_pending: int, clock: Clock):
        super().__init__(spec.url, max_pending=max_pending, clock=clock)
        server: socket.socket | None = None
        try:
            family, addr = _resolve(spec, socket.SOCK_STREAM)
            server = socket.socket(family, socket.SOCK_STREAM)
            # SO_REUSEADDR lets a restarted robot bind despite TIME_WAIT; on Linux it still
            # refuses a port that another socket is listening on.
            server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            server.setblocking(False)
            server.bind(addr)
            server.listen(16)
        except OSError as exc:
            self._abandon(server)
            raise LinkError(f"cannot listen on {spec.url}: {_reason(exc)}") from None
        except BaseException:
            self._abandon(server)
            raise
        self._server = server
        self._server_fd = server.fileno()
        self._url = f"tcpin:{_format_addr(server.getsockname())}"
        self._conns: dict[Peer, _Conn] = {}
        self._by_fd: dict[int, _Conn] = {}

    def peers(self) -> list[Peer]:
        with self._lock:
            return list(self._conns)

    def describe(self) -> str:
        return f"{self._url} ({len(self._conns)} connections)"

    def _drop(self, conn: _Conn, why: str) -> None:
        fd = conn.sock.fileno()
        self._watch(fd, 0)
        self._by_fd.pop(fd, None)
        self._conns.pop(conn.peer, None)
        self.dropped_bytes += len(conn.stream.pending)
        conn.sock.close()
        self.last_error = f"{conn.peer}: {why}"

    def _send_locked(self, data: bytes, peer: Peer | None) -> None:
        targets = list(self._conns.values()) if peer is None else [self._conns.get(peer)]
        for conn in targets:
            if conn is None:
                self.dropped_bytes += len(data)
                continue
            try:
                self.dropped_bytes += conn.stream.offer(data)
            except OSError as exc:
                self.dropped_bytes += len(data)
                self._drop(conn, _reason(exc))

    def _prepare(self, now: float) -> float:
        self._watch(self._server_fd, _R)
        for fd, conn in self._by_fd.items():
            self._watch(fd, _R | (_W if conn.stream.pending else 0))
        return float("inf")

    def _service(self, ready: dict[int, int], now: float) -> list[tuple[Peer, bytes]]:
        out: list[tuple[Peer, bytes]] = []
        if ready.pop(self._server_fd, 0):
            self._accept()
        for fd, events in ready.items():
            conn = self._by_fd.get(fd)
            if conn is None:
                continue
            try:
                if events & _W:
                    conn.stream.flush()
                if events & _R:
                    data = conn.sock.recv(_READ_SIZE)
                    if not data:
                        self._drop(conn, "closed by peer")
                        continue
                    out.append((conn.peer, data))
            except BlockingIOError:
                continue
            except OSError as exc:
                self._drop(conn, _reason(exc))
        return out

    def _accept(self) -> None:
        while True:
            try:
                sock, addr = self._server.accept()
            except BlockingIOError:
                return
            except OSError as exc:
                self.last_error = _reason(exc)
                return
            _tune_tcp(sock)
            conn = _Conn(sock, Peer("tcp", _format_addr(addr)), self.max_pending)
            self._conns[conn.peer] = conn
            self._by_fd[sock.fileno()] = conn

    def _pending_locked(self) -> int:
        return sum(len(c.stream.pending) for c in self._conns.values())

    def _close_locked(self) -> None:
        for conn in list(self._conns.values()):
            conn.sock.close()
        self._conns.clear()
        self._by_fd.clear()
        self._server.close()


class _TcpClientLink(Link):
    """tcp: one connection, re-established with backoff whenever it is lost."""

    def __init__(self, spec: LinkSpec, *, max_pending: int, clock: Clock):
        super().__init__(spec.url, max_pending=max_pending, clock=clock)
        self._peer = Peer("tcp", f"{_join_host(spec.host)}:{spec.port}")
        self._sock: socket.socket | None = None
        self._stream: _Stream | None = None
        self._connecting = False
        self._retry_at = 0.0
        self._backoff = _RETRY_MIN
        self._connected_at = 0.0
        try:
            self._family, self._addr = _resolve(spec, socket.SOCK_STREAM)
            self._start_connect(clock())
        except BaseException:
            self._abandon(self._sock)
            raise

    @property
    def connected(self) -> bool:
        return self._stream is not None and not self._connecting

    def peers(self) -> list[Peer]:
        return [self._peer] if self.connected else []

    def describe(self) -> str:
        if self.connected:
            return f"{self._url} (connected)"
        state = "connecting" if self._connecting else "waiting to reconnect"
        return f"{self._url} ({state}{': ' + self.last_error if self.last_error else ''})"

    def _start_connect(self, now: float) -> None:
        try:
            sock = socket.socket(self._family, socket.SOCK_STREAM)
        except OSError as exc:  # out of descriptors, say: try again later
            self._lost(now, _reason(exc))
            return
        try:
            _tune_tcp(sock)
            code = sock.connect_ex(self._addr)
        except OSError as exc:
            code = exc.errno or errno.EIO
        if code not in (0, errno.EINPROGRESS, errno.EWOULDBLOCK):
            sock.close()
            self._lost(now, os.strerror(code).lower())
            return
        self._sock = sock
        self._stream = _Stream(sock.send, self.max_pending)
        self._connecting = True

    def _lost(self, now: float, why: str) -> None:
        if self._sock is not None:
            self._watch(self._sock.fileno(), 0)
            self._sock.close()
        if self._stream is not None:
            self.dropped_bytes += len(self._stream.pending)
        self._sock = None
        self._stream = None
        self._connecting = False
        self.last_error = why
        self._retry_at = now + self._backoff
        self._backoff = min(self._backoff * 2, _RETRY_MAX)

    def _send_locked(self, data: bytes, peer: Peer | None) -> None:
        if not self.connected or (peer is not None and peer != self._peer):
            self.dropped_bytes += len(data)  # while the link is down, data is lost
            return
        assert self._stream is not None
        try:
            self.dropped_bytes += self._stream.offer(data)
        except OSError as exc:
            self.dropped_bytes += len(data)
            self._lost(self._clock(), _reason(exc))

    def _prepare(self, now: float) -> float:
        if self._sock is None:
            if now < self._retry_at:
                return self._retry_at - now
            self._start_connect(now)
            if self._sock is None:
                return max(self._retry_at - now, 0.0)
        assert self._stream is not None and self._sock is not None
        if self._connecting:
            self._watch(self._sock.fileno(), _W)
        else:
            self._watch(self._sock.fileno(), _R | (_W if self._stream.pending else 0))
        return float("inf")

    def _service(self, ready: dict[int, int], now: float) -> list[tuple[Peer, bytes]]:
        if self._sock is None or self._stream is None:
            return []
        events = ready.get(self._sock.fileno(), 0)
        if not events:
            return []
        if self._connecting:
            code = self._sock.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR)
            if code:
                self._lost(now, os.strerror(code).lower())
            else:
                self._connecting = False
                self._connected_at = now
                self.last_error = ""
            return []
        try:
            if events & _W:
                self._stream.flush()
            if events & _R:
                data = self._sock.recv(_READ_SIZE)
                if not data:
                    # After a connection that lasted, reconnect at once; a server that
                    # accepts and hangs up at once gets the growing backoff instead.
                    if now - self._connected_at > 1.0:
                        self._backoff = _RETRY_MIN
                        self._lost(now, "closed by peer")
                        self._retry_at = now
                    else:
                        self._lost(now, "closed by peer")
                    return []
                return [(self._peer, data)]
        except BlockingIOError:
            pass
        except OSError as exc:
            self._lost(now, _reason(exc))
        return []

    def _pending_locked(self) -> int:
        return len(self._stream.pending) if self._stream is not None else 0

    def _close_locked(self) -> None:
        if self._sock is not None:
            self._sock.close()
        self._sock = None
        self._stream = None
