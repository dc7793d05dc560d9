"""Frames for the step tests, packed by pymavlink itself."""

from __future__ import annotations

import random

from protocol.messages import Attitude, BalanceState, Heartbeat, MAVLink, Message, ParamValue


def packer(system_id: int = 1, key: bytes | None = None, stamp: int = 1 << 36) -> MAVLink:
    """pymavlink's sender, signing with ``key`` from timestamp ``stamp`` if given."""
    mav = MAVLink(None, system_id, 1)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = stamp
    return mav


def message(rng: random.Random) -> Message:
    r = rng.random
    kind = rng.randrange(4)
    if kind == 0:
        return BalanceState(rng.randrange(1 << 40), *[r() - 0.5 for _ in range(18)], 2, 1)
    if kind == 1:
        return Attitude(rng.randrange(1 << 31), r(), r(), r(), r(), r(), r())
    if kind == 2:
        return ParamValue(b"BAL_K%d" % rng.randrange(10), r(), 9, 40, 3)
    return Heartbeat(10, 8, 0, 2, 4, 3)


def frames(rng: random.Random, count: int, mav: MAVLink | None = None) -> list[bytes]:
    """``count`` frames of ``mav`` (a fresh packer of system 1 if None), numbered on."""
    mav = mav or packer()
    out = []
    for _ in range(count):
        out.append(bytes(message(rng).pack(mav)))
        mav.seq = (mav.seq + 1) & 0xFF
    return out


def decoded(data: list[bytes]) -> list[Message]:
    """The frames as pymavlink decodes them (header, checksum and raw bytes kept)."""
    parser = MAVLink(None, 0, 0)
    return [parser.decode(bytearray(frame)) for frame in data]
