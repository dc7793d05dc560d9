"""Loss counting alone, on frames pymavlink packed and decoded: gaps are lost frames,
across wraps of 256, per stream; a late frame fills its gap; a restart loses nothing."""

from __future__ import annotations

import random

from protocol.endpoint.sequence import SequenceCounter

from .helpers import decoded, frames, packer


def test_gaps_are_counted_per_stream_across_wraps(rng: random.Random) -> None:
    a = decoded(frames(rng, 1000, packer(1)))
    b = decoded(frames(rng, 1000, packer(2)))
    counter = SequenceCounter()
    kept = [m for k in range(1000) for m in (a[k], b[k]) if k % 10 != 3]
    counter.count(kept)
    assert (counter.lost, counter.late) == (2 * 100, 0)


def test_a_late_frame_fills_its_gap(rng: random.Random) -> None:
    sent = decoded(frames(rng, 20))
    counter = SequenceCounter()
    counter.count(sent[:5] + sent[6:10])
    assert counter.lost == 1
    counter.count([sent[5], *sent[10:]])
    assert (counter.lost, counter.late) == (0, 1)


def test_a_stream_that_restarts_from_zero_loses_nothing(rng: random.Random) -> None:
    first = packer()
    first.seq = 70
    counter = SequenceCounter()
    counter.count(decoded(frames(rng, 30, first)) + decoded(frames(rng, 300)))
    assert (counter.lost, counter.late) == (0, 0)
