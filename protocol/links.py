"""Byte links opened from URLs: UDP, TCP, serial devices and ptys.

The robot and the ground station open their links the same way, with the URL forms of
pymavlink and MAVProxy:

- ``udpin:HOST:PORT`` listens; every address that sends to it is a peer until it has been
  silent for ``peer_timeout`` seconds (``udp:`` is accepted as pymavlink's alias).
- ``udpout:HOST:PORT`` sends to one address and hears its replies.
- ``tcp:HOST:PORT`` connects, and reconnects with backoff when the server goes away.
- ``tcpin:HOST:PORT`` listens and accepts many connections, one peer each.
- ``DEVICE[,BAUD]`` is a serial device (``/dev/ttyUSB0,57600``, baud 57600 by default),
  reopened when it disappears and comes back.

:func:`open_pty_pair` gives the master end of a pty as a link and the slave's path, for a
simulated robot that a serial client can reach. A client may open the slave long after
the robot started: it gets recent frames, not the oldest (see :class:`_PtyMasterLink`).

A link never blocks its caller on send: what the socket or device cannot take now waits in
a bounded per-peer buffer, and once that is full whole chunks are dropped and counted in
:attr:`Link.dropped_bytes` (a torn chunk would corrupt the frame stream, so a chunk that
has started to go out is always finished). ``send`` may be called from any thread;
``recv`` from one thread at a time. No thread runs inside a link.
"""

from __future__ import annotations

import abc
import contextlib
import dataclasses
import errno
import os
import re
import selectors
import socket
import termios
import threading
import time
import tty
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType, TracebackType
from typing import Any, Final, Literal

from protocol.errors import LinkError, UrlError

Clock = Callable[[], float]

DEFAULT_BAUD: Final = 57600
#: Bytes a peer may have waiting before further chunks are dropped.
DEFAULT_MAX_PENDING: Final = 65536
#: Seconds of silence after which a udpin peer is forgotten.
DEFAULT_PEER_TIMEOUT: Final = 10.0
#: The simulated robot's default endpoint, and the ground station's way to reach it.
ROBOT_DEFAULT_URL: Final = "udpin:127.0.0.1:14550"
GCS_DEFAULT_URL: Final = "udpout:127.0.0.1:14550"

_FORMS: Final = (
    "expected udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT"
    " or DEVICE[,BAUD] such as /dev/ttyUSB0,57600"
)
_DIGITS: Final = re.compile(r"[0-9]+")
_READ_SIZE: Final = 65536
_MAX_DATAGRAMS: Final = 512  # per recv call, so one busy peer cannot starve the caller
_RETRY_MIN: Final = 0.05  # s, first reconnect delay
_RETRY_MAX: Final = 2.0  # s, longest reconnect delay

Kind = Literal["udpin", "udpout", "tcp", "tcpin", "serial"]
_SOCKET_KINDS: Final[Mapping[str, Kind]] = MappingProxyType(
    {"udpin": "udpin", "udp": "udpin", "udpout": "udpout", "tcp": "tcp", "tcpin": "tcpin"}
)


@dataclass(frozen=True)
class LinkSpec:
    """A parsed link URL. ``host``/``port`` for sockets, ``device``/``baud`` for serial."""

    kind: Kind
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = DEFAULT_BAUD

    @property
    def url(self) -> str:
        if self.kind == "serial":
            return f"{self.device},{self.baud}"
        return f"{self.kind}:{_join_host(self.host)}:{self.port}"

    @property
    def listens(self) -> bool:
        return self.kind in ("udpin", "tcpin")


@dataclass(frozen=True)
class Peer:
    """The other end of a link: ``kind`` (udp, tcp, serial, pty) and its address."""

    kind: str
    address: str

    def __str__(self) -> str:
        return f"{self.kind}:{self.address}"


def _bad(url: str, what: str) -> UrlError:
    return UrlError(f"bad link URL {url!r}: {what}; {_FORMS}")


def _join_host(host: str) -> str:
    return f"[{host}]" if ":" in host else host


def _split_host_port(url: str, rest: str) -> tuple[str, int]:
    if rest.startswith("["):
        close = rest.find("]")
        if close < 0 or not rest[close + 1 :].startswith(":"):
            raise _bad(url, "an IPv6 address needs the form [ADDRESS]:PORT")
        host, port_text = rest[1:close], rest[close + 2 :]
    else:
        host, sep, port_text = rest.rpartition(":")
        if not sep:
            raise _bad(url, "missing :PORT")
        if ":" in host:
            raise _bad(url, "an IPv6 address must be written in brackets, [ADDRESS]:PORT")
    # Not str.isdigit: it takes '²' (which int() refuses) and '٣' (which int() reads as 3).
    if not _DIGITS.fullmatch(port_text) or not 0 <= int(port_text) <= 65535:
        raise _bad(url, f"port {port_text!r} is not a number from 0 to 65535")
    return host, int(port_text)


def parse_url(url: str) -> LinkSpec:
    """Parse a link URL (forms in the module docstring); raise LinkError if malformed."""
    text = url.strip()
    if not text:
        raise _bad(url, "empty")
    prefix, sep, rest = text.partition(":")
    kind = _SOCKET_KINDS.get(prefix.lower()) if sep else None
    if kind is not None:
        host, port = _split_host_port(url, rest)
        spec = LinkSpec(kind, host, port)
        if not host:
            if not spec.listens:
                raise _bad(url, f"{kind} needs a host to reach")
            spec = LinkSpec(kind, "0.0.0.0", port)
        if port == 0 and not spec.listens:
            raise _bad(url, f"{kind} needs a port from 1 to 65535")
        return spec
    if text.startswith(("/", ".", "~")) or re.fullmatch(r"(?i)COM[0-9]+(,.*)?", text):
        device, sep, baud_text = text.partition(",")
        baud = DEFAULT_BAUD
        if sep:
            if not _DIGITS.fullmatch(baud_text.strip()) or int(baud_text) <= 0:
                raise _bad(url, f"baud rate {baud_text!r} is not a positive whole number")
            baud = int(baud_text)
        if not device.strip():
            raise _bad(url, "missing device path")
        return LinkSpec("serial", device=os.path.expanduser(device.strip()), baud=baud)
    if sep and "/" not in prefix:
        raise _bad(url, f"unknown link type {prefix!r}")
    raise _bad(url, "not a link URL")


def reaching_url(url: str) -> str:
    """The URL a peer opens to reach the listening link at ``url`` (udpin -> udpout,
    tcpin -> tcp, same host and port). Raises LinkError for a link that does not listen."""
    spec = parse_url(url)
    kinds: dict[str, Kind] = {"udpin": "udpout", "tcpin": "tcp"}
    if spec.kind not in kinds:
        raise LinkError(f"{url} does not listen: nothing to reach")
    return dataclasses.replace(spec, kind=kinds[spec.kind]).url


def _reason(exc: OSError) -> str:
    """A short lower-case reason for an OS error ('address already in use')."""
    if exc.errno is not None:
        return os.strerror(exc.errno).lower()
    return str(exc) or type(exc).__name__


def _format_addr(addr: Any) -> str:
    return f"{_join_host(str(addr[0]))}:{addr[1]}"


def _resolve(spec: LinkSpec, socktype: int) -> tuple[int, Any]:
    try:
        infos = socket.getaddrinfo(spec.host, spec.port, 0, socktype)
    except (socket.gaierror, UnicodeError) as exc:
        raise LinkError(f"cannot resolve host {spec.host!r} of {spec.url}: {exc}") from None
    family, _, _, _, addr = infos[0]
    return family, addr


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


class _UdpLink(Link):
    """udpin (listen, many peers) or udpout (one fixed peer)."""

    def __init__(self, spec: LinkSpec, *, max_pending: int, peer_timeout: float, clock: Clock):
        super().__init__(spec.url, max_pending=max_pending, clock=clock)
        self._listen = spec.listens
        self._peer_timeout = peer_timeout
        sock: socket.socket | None = None
        try:
            family, addr = _resolve(spec, socket.SOCK_DGRAM)
            sock = socket.socket(family, socket.SOCK_DGRAM)
            sock.setblocking(False)
            if self._listen:
                sock.bind(addr)
            else:
                sock.connect(addr)
        except OSError as exc:
            self._abandon(sock)
            verb = "listen on" if self._listen else "send to"
            raise LinkError(f"cannot {verb} {spec.url}: {_reason(exc)}") from None
        except BaseException:
            self._abandon(sock)
            raise
        self._sock = sock
        self._fd = sock.fileno()
        if self._listen:
            self._url = f"udpin:{_format_addr(sock.getsockname())}"
        self._target = None if self._listen else Peer("udp", _format_addr(addr))
        self._addr_peer: dict[Any, Peer] = {}
        self._peer_addr: dict[Peer, Any] = {}
        self._last_seen: dict[Peer, float] = {}
        self._queue: deque[tuple[Any, bytes]] = deque()
        self._queued = 0

    def peers(self) -> list[Peer]:
        if self._target is not None:
            return [self._target]
        with self._lock:
            self._forget(self._clock())
            return list(self._last_seen)

    def describe(self) -> str:
        if self._target is not None:
            return self._url
        return f"{self._url} ({len(self._last_seen)} peers)"

    def _forget(self, now: float) -> None:
        cutoff = now - self._peer_timeout
        for peer in [p for p, t in self._last_seen.items() if t < cutoff]:
            del self._last_seen[peer]
            self._addr_peer.pop(self._peer_addr.pop(peer), None)

    def _send_locked(self, data: bytes, peer: Peer | None) -> None:
        if self._target is not None:
            if peer is None or peer == self._target:
                self._send_one(None, data)
            return
        if peer is None:
            for addr in self._peer_addr.values():
                self._send_one(addr, data)
            return
        addr = self._peer_addr.get(peer)
        if addr is None:
            self.dropped_bytes += len(data)  # a peer that was forgotten or never seen
            return
        self._send_one(addr, data)

    def _send_one(self, addr: Any, data: bytes) -> None:
        if self._queue:
            if self._queued + len(data) > self.max_pending:
                self.dropped_bytes += len(data)
                return
            self._queue.append((addr, data))
            self._queued += len(data)
            self._flush()
            return
        try:
            if addr is None:
                self._sock.send(data)
            else:
                self._sock.sendto(data, addr)
        except BlockingIOError:
            self._queue.append((addr, data))
            self._queued += len(data)
        except OSError as exc:
            # ICMP "port unreachable" from an earlier datagram, a vanished route: UDP is
            # best effort, so the datagram is lost, not the link.
            self.dropped_bytes += len(data)
            self.last_error = _reason(exc)

    def _flush(self) -> None:
        while self._queue:
            addr, data = self._queue[0]
            try:
                if addr is None:
                    self._sock.send(data)
                else:
                    self._sock.sendto(data, addr)
            except BlockingIOError:
                return
            except OSError as exc:
                self.dropped_bytes += len(data)
                self.last_error = _reason(exc)
            self._queue.popleft()
            self._queued -= len(data)

    def _prepare(self, now: float) -> float:
        self._watch(self._fd, _R | (_W if self._queue else 0))
        return float("inf")

    def _service(self, ready: dict[int, int], now: float) -> list[tuple[Peer, bytes]]:
        events = ready.get(self._fd, 0)
        if events & _W:
            self._flush()
        out: list[tuple[Peer, bytes]] = []
        if events & _R:
            for _ in range(_MAX_DATAGRAMS):
                try:
                    data, addr = self._sock.recvfrom(_READ_SIZE)
                except BlockingIOError:
                    break
                except OSError as exc:
                    # A connected udpout socket reports an unreachable port here.
                    self.last_error = _reason(exc)
                    continue
                if self._target is not None:
                    out.append((self._target, data))
                    continue
                peer = self._addr_peer.get(addr)
                if peer is None:
                    peer = Peer("udp", _format_addr(addr))
                    self._addr_peer[addr] = peer
                    self._peer_addr[peer] = addr
                self._last_seen[peer] = now
                out.append((peer, data))
        if self._target is None:
            self._forget(now)
        return out

    def _pending_locked(self) -> int:
        return self._queued

    def _close_locked(self) -> None:
        self._sock.close()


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


def open_link(
    url: str | LinkSpec,
    *,
    max_pending: int | None = None,
    peer_timeout: float = DEFAULT_PEER_TIMEOUT,
    clock: Clock = time.monotonic,
) -> Link:
    """Open the link a URL names (see the module docstring). Raises LinkError.

    ``max_pending`` bounds the bytes waiting per peer (default 64 KiB for sockets, about
    half a second of the baud rate for serial); ``peer_timeout`` (s) is how long a udpin
    peer may stay silent before it is forgotten; ``clock`` gives seconds.
    """
    spec = parse_url(url) if isinstance(url, str) else url
    if spec.kind == "serial":
        limit = max_pending if max_pending is not None else max(1024, spec.baud // 20)
        return _SerialLink(spec, max_pending=limit, clock=clock)
    limit = max_pending if max_pending is not None else DEFAULT_MAX_PENDING
    if spec.kind in ("udpin", "udpout"):
        return _UdpLink(spec, max_pending=limit, peer_timeout=peer_timeout, clock=clock)
    if spec.kind == "tcpin":
        return _TcpServerLink(spec, max_pending=limit, clock=clock)
    return _TcpClientLink(spec, max_pending=limit, clock=clock)


def open_pty_pair(
    *, max_pending: int = DEFAULT_MAX_PENDING, clock: Clock = time.monotonic
) -> tuple[Link, str]:
    """A new pty: its master end as a Link, and the slave path a serial client opens.

    While nobody reads the slave, what waits is kept to the newest ``max_pending`` bytes
    (and the kernel's own queue), so a client that opens it late starts near the present.
    """
    link = _PtyMasterLink(max_pending=max_pending, clock=clock)
    return link, link.path
