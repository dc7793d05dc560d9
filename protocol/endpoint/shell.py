"""The endpoint on a :class:`~protocol.links.Link`: the sans-I/O core, fed what the link
reads and told the time by the clocks it is given."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from typing import Final

from protocol.endpoint.core import EndpointCore
from protocol.endpoint.signatures import AcceptUnsigned
from protocol.endpoint.stats import PeerStats
from protocol.links import Link, Peer
from protocol.messages import Message

Clock = Callable[[], float]

_PRUNE_EVERY: Final = 10.0
#: The most bytes :meth:`Endpoint.send_joined` puts in one write: a UDP datagram within a
#: 1,500-byte Ethernet MTU (twelve LOG_DATA frames).
JOIN_MAX: Final = 1400


class Endpoint:
    """MAVLink 2 over a link, as ``system_id``/``component_id``, signed if ``key`` is given.

    ``accept_unsigned(msg)`` decides which frames that are not signed with the key pass
    anyway (None: none). ``clock`` gives seconds for ``last_rx``; ``wall_clock`` gives
    Unix seconds for the signing timestamps. ``send`` may be called from any thread;
    ``poll``/``feed`` from one thread at a time. :attr:`core` is what does the work.
    """

    def __init__(
        self,
        link: Link,
        system_id: int,
        component_id: int,
        key: bytes | None = None,
        *,
        link_id: int = 0,
        accept_unsigned: AcceptUnsigned | None = None,
        clock: Clock = time.monotonic,
        wall_clock: Clock = time.time,
    ):
        self.link = link
        self.system_id = system_id
        self.component_id = component_id
        self._clock = clock
        self._wall_clock = wall_clock
        self.core = EndpointCore(
            system_id,
            component_id,
            key,
            link_id=link_id,
            accept_unsigned=accept_unsigned,
            wall=wall_clock(),
        )
        self._tx_lock = threading.Lock()
        self._next_prune = clock() + _PRUNE_EVERY

    @property
    def signed(self) -> bool:
        return self.core.signed

    def _wall(self) -> float | None:
        return self._wall_clock() if self.core.signed else None

    # -- receiving -------------------------------------------------------------------------

    def poll(self, timeout: float) -> list[tuple[Peer, Message]]:
        """Wait at most ``timeout`` s for data; return the good messages, with their peer."""
        chunks = self.link.recv(timeout)
        if not chunks:
            return []
        wall = self._wall()
        now = self._clock()
        if now >= self._next_prune:
            self._next_prune = now + _PRUNE_EVERY
            live = self.link.peers()
            with self._tx_lock:
                self.core.prune(now, live)
        receive = self.core.receive
        out: list[tuple[Peer, Message]] = []
        for peer, data in chunks:
            for msg in receive(peer, data, now, wall):
                out.append((peer, msg))
            wall = None  # once a poll, as the time moves on little within one
        return out

    def feed(self, peer: Peer, data: bytes) -> list[Message]:
        """Parse bytes received from ``peer`` (what poll does with each chunk)."""
        return self.core.receive(peer, data, self._clock())

    def pending(self, peer: Peer) -> int:
        """Bytes from ``peer`` held back for a frame not complete yet."""
        return self.core.pending(peer)

    # -- sending ---------------------------------------------------------------------------

    def pack(self, msg: Message) -> bytes:
        """Pack (and sign) ``msg`` as the next frame of this endpoint."""
        with self._tx_lock:
            return self.core.pack(msg, self._wall())

    def send(self, msg: Message, peer: Peer | None = None) -> None:
        """Send ``msg`` to ``peer``, or to every peer of the link if None. Never blocks.

        Each peer gets its own sequence numbers (see :meth:`EndpointCore.send`).
        """
        with self._tx_lock:
            targets = self.link.peers() if peer is None else [peer]
            if not targets:
                return  # nobody to send to (a udpin link before its first client)
            for target, data in self.core.send(msg, targets, self._wall()):
                self.link.send(data, target)

    def send_joined(self, msgs: Sequence[Message], peer: Peer) -> None:
        """Send ``msgs`` to ``peer``, in order, their frames joined into writes of at most
        :data:`JOIN_MAX` bytes: on UDP several frames a datagram, as ArduPilot sends a
        bulk transfer, so a burst costs a system call per datagram, not per frame."""
        with self._tx_lock:
            wall = self._wall()
            chunk = bytearray()
            send = self.link.send
            for msg in msgs:
                for _target, data in self.core.send(msg, (peer,), wall):
                    if chunk and len(chunk) + len(data) > JOIN_MAX:
                        send(bytes(chunk), peer)
                        chunk.clear()
                    chunk += data
            if chunk:
                send(bytes(chunk), peer)

    # -- counters --------------------------------------------------------------------------

    def stats(self) -> dict[Peer, PeerStats]:
        """A snapshot of every peer's counters."""
        return self.core.stats()

    def forget(self, peer: Peer) -> None:
        """Drop a peer's receive state and counters (a udpin peer that went away)."""
        with self._tx_lock:
            self.core.forget(peer)
