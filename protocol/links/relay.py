"""A serial device shared with other programs on the same machine, through loopback UDP.

One process can own a serial device: two readers of one tty each get half the bytes. A
:class:`SharedSerialLink` opens the device with an exclusive lock and relays it, as
mavlink-router or MAVProxy's ``--out`` do: every chunk read from the device is also sent
to each local client of a UDP socket bound to loopback, and every datagram a client sends
(one MAVLink frame, as an :class:`~protocol.endpoint.Endpoint` sends them) is written to
the device whole, between the owner's own frames. A client reaches it with the
``udpout:`` URL of :attr:`SharedSerialLink.relay_url`, as it would reach any robot.

The relay works on bytes, below the MAVLink layer: frames pass unchanged (signatures
included), a client's parser reassembles frames split across datagrams, and the device's
owner sees the clients' frames only as the robot's replies to them. A client silent for
``peer_timeout`` s is forgotten (a ground station sends its HEARTBEAT every second).
Datagrams a slow client cannot take are dropped and counted in
:attr:`SharedSerialLink.relay_dropped_bytes`; the owner never waits for a client.
"""

from __future__ import annotations

import socket
import time
from typing import Any, Final

from protocol.errors import LinkError
from protocol.links.link import DEFAULT_PEER_TIMEOUT, Clock, Peer, _format_addr, _reason
from protocol.links.serial import _SerialLink
from protocol.links.url import LinkSpec, parse_url

_R: Final = 1  # selectors.EVENT_READ
_MAX_DATAGRAMS: Final = 256
_READ_SIZE: Final = 65536


class SharedSerialLink(_SerialLink):
    """A serial device (``DEVICE[,BAUD]``) held exclusively and relayed on loopback UDP.

    ``relay_host`` is the address the relay binds (loopback unless told otherwise), on a
    port the system chooses. Raises LinkError if the device cannot be opened (in use by
    another program included) or the relay socket cannot be bound.
    """

    def __init__(
        self,
        url: str | LinkSpec,
        *,
        relay_host: str = "127.0.0.1",
        max_pending: int | None = None,
        peer_timeout: float = DEFAULT_PEER_TIMEOUT,
        clock: Clock = time.monotonic,
    ):
        spec = parse_url(url) if isinstance(url, str) else url
        if spec.kind != "serial":
            raise LinkError(f"{spec.url} is not a serial device: only those are relayed")
        limit = max_pending if max_pending is not None else max(1024, spec.baud // 20)
        super().__init__(spec, max_pending=limit, clock=clock, exclusive=True)
        try:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        except OSError as exc:
            self.close()
            raise LinkError(f"cannot open the relay of {spec.url}: {_reason(exc)}") from None
        try:
            sock.setblocking(False)
            sock.bind((relay_host, 0))
        except OSError as exc:
            sock.close()
            self.close()
            raise LinkError(
                f"cannot bind the relay of {spec.url} on {relay_host}: {_reason(exc)}"
            ) from None
        self._relay = sock
        self._relay_fd = sock.fileno()
        self._peer_timeout = peer_timeout
        self._clients: dict[Any, float] = {}  # address -> clock seconds of its last datagram
        #: The URL other local programs open to share the device.
        self.relay_url = f"udpout:{_format_addr(sock.getsockname())}"
        #: Bytes of the device's stream that a client could not take, and were dropped.
        self.relay_dropped_bytes = 0
        #: Frames the clients sent to the device.
        self.relayed_up = 0

    def clients(self) -> list[Peer]:
        """The local programs using the relay now."""
        with self._lock:
            return [Peer("udp", _format_addr(a)) for a in self._clients]

    def describe(self) -> str:
        return f"{super().describe()}, shared on {self.relay_url} ({len(self._clients)} clients)"

    def _prepare(self, now: float) -> float:
        wait = super()._prepare(now)
        self._watch(self._relay_fd, _R)
        return wait

    def _service(self, ready: dict[int, int], now: float) -> list[tuple[Peer, bytes]]:
        if ready.get(self._relay_fd, 0) & _R:
            self._from_clients(now)
        out = super()._service(ready, now)
        if self._clients:
            for _peer, data in out:
                self._to_clients(data)
            cutoff = now - self._peer_timeout
            for addr in [a for a, t in self._clients.items() if t < cutoff]:
                del self._clients[addr]
        return out

    def _from_clients(self, now: float) -> None:
        for _ in range(_MAX_DATAGRAMS):
            try:
                data, addr = self._relay.recvfrom(_READ_SIZE)
            except BlockingIOError:
                return
            except OSError as exc:
                self.last_error = f"relay: {_reason(exc)}"
                continue
            self._clients[addr] = now
            if data:
                self.relayed_up += 1
                self._send_locked(data, None)

    def _to_clients(self, data: bytes) -> None:
        for addr in list(self._clients):
            try:
                self._relay.sendto(data, addr)
            except OSError:  # full buffer (a slow client) or a client gone: its loss
                self.relay_dropped_bytes += len(data)

    def _close_locked(self) -> None:
        super()._close_locked()
        relay = getattr(self, "_relay", None)
        if relay is not None:
            relay.close()
