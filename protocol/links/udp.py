"""UDP links: ``udpin`` listens for many peers, ``udpout`` sends to one."""

from __future__ import annotations

import socket
from collections import deque
from typing import Any, Final

from protocol.errors import LinkError
from protocol.links.link import _R, _READ_SIZE, _W, Clock, Link, Peer, _format_addr, _reason
from protocol.links.url import LinkSpec, _resolve

_MAX_DATAGRAMS: Final = 512  # per recv call, so one busy peer cannot starve the caller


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
