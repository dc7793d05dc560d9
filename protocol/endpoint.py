"""MAVLink 2 over a :class:`~protocol.links.Link`: framing, signing and per-peer counters.

Each peer has its own receive state (a pymavlink ``MAVLink`` object made with
``robust_parsing=True``, the bytes of an unfinished frame, the sequence numbers seen);
one shared sending object packs every outgoing message once, so a broadcast costs one
pack whatever the number of peers.

Framing is done here and each complete frame is handed to pymavlink's ``decode``. The
reason is pymavlink's ``parse_buffer``: after a truncated or corrupt frame it skips the
whole length the bad header claimed, and it takes random bytes that start with 0xFD and
an unknown message id for a frame; both swallow the good frames that follow. Here a
candidate frame that fails its checksum, or carries an unknown id (whose checksum cannot
be checked), gives up only its first byte and the scan resumes inside it; an unfinished
candidate at the end of the data is abandoned as soon as a complete, valid frame starts
after it. Bad data is counted once per corrupt region, never raised.

Loss is counted from the sequence numbers of each (system, component) stream, in a way
that survives a network that reorders and duplicates: a frame that comes late fills the
gap it had left (it is counted ``late``, not lost), and a frame received again within
:data:`DUPLICATE_WINDOW` s (same sequence number, same checksum) is dropped and counted
as a duplicate, so that no command runs twice because a radio sent it twice.

Signing (with a key): outgoing frames are signed; incoming frames are accepted only if
signed with the key, except those ``accept_unsigned`` allows. The check is stricter than
pymavlink's own, which updates a stream's timestamp before it verifies the signature
(one forged frame with a future timestamp then locks the real sender out) and keeps
timestamps per parser (a frame captured from one peer could be replayed from another
address as a "new stream"). Here the signature is verified first; a timestamp must exceed
the last one of its (link id, system, component) stream from that peer and lie within a
minute of the newest time known; and a frame already accepted from any peer within that
minute is refused as a replay.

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

import copy
import dataclasses
import hashlib
import hmac
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Final

from protocol.links import Link, Peer
from protocol.messages import MAVLink, Message, UnknownMessage, dialect

Clock = Callable[[], float]
AcceptUnsigned = Callable[[Message], bool]

_V2: Final = 0xFD
_V1: Final = 0xFE
_SIGNED: Final = 0x01
_SIGNATURE_LEN: Final = 13
#: MAVLink signing timestamps count 10 us units since 2015-01-01 00:00 UTC.
_EPOCH_2015: Final = 1420070400
_TICKS_PER_S: Final = 100_000
#: How far behind the newest known time a signed frame may be (the MAVLink one minute).
_WINDOW: Final = 60 * _TICKS_PER_S
#: Cap on remembered signatures (about 80 bytes each) whatever the traffic.
_MAX_REMEMBERED: Final = 200_000

#: Peers gone from the link and silent this long (s) lose their state and counters.
_FORGET_AFTER: Final = 60.0
_PRUNE_EVERY: Final = 10.0

mavlink_map: Final = dialect.mavlink_map
x25crc: Final = dialect.x25crc

_REJECT_BAD: Final = "bad signature"
_REJECT_REPLAY: Final = "replayed"


@dataclass(slots=True)
class PeerStats:
    """Counters of one peer. Bytes and frames are counts; ``last_rx`` is clock seconds."""

    frames_ok: int = 0
    """Frames decoded and passed on."""
    frames_out: int = 0
    bytes_in: int = 0
    bytes_out: int = 0
    bad_crc: int = 0
    """Corrupt regions: candidate frames with a bad checksum or an impossible header."""
    junk_bytes: int = 0
    """Bytes outside any frame (line noise, a stream joined mid-frame)."""
    unknown_ids: int = 0
    """Frames with a message id outside the dialect."""
    seq_lost: int = 0
    """Frames missing from the per-(system, component) sequence numbers, modulo 256; a
    frame that comes late, after frames sent after it, is no longer counted missing."""
    late: int = 0
    """Frames that came after frames sent after them (reordered on the way)."""
    duplicates: int = 0
    """Frames received twice within :data:`DUPLICATE_WINDOW` s (the same sequence number
    and checksum as one of the last 128 of their stream), dropped. With a key, a signed
    frame received twice is refused and counted as one of the ``replays`` instead."""
    signing_rejects: int = 0
    """Frames refused by signing: the sum of the three counts below."""
    unsigned_rejects: int = 0
    bad_signatures: int = 0
    replays: int = 0
    last_rx: float | None = None

    @property
    def loss_percent(self) -> float:
        """Share of frames lost, from sequence gaps, in percent (0 before any frame)."""
        seen = self.frames_ok + self.seq_lost
        return 100.0 * self.seq_lost / seen if seen else 0.0

    def describe(self) -> str:
        """Every count as ``name value``, comma separated, for a log line."""
        return ", ".join(
            f"{f.name} {getattr(self, f.name)}"
            for f in dataclasses.fields(self)
            if f.name != "last_rx"
        )


def allow_heartbeats_from_others(own_system_id: int) -> AcceptUnsigned:
    """An ``accept_unsigned`` callback passing HEARTBEATs of other systems (the robot's)."""
    from protocol.messages import Heartbeat

    def allow(msg: Message) -> bool:
        return isinstance(msg, Heartbeat) and msg.get_srcSystem() != own_system_id

    return allow


class _Signing:
    """Signing state shared by all peers of an endpoint: key, time, recent signatures."""

    def __init__(self, key: bytes, wall_clock: Clock):
        if len(key) != 32:
            raise ValueError("a MAVLink signing key has 32 bytes")
        self.key = key
        self.hasher = hashlib.sha256(key)
        self.wall_clock = wall_clock
        self.timestamp = self.wall_ticks()
        #: Nothing stamped before this endpoint started is accepted: what was sent before
        #: a restart cannot be replayed after it, with no state kept across restarts.
        self.floor = self.timestamp
        self.seen: set[bytes] = set()
        self.order: deque[tuple[int, bytes]] = deque()

    def wall_ticks(self) -> int:
        return int((self.wall_clock() - _EPOCH_2015) * _TICKS_PER_S)

    def advance(self) -> None:
        """Keep the reference time up with the wall clock (it never goes back)."""
        now = self.wall_ticks()
        if now > self.timestamp:
            self.timestamp = now

    def remember(self, token: bytes, stamp: int) -> None:
        self.seen.add(token)
        order = self.order
        order.append((stamp, token))
        oldest = self.timestamp - _WINDOW
        while order and (order[0][0] < oldest or len(order) > _MAX_REMEMBERED):
            self.seen.discard(order.popleft()[1])


def _accept_everything(mav: Any, msg_id: int) -> bool:
    # Signing policy is applied by the endpoint after decoding, where the message (not
    # just its id) is known; pymavlink must not turn refused frames into BAD_DATA.
    return True


class _Parser(MAVLink):  # type: ignore[misc]
    """pymavlink's decoder for one peer, with the endpoint's signature check."""

    def __init__(self, signing: _Signing | None):
        super().__init__(None, 0, 0)
        self.robust_parsing = True
        self._shared = signing
        self.streams: dict[tuple[int, int, int], int] = {}
        self.reject = ""
        if signing is not None:
            self.signing.secret_key = signing.key
            self.signing.allow_unsigned_callback = _accept_everything

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        shared = self._shared
        assert shared is not None
        hasher = shared.hasher.copy()
        hasher.update(msgbuf[:-6])
        if not hmac.compare_digest(hasher.digest()[:6], bytes(msgbuf[-6:])):
            self.reject = _REJECT_BAD
            return False
        stamp = int.from_bytes(msgbuf[-12:-6], "little")
        stream = (msgbuf[-13], srcSystem, srcComponent)
        last = self.streams.get(stream)
        if (
            (last is not None and stamp <= last)
            or stamp < shared.timestamp - _WINDOW
            or stamp < shared.floor
        ):
            self.reject = _REJECT_REPLAY
            return False
        token = bytes(msgbuf[-_SIGNATURE_LEN:])
        if token in shared.seen:
            self.reject = _REJECT_REPLAY
            return False
        self.streams[stream] = stamp
        if stamp > shared.timestamp:
            shared.timestamp = stamp
        shared.remember(token, stamp)
        return True


_MISSING: Final = -1
_UNKNOWN: Final = 0
#: How long (s) after a frame the same frame again counts as a duplicate. Long enough for
#: a network's duplicates (netem's, a radio's retransmissions); short enough that a
#: sender that never increments its sequence number is heard at 1 Hz.
DUPLICATE_WINDOW: Final = 0.5


class _Sequence:
    """What one (system, component) stream of a peer has shown of its sequence numbers.

    ``last`` is the newest sequence number; ``marks[s]`` says, for the 128 numbers up to
    it, whether frame ``s`` is missing or which checksum it carried (plus one), and
    ``stamps[s]`` when it came, so that a late frame fills its gap and a frame received
    twice is known as such. Numbers more than 128 behind the newest are taken for new
    ones: that is how a stream that restarts from 0 comes back in step.
    """

    __slots__ = ("last", "marks", "stamps")

    def __init__(self, seq: int, mark: int, now: float):
        self.last = seq
        self.marks = [_UNKNOWN] * 256
        self.stamps = [0.0] * 256
        self.marks[seq] = mark
        self.stamps[seq] = now


class _PeerState:
    __slots__ = ("parser", "rest", "seqs", "shadow", "stats")

    def __init__(self, signing: _Signing | None):
        self.parser = _Parser(signing)
        self.rest: bytearray | None = None
        self.shadow = 0
        self.seqs: dict[int, _Sequence] = {}
        self.stats = PeerStats()


def _frame_within(buf: bytearray, lo: int, hi: int, n: int) -> int | None:
    """Where, in ``lo`` .. ``hi``, a complete frame with a valid checksum starts (its
    signature unchecked: it may still be decoded once, by the caller), or None."""
    j = _next_marker(buf, lo)
    while j < hi:
        if buf[j] == _V2:
            if n - j >= 12 and not buf[j + 2] & 0xFE:
                end = j + 10 + buf[j + 1]  # where its checksum is
                msg_id = buf[j + 7] | buf[j + 8] << 8 | buf[j + 9] << 16
                sig = _SIGNATURE_LEN if buf[j + 2] & _SIGNED else 0
                if end + 2 + sig <= n and _checksum_ok(buf, j, end, msg_id):
                    return j
        elif n - j >= 8:
            end = j + 6 + buf[j + 1]
            if end + 2 <= n and _checksum_ok(buf, j, end, buf[j + 5]):
                return j
        j = _next_marker(buf, j + 1)
    return None


def _checksum_ok(buf: bytearray, start: int, end: int, msg_id: int) -> bool:
    cls = mavlink_map.get(msg_id)
    if cls is None:
        return False
    crc = x25crc(buf[start + 1 : end])
    crc.accumulate(bytes([cls.crc_extra]))
    return bool(crc.crc == (buf[end] | buf[end + 1] << 8))


def _next_marker(buf: bytearray, start: int) -> int:
    """Index of the next 0xFD or 0xFE at or after ``start``, or len(buf)."""
    a = buf.find(_V2, start)
    b = buf.find(_V1, start)
    if a < 0:
        return b if b >= 0 else len(buf)
    return a if b < 0 or a < b else b


class Endpoint:
    """MAVLink 2 over a link, as ``system_id``/``component_id``, signed if ``key`` is given.

    ``accept_unsigned(msg)`` decides which frames that are not signed with the key pass
    anyway (None: none). ``clock`` gives seconds for ``last_rx``; ``wall_clock`` gives
    Unix seconds for the signing timestamps. ``send`` may be called from any thread;
    ``poll``/``feed`` from one thread at a time.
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
        self._accept_unsigned = accept_unsigned
        self._signing = _Signing(key, wall_clock) if key is not None else None
        self._peers: dict[Peer, _PeerState] = {}
        self._peers_lock = threading.Lock()
        self._next_prune = clock() + _PRUNE_EVERY
        self._tx_lock = threading.Lock()
        self._tx = MAVLink(None, system_id, component_id)
        self._tx_seq: dict[Peer, int] = {}
        if self._signing is not None:
            self._tx.signing.secret_key = key
            self._tx.signing.sign_outgoing = True
            self._tx.signing.link_id = link_id
            self._tx.signing.timestamp = self._signing.timestamp

    @property
    def signed(self) -> bool:
        return self._signing is not None

    # -- receiving -------------------------------------------------------------------------

    def poll(self, timeout: float) -> list[tuple[Peer, Message]]:
        """Wait at most ``timeout`` s for data; return the good messages, with their peer."""
        chunks = self.link.recv(timeout)
        if not chunks:
            return []
        if self._signing is not None:
            self._signing.advance()
        now = self._clock()
        if now >= self._next_prune:
            self._prune(now)
        out: list[tuple[Peer, Message]] = []
        for peer, data in chunks:
            state = self._peers.get(peer) or self._state(peer)
            for msg in self._feed(state, data, now):
                out.append((peer, msg))
        return out

    def feed(self, peer: Peer, data: bytes) -> list[Message]:
        """Parse bytes received from ``peer`` (what poll does with each chunk)."""
        state = self._peers.get(peer) or self._state(peer)
        return self._feed(state, data, self._clock())

    def pending(self, peer: Peer) -> int:
        """Bytes from ``peer`` held back for a frame not complete yet."""
        state = self._peers.get(peer)
        return 0 if state is None or state.rest is None else len(state.rest)

    def _state(self, peer: Peer) -> _PeerState:
        with self._peers_lock:  # poll and send may meet a new peer at the same time
            state = self._peers.get(peer)
            if state is None:
                state = self._peers[peer] = _PeerState(self._signing)
            return state

    def _feed(self, st: _PeerState, data: bytes, now: float) -> list[Message]:
        stats = st.stats
        stats.bytes_in += len(data)
        stats.last_rx = now
        if st.rest is not None:
            buf = st.rest
            buf += data
        else:
            buf = bytearray(data)
        n = len(buf)
        i = 0
        shadow = st.shadow
        decode = st.parser.decode
        seqs = st.seqs
        unknown_cls = UnknownMessage
        check = self._signing is not None
        out: list[Message] = []
        bad = unknown = junk = lost = late = dups = 0
        while i < n:
            c = buf[i]
            if c == _V2:
                if n - i < 12:
                    break
                flags = buf[i + 2]
                total = buf[i + 1] + (25 if flags & _SIGNED else 12)
                at = i + 4  # seq, system, component
            elif c == _V1:
                if n - i < 8:
                    break
                flags = 0
                total = buf[i + 1] + 8
                at = i + 2
            else:
                j = _next_marker(buf, i + 1)
                if j > shadow:
                    junk += j - (i if i > shadow else shadow)
                i = j
                continue
            if i + total > n:
                found = self._resync(decode, buf, i, n)
                if found is None:
                    break
                if i >= shadow:
                    bad += 1
                i, total, at, flags, msg = found
            else:
                msg = None
                if not flags & 0xFE:
                    try:
                        msg = decode(buf[i : i + total])
                    except Exception:  # pymavlink raises several types on bad input
                        msg = None
                if msg is None or msg.__class__ is unknown_cls:
                    if i >= shadow:
                        if msg is None:
                            bad += 1
                        else:
                            unknown += 1
                        shadow = i + total
                    i += 1
                    continue
            seq = buf[at]
            key = buf[at + 1] << 8 | buf[at + 2]
            # The checksum (before the signature, if any) tells a frame received twice.
            end = i + total - (_SIGNATURE_LEN if flags & _SIGNED else 0)
            mark = 1 + (buf[end - 2] | buf[end - 1] << 8)
            if check and not msg._signed and flags & _SIGNED and st.parser.reject == _REJECT_BAD:
                # A frame cut short in its signature takes the start of the next frame for
                # the rest of it, and fails: let that frame have its bytes back.
                nxt = _frame_within(buf, i + total - _SIGNATURE_LEN, i + total, n)
                if nxt is not None:
                    if i >= shadow:
                        bad += 1
                    i = nxt
                    shadow = 0
                    continue
            i += total
            shadow = 0
            if check and not msg._signed and not self._allowed(st, msg, flags):
                continue
            stream = seqs.get(key)
            if stream is None:
                seqs[key] = _Sequence(seq, mark, now)
            else:
                ahead = (seq - stream.last) & 0xFF
                marks = stream.marks
                if 0 < ahead < 128:
                    for skipped in range(stream.last + 1, stream.last + ahead):
                        marks[skipped & 0xFF] = _MISSING
                    lost += ahead - 1
                    stream.last = seq
                elif marks[seq] == mark and now - stream.stamps[seq] <= DUPLICATE_WINDOW:
                    dups += 1
                    continue
                elif marks[seq] == _MISSING and ahead:
                    lost -= 1
                    late += 1
                marks[seq] = mark
                stream.stamps[seq] = now
            out.append(msg)
        if i < n:
            st.rest = buf[i:]
            st.shadow = shadow - i if shadow > i else 0
        else:
            st.rest = None
            st.shadow = 0
        stats.frames_ok += len(out)
        if bad or unknown or junk or lost or late or dups:
            stats.bad_crc += bad
            stats.unknown_ids += unknown
            stats.junk_bytes += junk
            stats.seq_lost += lost
            stats.late += late
            stats.duplicates += dups
        return out

    @staticmethod
    def _resync(
        decode: Callable[[bytearray], Message], buf: bytearray, i: int, n: int
    ) -> tuple[int, int, int, int, Message] | None:
        """Find a complete valid frame after the unfinished candidate at ``i``."""
        j = i + 1
        while True:
            j = _next_marker(buf, j)
            if j >= n:
                return None
            if buf[j] == _V2:
                flags = buf[j + 2] if n - j >= 3 else 0xFF
                total = buf[j + 1] + (25 if flags & _SIGNED else 12) if n - j >= 2 else n
                at = j + 4
            else:
                flags = 0
                total = buf[j + 1] + 8 if n - j >= 2 else n
                at = j + 2
            if j + total <= n and not flags & 0xFE:
                try:
                    msg = decode(buf[j : j + total])
                except Exception:  # not a frame after all
                    msg = None
                if msg is not None and msg.__class__ is not UnknownMessage:
                    return j, total, at, flags, msg
            j += 1

    def _allowed(self, st: _PeerState, msg: Message, flags: int) -> bool:
        """Whether a frame not signed with our key passes; counts the refusals."""
        if self._accept_unsigned is not None and self._accept_unsigned(msg):
            return True
        stats = st.stats
        stats.signing_rejects += 1
        if not flags & _SIGNED:
            stats.unsigned_rejects += 1
        elif st.parser.reject == _REJECT_REPLAY:
            stats.replays += 1
        else:
            stats.bad_signatures += 1
        return False

    # -- sending ---------------------------------------------------------------------------

    def pack(self, msg: Message) -> bytes:
        """Pack (and sign) ``msg`` as the next frame of this endpoint."""
        with self._tx_lock:
            return self._pack_locked(msg)

    def _pack_locked(self, msg: Message) -> bytes:
        tx = self._tx
        signing = self._signing
        if signing is not None:
            signing.advance()
            if signing.timestamp > tx.signing.timestamp:
                tx.signing.timestamp = signing.timestamp
        data: bytes = msg.pack(tx)
        tx.seq = (tx.seq + 1) & 0xFF
        if signing is not None and tx.signing.timestamp > signing.timestamp:
            signing.timestamp = tx.signing.timestamp
        return data

    def send(self, msg: Message, peer: Peer | None = None) -> None:
        """Send ``msg`` to ``peer``, or to every peer of the link if None. Never blocks.

        Each peer gets its own sequence numbers, so what is sent to one peer alone never
        shows as a gap (false loss) at another. A broadcast is packed once per distinct
        sequence number, which is once while the peers are in step.
        """
        with self._tx_lock:
            targets = self.link.peers() if peer is None else [peer]
            if not targets:
                # Nobody to send to (a udpin link before its first client): packing and
                # signing would be wasted. Sequence numbers are per peer, so none is skipped.
                return
            packed: dict[int, bytes] = {}
            for target in targets:
                seq = self._tx_seq.get(target, 0)
                data = packed.get(seq)
                if data is None:
                    self._tx.seq = seq
                    data = packed[seq] = self._pack_locked(msg)
                self._tx_seq[target] = (seq + 1) & 0xFF
                self.link.send(data, target)
                state = self._peers.get(target) or self._state(target)
                state.stats.frames_out += 1
                state.stats.bytes_out += len(data)

    # -- counters --------------------------------------------------------------------------

    def stats(self) -> dict[Peer, PeerStats]:
        """A snapshot of every peer's counters."""
        return {peer: copy.copy(state.stats) for peer, state in list(self._peers.items())}

    def _prune(self, now: float) -> None:
        """Drop the state of peers the link no longer has and that have long been silent."""
        self._next_prune = now + _PRUNE_EVERY
        live = set(self.link.peers())
        with self._peers_lock:
            for peer, state in list(self._peers.items()):
                last = state.stats.last_rx
                if peer not in live and (last is None or now - last > _FORGET_AFTER):
                    del self._peers[peer]
                    self._tx_seq.pop(peer, None)

    def forget(self, peer: Peer) -> None:
        """Drop a peer's receive state and counters (a udpin peer that went away)."""
        self._peers.pop(peer, None)
        self._tx_seq.pop(peer, None)
