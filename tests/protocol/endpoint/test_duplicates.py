"""De-duplication alone, on frames pymavlink packed and decoded: a copy within the window
is dropped, a frame after it is not, and a frame that comes late still passes."""

from __future__ import annotations

import random

from protocol.endpoint.duplicates import DUPLICATE_WINDOW, Duplicates
from protocol.messages import Attitude

from .helpers import decoded, frames, packer


def test_a_copy_within_the_window_is_dropped_and_counted(rng: random.Random) -> None:
    sent = decoded(frames(rng, 10))
    dups = Duplicates()
    assert dups.drop(sent, 0.0) == sent
    assert dups.drop(sent[3:5], 0.1) == [] and dups.count == 2
    mav = packer()
    mav.seq = 3  # a number seen, with other content: another frame
    other = decoded([bytes(Attitude(123, 0.5, 0, 0, 0, 0, 0).pack(mav))])
    assert other[0]._crc != sent[3]._crc
    assert dups.drop(other, 0.2) == other


def test_the_same_frame_after_the_window_passes(rng: random.Random) -> None:
    (beat,) = decoded(frames(rng, 1))
    dups = Duplicates()
    for k in range(4):
        assert dups.drop([beat], k * (DUPLICATE_WINDOW + 0.01)) == [beat]
    assert dups.count == 0


def test_a_late_frame_is_no_duplicate(rng: random.Random) -> None:
    sent = decoded(frames(rng, 300))  # past a wrap of the numbers
    dups = Duplicates()
    order = sent[:200] + sent[201:250] + [sent[200]] + sent[250:]
    assert dups.drop(order, 0.0) == order and dups.count == 0
