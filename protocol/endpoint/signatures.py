"""Signing: what a keyed endpoint admits, and the time its own frames carry.

The check is stricter than pymavlink's own, which updates a stream's timestamp before it
verifies the signature (one forged frame with a future timestamp then locks the real
sender out) and keeps timestamps per parser (a frame captured from one peer could be
replayed from another address as a "new stream"). Here the signature is verified first
(:meth:`Signing.genuine`, which the framer applies); a timestamp must exceed the last one
of its (link id, system, component) stream from that peer and lie within a minute of the
newest time known; and a frame already accepted from any peer within that minute is
refused as a replay.

Restarts open no replay window, and nothing is written to disk for it: a timestamp must
also be later than the moment the endpoint started (MAVLink timestamps are wall-clock
time), so nothing captured before a restart is accepted after it; and the endpoint
stamps its own frames with at least the wall clock and the newest timestamp it has
accepted, so that after its own restart its frames are again newer than before. This
asks of the two sides' clocks what MAVLink's one-minute window already does (to agree),
and of each wall clock not to go back across a restart. A peer whose clock is behind
catches up on the first frame it hears from us, as pymavlink's senders do.
"""

from __future__ import annotations

import hashlib
import hmac
from collections import deque
from collections.abc import Callable
from typing import Final

from protocol.endpoint.framing import SIGNATURE_LEN, SIGNED
from protocol.messages import Message

AcceptUnsigned = Callable[[Message], bool]

#: MAVLink signing timestamps count 10 us units since 2015-01-01 00:00 UTC.
EPOCH_2015: Final = 1420070400
TICKS_PER_S: Final = 100_000
#: How far behind the newest known time a signed frame may be (the MAVLink one minute).
WINDOW: Final = 60 * TICKS_PER_S
#: Cap on remembered signatures (about 80 bytes each) whatever the traffic.
_MAX_REMEMBERED: Final = 200_000


def wall_ticks(wall: float) -> int:
    """Unix seconds as a MAVLink signing timestamp."""
    return int((wall - EPOCH_2015) * TICKS_PER_S)


def allow_heartbeats_from_others(own_system_id: int) -> AcceptUnsigned:
    """An ``accept_unsigned`` callback passing HEARTBEATs of other systems (the robot's)."""
    from protocol.messages import Heartbeat

    def allow(msg: Message) -> bool:
        return isinstance(msg, Heartbeat) and msg.get_srcSystem() != own_system_id

    return allow


def allow_heartbeats_and_radios(own_system_id: int) -> AcceptUnsigned:
    """An ``accept_unsigned`` callback passing HEARTBEATs of other systems and RADIO_STATUS:
    a telemetry radio inserts its report unsigned, having no key, and MAVLink's signing
    rules let a system accept it so (what it can do is slow the streams down)."""
    from protocol.messages import RadioStatus

    heartbeats = allow_heartbeats_from_others(own_system_id)

    def allow(msg: Message) -> bool:
        return isinstance(msg, RadioStatus) or heartbeats(msg)

    return allow


class Signing:
    """The signing state shared by all peers of an endpoint: the key, the newest time
    known, and the signatures accepted within the last minute.

    ``wall`` is the Unix time the endpoint starts at: nothing stamped before it is
    accepted, so what was sent before a restart cannot be replayed after it.
    """

    def __init__(self, key: bytes, wall: float):
        if len(key) != 32:
            raise ValueError("a MAVLink signing key has 32 bytes")
        self.key = key
        self._hasher = hashlib.sha256(key)
        self.timestamp = wall_ticks(wall)
        self.floor = self.timestamp
        self._seen: set[bytes] = set()
        self._order: deque[tuple[int, bytes]] = deque()

    def genuine(self, frame: bytearray) -> bool:
        """Whether a signed frame's signature is the key's (nothing else is checked)."""
        hasher = self._hasher.copy()
        hasher.update(frame[:-6])
        return hmac.compare_digest(hasher.digest()[:6], bytes(frame[-6:]))

    def advance(self, wall: float) -> None:
        """Keep the reference time up with the wall clock (it never goes back)."""
        now = wall_ticks(wall)
        if now > self.timestamp:
            self.timestamp = now

    def fresh(self, streams: dict[tuple[int, int, int], int], frame: bytearray) -> bool:
        """Whether a genuine frame is new (no replay); if so, it is remembered.

        ``streams`` holds the last timestamp of each (link id, system, component) stream
        of the frame's peer.
        """
        stamp = int.from_bytes(frame[-12:-6], "little")
        stream = (frame[-SIGNATURE_LEN], frame[5], frame[6])
        last = streams.get(stream)
        if (
            (last is not None and stamp <= last)
            or stamp < self.timestamp - WINDOW
            or stamp < self.floor
        ):
            return False
        token = bytes(frame[-SIGNATURE_LEN:])
        if token in self._seen:
            return False
        streams[stream] = stamp
        if stamp > self.timestamp:
            self.timestamp = stamp
        self._remember(token, stamp)
        return True

    def _remember(self, token: bytes, stamp: int) -> None:
        self._seen.add(token)
        order = self._order
        order.append((stamp, token))
        oldest = self.timestamp - WINDOW
        while order and (order[0][0] < oldest or len(order) > _MAX_REMEMBERED):
            self._seen.discard(order.popleft()[1])


class SignatureGate:
    """Admits what one peer sends under signing: genuine fresh frames, and the frames
    ``accept_unsigned`` allows (an unsigned HEARTBEAT, a replayed one: they pass as
    unsigned, ``msg._signed`` False). Refusals are counted by kind."""

    __slots__ = ("_accept", "_signing", "bad_signatures", "replays", "streams", "unsigned")

    def __init__(self, signing: Signing, accept_unsigned: AcceptUnsigned | None = None):
        self._signing = signing
        self._accept = accept_unsigned
        self.streams: dict[tuple[int, int, int], int] = {}
        self.unsigned = 0
        self.bad_signatures = 0
        self.replays = 0

    @property
    def rejects(self) -> int:
        return self.unsigned + self.bad_signatures + self.replays

    def admit(self, msgs: list[Message]) -> list[Message]:
        """The messages (of decoded, framed frames, in order) that signing lets through."""
        out: list[Message] = []
        fresh = self._signing.fresh
        streams = self.streams
        accept = self._accept
        for msg in msgs:
            if msg._signed:
                if fresh(streams, msg._msgbuf):
                    out.append(msg)
                    continue
                msg._signed = False
                replayed = True
            else:
                replayed = False
            if accept is not None and accept(msg):
                out.append(msg)
            elif replayed:
                self.replays += 1
            elif msg._header.incompat_flags & SIGNED:
                self.bad_signatures += 1
            else:
                self.unsigned += 1
        return out
