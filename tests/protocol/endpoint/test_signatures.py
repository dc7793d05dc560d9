"""Signing alone: the signature test against pymavlink's signing packer, and what the
gate admits (fresh genuine frames; others only through ``accept_unsigned``)."""

from __future__ import annotations

import random

from protocol.endpoint.framing import Framer
from protocol.endpoint.signatures import SignatureGate, Signing, wall_ticks
from protocol.messages import Heartbeat, Message

from .helpers import frames, packer

KEY = bytes(range(32))
WALL = 1_800_000_000.0
STAMP = wall_ticks(WALL) + 1


def test_pymavlinks_signatures_are_genuine_and_others_not(rng: random.Random) -> None:
    signing = Signing(KEY, WALL)
    good = frames(rng, 20, packer(key=KEY, stamp=STAMP))
    forged = frames(rng, 20, packer(key=bytes(32), stamp=STAMP))
    assert all(signing.genuine(bytearray(f)) for f in good)
    assert not any(signing.genuine(bytearray(f)) for f in forged)
    flipped = bytearray(good[0])
    flipped[-1] ^= 1
    assert not signing.genuine(flipped)


def admitted(gate: SignatureGate, signing: Signing, data: bytes) -> list[Message]:
    return gate.admit(Framer(genuine=signing.genuine).feed(data))


def test_a_replay_is_refused_from_the_same_peer_and_from_another(rng: random.Random) -> None:
    signing = Signing(KEY, WALL)
    one, other = SignatureGate(signing), SignatureGate(signing)
    a, b = frames(rng, 2, packer(key=KEY, stamp=STAMP))
    assert len(admitted(one, signing, a + b)) == 2
    assert admitted(one, signing, a) == [] and admitted(other, signing, b) == []
    assert (one.replays, other.replays, one.rejects) == (1, 1, 1)


def test_frames_stamped_before_the_start_are_refused(rng: random.Random) -> None:
    signing = Signing(KEY, WALL)
    gate = SignatureGate(signing)
    assert (
        admitted(gate, signing, b"".join(frames(rng, 3, packer(key=KEY, stamp=STAMP - 200)))) == []
    )
    assert gate.replays == 3


def test_unsigned_frames_pass_only_what_the_callback_allows(rng: random.Random) -> None:
    signing = Signing(KEY, WALL)
    gate = SignatureGate(signing, accept_unsigned=lambda m: isinstance(m, Heartbeat))
    plain = frames(rng, 40)
    got = admitted(gate, signing, b"".join(plain))
    assert len(got) == beats(plain) and all(isinstance(m, Heartbeat) for m in got)
    assert not any(m._signed for m in got)
    assert gate.unsigned == len(plain) - beats(plain) and gate.bad_signatures == 0
    forged = frames(rng, 40, packer(key=bytes(32), stamp=STAMP))
    assert len(admitted(gate, signing, b"".join(forged))) == beats(forged)
    assert gate.bad_signatures == len(forged) - beats(forged)


def beats(data: list[bytes]) -> int:
    """How many of the frames are HEARTBEATs (message id 0)."""
    return sum(not (f[7] or f[8] or f[9]) for f in data)
