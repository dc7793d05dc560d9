"""Decoding: a MAVLink 2 frame to its message, the message pymavlink's ``decode`` makes.

pymavlink's ``MAVLink.decode`` works out, for every frame, what depends only on the
message type: the field order, whether it holds arrays, which fields are strings. Here
that is worked out once per type, which roughly halves the time a frame takes (for a
type with arrays, LOG_DATA's 90 bytes say, a third). The result is the same object (same
class, fields, header, checksum and raw bytes; a test compares the two on every message
type of the dialect). Frames of MAVLink 1 and of unknown ids go to pymavlink's own
``decode``.
"""

from __future__ import annotations

import operator
from collections.abc import Callable
from typing import Any, Final

from protocol.messages import MAVLink, Message, dialect

_mcrf4xx: Final = dialect.mcrf4xx
_Header: Final = dialect.MAVLink_header
_MAVError: Final = dialect.MAVError

#: What decoding one message type takes: its class, CRC extra byte, payload unpacker and
#: size, the reordering of the unpacked fields (None: none) and the string fields.
_Plan = tuple[
    type[Message], bytes, Callable[[bytearray], tuple[Any, ...]], int, Any, tuple[int, ...]
]


def _arrays(cls: Any) -> Callable[[tuple[Any, ...]], tuple[Any, ...]]:
    """The fields in declaration order from the unpacked values of a type with arrays:
    each array a list, as pymavlink's ``decode`` gives it."""
    lengths = list(cls.lengths)
    starts = [sum(lengths[:k]) for k in range(len(lengths))]
    picks = [(starts[k], lengths[k]) for k in cls.orders]

    def fields(t: tuple[Any, ...]) -> tuple[Any, ...]:
        return tuple(t[a] if n == 1 else list(t[a : a + n]) for a, n in picks)

    return fields


def _plan(cls: Any) -> _Plan:
    orders = list(cls.orders)
    strings = tuple(i for i, t in enumerate(cls.fieldtypes) if t == "char")
    unpacker = cls.unpacker
    if sum(cls.lengths) != len(cls.lengths):
        return (cls, bytes((cls.crc_extra,)), unpacker.unpack, unpacker.size, _arrays(cls), strings)
    reorder = None if orders == list(range(len(orders))) else operator.itemgetter(*orders)
    if len(orders) == 1:
        reorder = None  # one field: nothing to reorder (itemgetter would not give a tuple)
    return (cls, bytes((cls.crc_extra,)), unpacker.unpack, unpacker.size, reorder, strings)


class Decoder:
    """Decodes complete frames (the framer's candidates) as pymavlink's ``decode`` does,
    raising pymavlink's MAVError for a bad checksum. Not for threads to share."""

    def __init__(self) -> None:
        self._fallback = MAVLink(None, 0, 0).decode
        self._plans: dict[int, _Plan | None] = {}

    def __call__(self, frame: bytearray) -> Message:
        if frame[0] != 0xFD or len(frame) < 12 or _mcrf4xx is None:
            return self._decode_slow(frame)
        msg_id = frame[7] | frame[8] << 8 | frame[9] << 16
        try:
            plan = self._plans[msg_id]
        except KeyError:
            cls = dialect.mavlink_map.get(msg_id)
            plan = self._plans[msg_id] = _plan(cls) if cls is not None else None
        if plan is None:
            return self._decode_slow(frame)
        cls, extra, unpack, size, reorder, strings = plan
        flags = frame[2]
        end = len(frame) - (15 if flags & 0x01 else 2)  # where the checksum is
        if end - 10 != frame[1]:
            return self._decode_slow(frame)  # pymavlink says what is wrong
        crc = frame[end] | frame[end + 1] << 8
        if _mcrf4xx(extra, _mcrf4xx(memoryview(frame)[1:end])) != crc:
            raise _MAVError(f"invalid MAVLink CRC in msgID {msg_id}")
        payload = frame[10:end]
        if len(payload) < size:
            payload += bytes(size - len(payload))  # MAVLink 2 drops trailing zeros
        fields = unpack(payload[:size] if len(payload) > size else payload)
        if reorder is not None:
            fields = reorder(fields)
        if strings:
            values = list(fields)
            for k in strings:
                values[k] = values[k].rstrip(b"\x00")
            msg = cls(*values)
        else:
            msg = cls(*fields)
        msg._signed = False
        msg._msgbuf = frame
        msg._payload = frame[6:end]
        msg._crc = crc
        msg._header = _Header(msg_id, flags, frame[3], frame[1], frame[4], frame[5], frame[6])
        return msg

    def _decode_slow(self, frame: bytearray) -> Message:
        msg: Message = self._fallback(frame)
        return msg
