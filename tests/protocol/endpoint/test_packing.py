"""The endpoint's packer against pymavlink's own ``pack``, the second implementation: on
messages of every type of the dialect with random field values (NaN, limits, arrays),
from random systems and sequence numbers, signed or not, both give the same frame and
leave the message the same (header, payload, checksum, raw bytes), or both refuse.
"""

from __future__ import annotations

import copy
import random
from typing import Any

from protocol.endpoint.packing import Packer
from protocol.fuzz import Garbage
from protocol.messages import MAVLink, Message, message_classes

KEY = bytes(range(32))


def _state(msg: Message) -> str:
    state: dict[str, Any] = dict(vars(msg))
    state["_header"] = vars(state["_header"])
    return repr(sorted(state.items()))


def _outcome(pack: Any, msg: Message, mav: MAVLink) -> str:
    try:
        frame = bytes(pack(msg, mav))
    except Exception:  # a value its field cannot hold: pymavlink raises several types
        return "refused"
    return f"{frame.hex()} {_state(msg)}"


def _mav(rng: random.Random, signed: bool) -> MAVLink:
    mav = MAVLink(None, rng.randrange(256), rng.randrange(256))
    mav.seq = rng.randrange(256)
    if signed:
        mav.signing.secret_key = KEY
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = rng.randrange(1 << 40)
    return mav


def test_every_message_type_packs_as_pymavlink_does() -> None:
    rng = random.Random(16)
    garbage = Garbage(random.Random(17))
    ours = Packer()
    seen: set[str] = set()
    for _ in range(5000):
        msg = garbage.message()
        signed = rng.random() < 0.2
        mavs = [_mav(random.Random(s), signed) for s in [rng.randrange(1 << 30)] * 2]
        theirs = copy.deepcopy(msg)
        expected = _outcome(lambda x, mav: x.pack(mav), theirs, mavs[0])
        assert _outcome(ours, msg, mavs[1]) == expected
        assert mavs[0].signing.timestamp == mavs[1].signing.timestamp
        if expected != "refused":
            seen.add(msg.msgname)
    assert len(seen) == len(message_classes())  # every type of the dialect, packed
