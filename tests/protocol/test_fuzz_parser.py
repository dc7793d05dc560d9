"""The dialect's parser (the endpoint's receive path) under Hypothesis, and the garbage
generator's promises.

Hypothesis draws a message of any type with any field values, a way to damage its frame
(bit flips, a cut, bytes overwritten, other length or id), junk around it, signed or
not; a good frame follows. The parser must not raise, must give back the good frame
bit for bit, must count every byte, and must count the damage when the damaged frame is
not given back whole. Checked against the frames that went in.
"""

from __future__ import annotations

import random
import time

from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import messages as m
from protocol.endpoint import EndpointCore
from protocol.fuzz import CLOSING_SYSTEM, Garbage
from protocol.links import Peer

PEER = Peer("udp", "127.0.0.1:2")
KEY = bytes(range(32))


def good_frame(seq: int, key: bytes | None) -> bytes:
    """An ATTITUDE from system 1, number ``seq``, signed with ``key`` if given (by
    pymavlink's own packer, stamped with the wall clock)."""
    sender = m.MAVLink(None, 1, 1)
    sender.seq = seq
    if key is not None:
        sender.signing.secret_key = key
        sender.signing.sign_outgoing = True
        sender.signing.timestamp = int((time.time() - 1420070400) * 100_000)
    data: bytes = m.Attitude(1000 + seq, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6).pack(sender)
    return data


def receiver(key: bytes | None = None) -> EndpointCore:
    return EndpointCore(1, 1, key, wall=time.time())


@settings(max_examples=300, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    signed=st.booleans(),
    flips=st.lists(st.integers(0, 2**16), max_size=8),
    cut=st.one_of(st.none(), st.integers(1, 300)),
    overwrite=st.lists(st.tuples(st.integers(0, 300), st.integers(0, 255)), max_size=4),
    before=st.binary(max_size=64),
    after=st.binary(max_size=64),
)
def test_a_damaged_frame_of_any_message_never_raises_nor_hides_the_next(
    seed: int,
    signed: bool,
    flips: list[int],
    cut: int | None,
    overwrite: list[tuple[int, int]],
    before: bytes,
    after: bytes,
) -> None:
    garbage = Garbage(random.Random(seed), key=KEY if signed else None)
    frame = garbage.frame()
    damaged = bytearray(frame)
    for bit in flips:
        damaged[(bit >> 3) % len(damaged)] ^= 1 << (bit & 7)
    for at, value in overwrite:
        damaged[at % len(damaged)] = value
    if cut is not None:
        damaged = damaged[: max(1, cut % len(damaged))]
    endpoint = EndpointCore(250, 190, KEY if signed else None, wall=time.time())
    good = good_frame(seed % 256, KEY if signed else None)  # stamped after its start
    stream = before + bytes(damaged) + after + good
    out = [bytes(msg.get_msgbuf()) for msg in endpoint.receive(PEER, stream, 0.0)]
    assert out[-1:] == [good] or good in out  # the good frame always comes out whole
    stats = endpoint.stats()[PEER]
    assert stats.bytes_in == len(stream)
    if bytes(damaged) != frame and bytes(damaged) not in out:
        damage = stats.junk_bytes + stats.bad_crc + stats.unknown_ids + stats.signing_rejects
        assert damage > 0


def test_garbage_is_seeded() -> None:
    a, b = Garbage(random.Random(3), key=KEY), Garbage(random.Random(3), key=KEY)
    assert [a.datagram() for _ in range(200)] == [b.datagram() for _ in range(200)]
    assert a.stream(5000) == b.stream(5000)


def test_garbage_for_a_signing_receiver_is_never_valid() -> None:
    robot = receiver(bytes(range(1, 33)))
    garbage = Garbage(random.Random(5), key=KEY)  # another key than the receiver's
    data = b"".join(garbage.datagram() for _ in range(3000))
    assert robot.receive(PEER, data, 0.0) == []
    stats = robot.stats()[PEER]
    assert stats.unsigned_rejects > 0 and stats.bad_signatures > 0


def test_refused_messages_never_reach_a_receiver_that_does_not_sign() -> None:
    def parse(data: bytes) -> list[m.Message] | None:
        fresh = receiver()
        msgs = fresh.receive(PEER, data, 0.0)
        return None if fresh.pending(PEER) else msgs

    def refuse(msg: m.Message) -> bool:
        return isinstance(msg, m.CommandLong | m.ManualControl | m.ParamSet)

    garbage = Garbage(random.Random(7))
    robot = receiver()  # one parser for all of them, as the robot has
    kinds: set[str] = set()
    for k in range(3000):
        data = garbage.datagram(refuse, parse)
        got = robot.receive(PEER, data, float(k))
        assert not any(refuse(msg) for msg in got)
        assert got and got[-1].get_srcSystem() == CLOSING_SYSTEM  # the closing frame
        kinds |= {msg.get_type() for msg in got}
    assert len(kinds) > 50  # valid frames of many other types did get through
