"""The framer alone, fed bytes: every frame pymavlink packed comes out whole and in
order, however the stream is cut; damage around frames is counted, never raised; and
with a signature test, a frame cut in its signature gives the next frame its bytes."""

from __future__ import annotations

import random

import pytest

from protocol.endpoint.framing import Framer
from protocol.messages import MAVLink

from .helpers import frames, packer

KEY = bytes(range(32))


def fed(framer: Framer, data: bytes, rng: random.Random, largest: int) -> list[bytes]:
    out: list[bytes] = []
    i = 0
    while i < len(data):
        step = rng.randint(1, largest)
        out += [bytes(m.get_msgbuf()) for m in framer.feed(data[i : i + step])]
        i += step
    return out


@pytest.mark.parametrize("largest", [1, 13, 4096])
def test_frames_come_out_whole_and_in_order_however_cut(rng: random.Random, largest: int) -> None:
    sent = frames(rng, 500)
    framer = Framer()
    assert fed(framer, b"".join(sent), rng, largest) == sent
    assert framer.pending == 0 and (framer.bad, framer.unknown, framer.junk) == (0, 0, 0)


def test_the_same_messages_as_pymavlinks_own_parser_on_a_clean_stream(rng: random.Random) -> None:
    data = b"".join(frames(rng, 300))
    theirs = MAVLink(None, 0, 0).parse_buffer(data) or []
    ours = Framer().feed(data)
    assert [m.to_dict() for m in ours] == [m.to_dict() for m in theirs]


def test_junk_and_a_corrupt_frame_are_counted_and_skipped(rng: random.Random) -> None:
    a, b, c = frames(rng, 3)
    corrupt = bytearray(b)
    corrupt[-1] ^= 0x5A  # its checksum
    noise = bytes(range(0x10, 0x30))  # no start marker in it
    framer = Framer()
    got = framer.feed(a + noise + bytes(corrupt) + c)
    assert [bytes(m.get_msgbuf()) for m in got] == [a, c]
    # The corrupt frame is one bad region, its bytes no junk.
    assert (framer.junk, framer.bad, framer.unknown) == (len(noise), 1, 0)


def test_an_unfinished_frame_waits_for_the_rest(rng: random.Random) -> None:
    (frame,) = frames(rng, 1)
    framer = Framer()
    assert framer.feed(frame[:7]) == [] and framer.pending == 7
    assert [bytes(m.get_msgbuf()) for m in framer.feed(frame[7:])] == [frame]
    assert framer.pending == 0


def test_a_signature_test_marks_genuine_frames_and_frees_a_cut_ones_successor(
    rng: random.Random,
) -> None:
    mav = packer(key=KEY)
    first, second, third = frames(rng, 3, mav)
    framer = Framer(genuine=lambda frame: bytes(frame) in (first, second, third))
    got = framer.feed(first + second[:-8] + third)
    assert [bytes(m.get_msgbuf()) for m in got] == [first, third]
    assert all(m._signed for m in got)
    assert framer.bad == 1
    # Without the test, the cut frame takes the next one's first bytes, as pymavlink does.
    blind = Framer()
    assert len(blind.feed(first + second[:-8] + third)) == 2
    assert not any(m._signed for m in blind.feed(first))
