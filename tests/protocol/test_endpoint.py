"""The endpoint's receive path against corrupt input, and its per-peer counters.

The sans-I/O core is fed bytes on a virtual clock. Checked against the frames that went
in: every good frame must come out, in order and bit for bit, whatever is around it and
however the bytes are chunked; every corrupt one must be counted; nothing may raise.
"""

from __future__ import annotations

import random
from collections import Counter
from collections.abc import Iterator

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol.endpoint import Endpoint, EndpointCore
from protocol.links import Peer, open_link
from protocol.messages import Attitude, BalanceState, Heartbeat, MAVLink, Message, ParamValue
from protocol.netem import Impairer, Impairments

PEER = Peer("serial", "/dev/test")


class Source:
    """Packs realistic frames with consecutive sequence numbers, as a robot sends them."""

    def __init__(self, rng: random.Random, system_id: int = 1):
        self.rng = rng
        self.mav = MAVLink(None, system_id, 1)

    def message(self) -> Message:
        r = self.rng.random
        kind = self.rng.randrange(4)
        if kind == 0:
            return BalanceState(self.rng.randrange(1 << 40), *[r() - 0.5 for _ in range(18)], 2, 1)
        if kind == 1:
            return Attitude(self.rng.randrange(1 << 31), r(), r(), r(), r(), r(), r())
        if kind == 2:
            return ParamValue(b"BAL_K%d" % self.rng.randrange(10), r(), 9, 40, 3)
        return Heartbeat(10, 8, 0, 2, 4, 3)

    def frame(self) -> bytes:
        data: bytes = self.message().pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        return data


def unknown_id_frame(seq: int) -> bytes:
    """A well-formed MAVLink 2 frame with message id 0x123456, outside the dialect."""
    payload = bytes(range(1, 21))
    header = bytes([0xFD, len(payload), 0, 0, seq, 1, 1, 0x56, 0x34, 0x12])
    return header + payload + b"\x42\x42"


def chunked(data: bytes, rng: random.Random, largest: int) -> Iterator[bytes]:
    i = 0
    while i < len(data):
        step = rng.randint(1, largest)
        yield data[i : i + step]
        i += step


def decode_all(
    endpoint: EndpointCore, data: bytes, rng: random.Random, largest: int
) -> list[bytes]:
    out: list[bytes] = []
    for piece in chunked(data, rng, largest):
        out.extend(bytes(m.get_msgbuf()) for m in endpoint.receive(PEER, piece, 0.0))
    return out


@pytest.mark.parametrize("largest", [1, 7, 300, 100_000])
def test_every_good_frame_survives_corruption_around_it(rng: random.Random, largest: int) -> None:
    source = Source(rng)
    stream = bytearray()
    good: list[bytes] = []
    counts = {"crc": 0, "unknown": 0, "truncated": 0, "flipped": 0, "junk": 0}
    for _ in range(400):
        frame = source.frame()
        good.append(frame)
        stream += frame
        kind = rng.choice([*counts, "none", "none"])
        bad = bytearray(source.frame())
        if kind == "crc":
            bad[-1] ^= 0x5A
        elif kind == "unknown":
            bad = bytearray(unknown_id_frame(rng.randrange(256)))
        elif kind == "truncated":
            bad = bad[: rng.randint(1, len(bad) - 1)]
        elif kind == "flipped":
            at = rng.randrange(1, len(bad))  # any byte but the start marker
            bad[at] ^= 1 << rng.randrange(8)
        elif kind == "junk":
            # Line noise without start markers: every byte of it is junk.
            noise = [b for b in range(256) if b not in (0xFD, 0xFE)]
            bad = bytearray(rng.choice(noise) for _ in range(rng.randint(1, 40)))
        else:
            continue
        counts[kind] += 1
        stream += bad
    last = source.frame()  # a good frame last, so that nothing waits for more data
    good.append(last)
    stream += last

    endpoint = EndpointCore(255, 190)
    decoded = decode_all(endpoint, bytes(stream), rng, largest)
    assert decoded == good
    stats = endpoint.stats()[PEER]
    # A bit flip lands in the checksummed bytes (bad CRC) or in the message id (unknown).
    assert stats.bad_crc + stats.unknown_ids == (
        counts["crc"] + counts["unknown"] + counts["truncated"] + counts["flipped"]
    )
    assert stats.unknown_ids >= counts["unknown"]
    assert stats.junk_bytes > 0 or counts["junk"] == 0


@given(data=st.binary(max_size=2000), cut=st.integers(min_value=1, max_value=64))
@settings(max_examples=200, deadline=None)
def test_random_bytes_never_raise_and_never_hide_a_good_frame(data: bytes, cut: int) -> None:
    rng = random.Random(cut)
    source = Source(rng)
    frames = [source.frame() for _ in range(3)]
    stream = data[: len(data) // 2] + frames[0] + data[len(data) // 2 :] + frames[1] + frames[2]
    endpoint = EndpointCore(255, 190)
    decoded = decode_all(endpoint, stream, rng, cut)
    for frame in frames:
        assert frame in decoded
    stats = endpoint.stats()[PEER]
    assert stats.bytes_in == len(stream)
    if data and stats.frames_ok == 3:
        assert stats.junk_bytes + stats.bad_crc + stats.unknown_ids > 0


def test_pymavlink_parse_buffer_loses_frames_after_a_truncated_one() -> None:
    """Why the endpoint frames the stream itself (pymavlink 2.4.50 behaviour)."""
    source = Source(random.Random(5))
    a, b, c, d = (source.frame() for _ in range(4))
    stream = a + b[:10] + c + d
    bare = MAVLink(None, 255, 190)
    bare.robust_parsing = True
    kept = [m for m in bare.parse_buffer(stream) or [] if m.get_type() != "BAD_DATA"]
    assert len(kept) < 3
    endpoint = EndpointCore(255, 190)
    assert [bytes(m.get_msgbuf()) for m in endpoint.receive(PEER, stream, 0.0)] == [a, c, d]
    assert endpoint.stats()[PEER].bad_crc == 1


def test_sequence_gaps_count_lost_frames(rng: random.Random) -> None:
    robot_a, robot_b = Source(rng, system_id=1), Source(rng, system_id=2)
    stream = bytearray()
    kept = lost = 0
    for k in range(1000):
        for source in (robot_a, robot_b):
            frame = source.frame()
            if k % 10 == 3:  # 10 % of each sender's frames go missing
                lost += 1
                continue
            stream += frame
            kept += 1
    endpoint = EndpointCore(255, 190)
    assert len(endpoint.receive(PEER, bytes(stream), 0.0)) == kept
    stats = endpoint.stats()[PEER]
    assert stats.seq_lost == lost  # counted per (system, component), across wraps of 256
    assert stats.loss_percent == pytest.approx(100.0 * lost / (kept + lost))


@pytest.mark.parametrize("loss", [0.2, 0.4])
def test_loss_is_counted_right_through_jitter_and_duplicates(
    rng: random.Random, loss: float
) -> None:
    """A 280 frames/s stream through netem's decisions (loss, 50 ms jitter that reorders,
    5 % duplicates), fed in the order of arrival on a virtual clock: the count of lost
    frames is exactly the frames that never came, and no duplicate gets through."""
    source = Source(rng)
    impairer = Impairer(Impairments(loss=loss, jitter_s=0.05, duplicate=0.05), rng)
    arrivals: list[tuple[float, int, bytes]] = []
    frames = [source.frame() for _ in range(5000)]
    for k, frame in enumerate(frames):
        arrivals += [(at, k, data) for at, data in impairer.admit(frame, k / 280.0)]
    arrivals.sort()
    now = [0.0]
    endpoint = EndpointCore(255, 190)
    got: list[bytes] = []
    for at, _, data in arrivals:
        now[0] = at
        got += [bytes(m.get_msgbuf()) for m in endpoint.receive(PEER, data, now[0])]
    first = arrivals[0][1]
    delivered = {k for _, k, _ in arrivals}
    assert Counter(got) == Counter(frames[k] for k in delivered)  # each frame once
    stats = endpoint.stats()[PEER]
    newest = max(delivered)
    assert stats.seq_lost == (newest - first + 1) - len({k for k in delivered if k >= first})
    assert stats.duplicates == len(arrivals) - len(delivered)
    assert stats.late > 100  # the jitter did reorder
    assert abs(stats.loss_percent - 100 * loss) < 3


def test_a_stream_that_restarts_from_zero_loses_nothing(rng: random.Random) -> None:
    now = [0.0]
    endpoint = EndpointCore(255, 190)
    first, restarted = Source(rng), Source(rng)
    for _ in range(70):
        first.frame()
    before = [first.frame() for _ in range(30)]
    after = [restarted.frame() for _ in range(300)]
    got = endpoint.receive(PEER, b"".join(before), now[0])
    now[0] = 2.0  # a restart takes a while
    got += endpoint.receive(PEER, b"".join(after), now[0])
    assert [bytes(m.get_msgbuf()) for m in got] == before + after
    assert endpoint.stats()[PEER].duplicates == 0


def test_a_sender_that_never_counts_is_heard_every_second() -> None:
    """A sender that leaves its sequence number at 0 sends the same HEARTBEAT bytes each
    second: they are not taken for duplicates."""
    now = [0.0]
    endpoint = EndpointCore(255, 190)
    frame = Heartbeat(6, 8, 0, 0, 4, 3).pack(MAVLink(None, 7, 1))
    for k in range(5):
        now[0] = float(k)
        assert len(endpoint.receive(PEER, frame, now[0])) == 1
    now[0] = 4.1  # ... but the same frame again at once is a duplicate
    assert endpoint.receive(PEER, frame, now[0]) == []
    assert endpoint.stats()[PEER].duplicates == 1


def test_mavlink1_frames_are_decoded() -> None:
    mav = MAVLink(None, 1, 1)
    frame = Heartbeat(10, 8, 0, 2, 4, 3).pack(mav, force_mavlink1=True)
    mav.seq += 1
    second = Heartbeat(10, 8, 0, 2, 4, 3).pack(mav, force_mavlink1=True)
    assert frame[0] == second[0] == 0xFE
    endpoint = EndpointCore(255, 190)
    got = endpoint.receive(PEER, frame + b"\x00\x01" + second, 0.0)
    assert [type(m) for m in got] == [Heartbeat, Heartbeat]
    assert endpoint.stats()[PEER].junk_bytes == 2


def test_outgoing_counters_and_packing_once() -> None:
    endpoint = EndpointCore(1, 1)
    first = endpoint.pack(Heartbeat(10, 8, 0, 2, 4, 3))
    second = endpoint.pack(Heartbeat(10, 8, 0, 2, 4, 3))
    assert (first[4], second[4]) == (0, 1)  # one sequence for everything this endpoint sends
    assert (first[5], first[6]) == (1, 1)


def test_sending_to_nobody_packs_nothing() -> None:
    # A udpin link before its first client has no peer: a send must cost nothing and leave
    # no trace, so the next frame is what a fresh endpoint would pack (same sequence, same
    # signing timestamp on a fixed wall clock).
    key = bytes(range(32))

    def wall() -> float:
        return 1_800_000_000.0

    with open_link("udpin:127.0.0.1:0") as lonely:
        assert lonely.peers() == []
        busy = Endpoint(lonely, 1, 1, key, wall_clock=wall)
        for _ in range(100):
            busy.send(Heartbeat(10, 8, 0, 2, 4, 3))
        fresh = Endpoint(lonely, 1, 1, key, wall_clock=wall)
        beat = Heartbeat(10, 8, 0, 2, 4, 3)
        assert busy.pack(beat) == fresh.pack(beat)
        assert busy.stats() == {}


def test_each_peer_gets_its_own_sequence_and_a_broadcast_is_packed_once_per_number() -> None:
    core = EndpointCore(1, 1)
    a, b = Peer("udp", "127.0.0.1:1"), Peer("udp", "127.0.0.1:2")
    beat = Heartbeat(10, 8, 0, 2, 4, 3)
    (to_a, first), (to_b, same) = core.send(beat, [a, b])
    assert (to_a, to_b) == (a, b) and first is same and first[4] == 0  # packed once
    core.send(beat, [a])  # to one peer alone: no gap at the other
    sent = dict(core.send(beat, [a, b]))
    assert (sent[a][4], sent[b][4]) == (2, 1)
    assert core.send(beat, []) == []  # nobody: nothing packed, no number skipped
    stats = core.stats()
    assert (stats[a].frames_out, stats[b].frames_out) == (3, 2)
    assert stats[a].bytes_out == 3 * len(first)
