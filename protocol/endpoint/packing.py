"""Packing: a message to its MAVLink 2 frame, the bytes pymavlink's ``pack`` makes.

pymavlink's generated ``pack`` builds a header object, strips the payload's trailing
zeros, checksums and joins, through several calls a frame; for a type with an array
(LOG_DATA's 90 bytes) it indexes every element by name. Here what depends only on the
message type (the fields in wire order, the arrays' lengths, the CRC extra byte) is
worked out once, so a frame costs about half. The result is the same frame, and the
message is left as pymavlink's ``pack`` leaves it (its header, payload, checksum and
raw bytes; a test compares the two on every message type of the dialect), signed as
pymavlink signs (its link id and timestamp, then the timestamp advanced). MAVLink 1 and
types with string fields go to pymavlink's own ``pack``.
"""

from __future__ import annotations

import hashlib
import struct
from collections.abc import Callable
from typing import Any, Final

from protocol.messages import MAVLink, Message, dialect

_mcrf4xx: Final = dialect.mcrf4xx
_Header: Final = dialect.MAVLink_header
_header: Final = struct.Struct("<BBBBBBBHB").pack
_crc: Final = struct.Struct("<H").pack
_stamp: Final = struct.Struct("<BQ").pack

#: What packing one message type takes: its payload's values in wire order (from the
#: message), the payload packer, and the CRC extra byte.
_Plan = tuple[Callable[[Message], list[Any]], Callable[..., bytes], bytes]


def _values(cls: Any) -> Callable[[Message], list[Any]]:
    names = list(cls.ordered_fieldnames)
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    fields = [(name, lengths[name]) for name in names]
    if not any(n for _, n in fields):

        def plain(msg: Message) -> list[Any]:
            state = msg.__dict__
            return [state[name] for name in names]

        return plain

    def with_arrays(msg: Message) -> list[Any]:
        state = msg.__dict__
        out: list[Any] = []
        for name, n in fields:
            if n:
                value = state[name]
                out.extend([value[i] for i in range(n)])  # as pymavlink indexes: short fails
            else:
                out.append(state[name])
        return out

    return with_arrays


def _plan(cls: Any) -> _Plan | None:
    if "char" in cls.fieldtypes:
        return None  # strings: pymavlink's pack (it encodes str)
    return (_values(cls), cls.unpacker.pack, bytes((cls.crc_extra,)))


class Packer:
    """Packs messages as pymavlink's ``pack`` does with ``mav`` (its sequence number,
    system and component, its signing), MAVLink 2 here and strings through pymavlink.
    Not for threads to share."""

    def __init__(self) -> None:
        self._plans: dict[int, _Plan | None] = {}

    def __call__(self, msg: Message, mav: MAVLink) -> bytes:
        if _mcrf4xx is None:
            return bytes(msg.pack(mav))
        msg_id = msg._header.msgId  # not msg.id: a field may be named id (LOG_DATA.id)
        try:
            plan = self._plans[msg_id]
        except KeyError:
            plan = self._plans[msg_id] = _plan(type(msg))
        if plan is None:
            return bytes(msg.pack(mav))
        values, pack, extra = plan
        payload = pack(*values(msg))
        # MAVLink 2 drops the payload's trailing zeros (one byte stays).
        payload = payload.rstrip(b"\0") or payload[:1]
        plen = len(payload)
        signing = mav.signing
        flags = 1 if signing.sign_outgoing else 0  # MAVLINK_IFLAG_SIGNED
        head = _header(253, plen, flags, 0, mav.seq, mav.srcSystem, mav.srcComponent,
                       msg_id & 0xFFFF, msg_id >> 16)  # fmt: skip
        crc = _mcrf4xx(extra, _mcrf4xx(payload, _mcrf4xx(head[1:])))
        frame = head + payload + _crc(crc)
        if flags:
            # The link id and 48-bit timestamp, then SHA-256 of the key and all before.
            frame += _stamp(signing.link_id, signing.timestamp)[:7]
            h = hashlib.sha256()
            h.update(signing.secret_key)
            h.update(frame)
            frame += h.digest()[:6]
            signing.timestamp += 1
        msg._payload = payload
        msg._header = _Header(msg_id, flags, 0, plen, mav.seq, mav.srcSystem, mav.srcComponent)
        msg._msgbuf = bytearray(frame)
        msg._crc = crc
        return frame
