"""The endpoint's decoder against pymavlink's own ``decode``, the second implementation:
on frames of every message type of the dialect, with random field values (NaN, limits,
strings with and without NUL), signed or not, MAVLink 1 or 2, whole or damaged, both
must give the same message (class, fields, header, checksum, raw bytes) or both refuse.
"""

from __future__ import annotations

import random
from typing import Any

from hypothesis import given, settings
from hypothesis import strategies as st

from protocol.endpoint.decoding import Decoder
from protocol.fuzz import Garbage
from protocol.messages import MAVLink, Message, message_classes

KEY = bytes(range(32))


def described(msg: Message) -> str:
    """Everything a message holds, as text (NaN equals NaN here)."""
    state: dict[str, Any] = dict(vars(msg))
    state["_header"] = vars(state["_header"])
    return repr(sorted(state.items()))


def outcome(decode: Any, frame: bytes) -> str:
    try:
        msg = decode(bytearray(frame))
    except Exception:  # pymavlink raises several types on bad input
        return "refused"
    return f"{type(msg).__name__} {described(msg)}"


def test_every_message_type_decodes_as_pymavlink_does() -> None:
    garbage = Garbage(random.Random(11), key=KEY)
    ours, theirs = Decoder(), MAVLink(None, 0, 0).decode
    seen: set[str] = set()
    for _ in range(5000):
        frame = garbage.frame()
        expected = outcome(theirs, frame)
        assert outcome(ours, frame) == expected
        seen.add(expected.split(" ", 1)[0])
    assert len(seen) == len(message_classes())  # every type of the dialect, decoded


@given(seed=st.integers(0, 2**32 - 1), bits=st.lists(st.integers(0, 2**16), max_size=3))
@settings(max_examples=200, deadline=None)
def test_a_damaged_frame_is_refused_or_decoded_as_pymavlink_does(
    seed: int, bits: list[int]
) -> None:
    frame = bytearray(Garbage(random.Random(seed), key=KEY).frame())
    for bit in bits:
        frame[(bit >> 3) % len(frame)] ^= 1 << (bit & 7)
    assert outcome(Decoder(), bytes(frame)) == outcome(MAVLink(None, 0, 0).decode, bytes(frame))
