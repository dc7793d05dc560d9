"""The endpoint without I/O: bytes in, messages out; messages in, bytes to send out.

:class:`EndpointCore` is fed what a peer sent, with the time, and returns the decoded
messages; it packs what is to be sent and returns the frames, one per peer. It owns no
socket, thread or clock, so tests drive it with bytes and a virtual time, and the
link-bound :class:`~protocol.endpoint.Endpoint` is a thin shell over it.

Each peer's receive path is a pipeline of steps, each its own class and tested alone:
:class:`~protocol.endpoint.framing.Framer` (frames, resync, decoding, the signature's
test), :class:`~protocol.endpoint.signatures.SignatureGate` (with a key: what signing
admits), :class:`~protocol.endpoint.duplicates.Duplicates` (copies dropped) and
:class:`~protocol.endpoint.sequence.SequenceCounter` (loss counted). One shared
sending object packs every outgoing message once
(:class:`~protocol.endpoint.packing.Packer`), so a broadcast costs one pack whatever
the number of peers.
"""

from __future__ import annotations

from collections.abc import Collection, Iterable
from typing import Final

from protocol.endpoint.duplicates import Duplicates
from protocol.endpoint.framing import Decode, Framer, default_decoder
from protocol.endpoint.packing import Packer
from protocol.endpoint.sequence import SequenceCounter
from protocol.endpoint.signatures import AcceptUnsigned, SignatureGate, Signing
from protocol.endpoint.stats import PeerStats
from protocol.links import Peer
from protocol.messages import MAVLink, Message

#: Peers gone from the link and silent this long (s) lose their state and counters.
FORGET_AFTER: Final = 60.0


class _Receiver:
    """One peer's receive pipeline and its own counts."""

    __slots__ = ("bytes_in", "duplicates", "framer", "frames_ok", "gate", "last_rx", "sequence")

    def __init__(self, decode: Decode, signing: Signing | None, accept: AcceptUnsigned | None):
        self.framer = Framer(signing.genuine if signing is not None else None, decode)
        self.gate = SignatureGate(signing, accept) if signing is not None else None
        self.duplicates = Duplicates()
        self.sequence = SequenceCounter()
        self.frames_ok = 0
        self.bytes_in = 0
        self.last_rx: float | None = None


class _Sender:
    """What was sent to one peer: its own sequence numbers, and counts."""

    __slots__ = ("bytes_out", "frames_out", "seq")

    def __init__(self) -> None:
        self.seq = 0
        self.frames_out = 0
        self.bytes_out = 0


class EndpointCore:
    """MAVLink 2 as ``system_id``/``component_id``, signed if ``key`` is given, sans I/O.

    ``accept_unsigned(msg)`` decides which frames that are not signed with the key pass
    anyway (None: none). ``wall`` is the Unix time the core starts at (for signing).
    Times given later: ``now`` in clock seconds (for ``last_rx`` and the duplicate
    window), ``wall`` in Unix seconds (the signing time; None: no news of it).

    Receiving (:meth:`receive`) and sending (:meth:`pack`, :meth:`send`) keep apart
    state, so one thread may receive while another sends; each side is for one thread
    at a time, and :meth:`prune` and :meth:`forget` must not run beside a send (the
    shell holds its send lock for them).
    """

    def __init__(
        self,
        system_id: int,
        component_id: int,
        key: bytes | None = None,
        *,
        link_id: int = 0,
        accept_unsigned: AcceptUnsigned | None = None,
        wall: float = 0.0,
    ):
        self.system_id = system_id
        self.component_id = component_id
        self._accept_unsigned = accept_unsigned
        self._signing = Signing(key, wall) if key is not None else None
        self._decode = default_decoder()
        self._rx: dict[Peer, _Receiver] = {}
        self._txs: dict[Peer, _Sender] = {}
        self._tx = MAVLink(None, system_id, component_id)
        self._packer = Packer()
        if self._signing is not None:
            self._tx.signing.secret_key = key
            self._tx.signing.sign_outgoing = True
            self._tx.signing.link_id = link_id
            self._tx.signing.timestamp = self._signing.timestamp

    @property
    def signed(self) -> bool:
        return self._signing is not None

    # -- receiving -------------------------------------------------------------------------

    def receive(
        self, peer: Peer, data: bytes, now: float, wall: float | None = None
    ) -> list[Message]:
        """The messages of the frames that ``data``, received from ``peer``, completes."""
        rx = self._rx.get(peer)
        if rx is None:
            rx = self._rx[peer] = _Receiver(self._decode, self._signing, self._accept_unsigned)
        if wall is not None and self._signing is not None:
            self._signing.advance(wall)
        rx.bytes_in += len(data)
        rx.last_rx = now
        msgs = rx.framer.feed(data)
        if not msgs:
            return msgs
        if rx.gate is not None:
            msgs = rx.gate.admit(msgs)
        msgs = rx.duplicates.drop(msgs, now)
        rx.sequence.count(msgs)
        rx.frames_ok += len(msgs)
        return msgs

    def pending(self, peer: Peer) -> int:
        """Bytes from ``peer`` held back for a frame not complete yet."""
        rx = self._rx.get(peer)
        return 0 if rx is None else rx.framer.pending

    # -- sending ---------------------------------------------------------------------------

    def pack(self, msg: Message, wall: float | None = None) -> bytes:
        """Pack (and sign) ``msg`` as the next frame of this endpoint."""
        tx = self._tx
        signing = self._signing
        if signing is not None:
            if wall is not None:
                signing.advance(wall)
            if signing.timestamp > tx.signing.timestamp:
                tx.signing.timestamp = signing.timestamp
        data = self._packer(msg, tx)
        tx.seq = (tx.seq + 1) & 0xFF
        if signing is not None and tx.signing.timestamp > signing.timestamp:
            signing.timestamp = tx.signing.timestamp
        return data

    def send(
        self, msg: Message, peers: Iterable[Peer], wall: float | None = None
    ) -> list[tuple[Peer, bytes]]:
        """The frames that send ``msg`` to each of ``peers``.

        Each peer gets its own sequence numbers, so what is sent to one peer alone never
        shows as a gap (false loss) at another. A broadcast is packed once per distinct
        sequence number, which is once while the peers are in step. No peer: nothing is
        packed or signed, and no sequence number is skipped.
        """
        out: list[tuple[Peer, bytes]] = []
        packed: dict[int, bytes] = {}
        for peer in peers:
            sender = self._txs.get(peer)
            if sender is None:
                sender = self._txs[peer] = _Sender()
            data = packed.get(sender.seq)
            if data is None:
                self._tx.seq = sender.seq
                data = packed[sender.seq] = self.pack(msg, wall)
            sender.seq = (sender.seq + 1) & 0xFF
            sender.frames_out += 1
            sender.bytes_out += len(data)
            out.append((peer, data))
        return out

    # -- counters and peers ----------------------------------------------------------------

    def stats(self) -> dict[Peer, PeerStats]:
        """A snapshot of every peer's counters."""
        out: dict[Peer, PeerStats] = {}
        for peer, rx in list(self._rx.items()):
            framer, gate = rx.framer, rx.gate
            stats = out[peer] = PeerStats(
                frames_ok=rx.frames_ok,
                bytes_in=rx.bytes_in,
                bad_crc=framer.bad,
                junk_bytes=framer.junk,
                unknown_ids=framer.unknown,
                seq_lost=rx.sequence.lost,
                late=rx.sequence.late,
                duplicates=rx.duplicates.count,
                last_rx=rx.last_rx,
            )
            if gate is not None:
                stats.signing_rejects = gate.rejects
                stats.unsigned_rejects = gate.unsigned
                stats.bad_signatures = gate.bad_signatures
                stats.replays = gate.replays
        for peer, sender in list(self._txs.items()):
            stats = out.get(peer) or out.setdefault(peer, PeerStats())
            stats.frames_out = sender.frames_out
            stats.bytes_out = sender.bytes_out
        return out

    def prune(self, now: float, live: Collection[Peer]) -> None:
        """Drop the state of peers not in ``live`` that have been silent ``FORGET_AFTER`` s."""
        for peer in [p for p in {*self._rx, *self._txs} if p not in live]:
            rx = self._rx.get(peer)
            last = rx.last_rx if rx is not None else None
            if last is None or now - last > FORGET_AFTER:
                self.forget(peer)

    def forget(self, peer: Peer) -> None:
        """Drop a peer's receive state and counters (a udpin peer that went away)."""
        self._rx.pop(peer, None)
        self._txs.pop(peer, None)
