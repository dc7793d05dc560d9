"""Framing: one peer's byte stream cut into MAVLink frames and decoded.

Framing is done here and each complete frame is handed to a decoder (by default
:mod:`protocol.endpoint.decoding`'s, which makes the message pymavlink's ``decode``
makes). The reason is pymavlink's ``parse_buffer``: after a truncated or corrupt frame it
skips the whole length the bad header claimed, and it takes random bytes that start with
0xFD and an unknown message id for a frame; both swallow the good frames that follow.
Here a candidate frame that fails its checksum, or carries an unknown id (whose checksum
cannot be checked), gives up only its first byte and the scan resumes inside it; an
unfinished candidate at the end of the data is abandoned as soon as a complete, valid
frame starts after it. Bad data is counted once per corrupt region, never raised.

With a key, the signature is the only check of a signed frame's last 13 bytes, so the
framer is given the signature's test (``genuine``): a signed frame cut short in its
signature takes the start of the next frame for the rest of it and fails that test,
and if a complete frame starts inside those 13 bytes, that frame gets its bytes back.
A frame whose signature is genuine is marked signed (``msg._signed``, as pymavlink
marks it); what signing then admits is :mod:`protocol.endpoint.signatures`' business.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Final

from protocol.endpoint.decoding import Decoder
from protocol.messages import MAVLink, Message, UnknownMessage, dialect

V2: Final = 0xFD
V1: Final = 0xFE
SIGNED: Final = 0x01
SIGNATURE_LEN: Final = 13

Decode = Callable[[bytearray], Message]
Genuine = Callable[[bytearray], bool]

_mavlink_map: Final = dialect.mavlink_map
_x25crc: Final = dialect.x25crc


def pymavlink_decoder() -> Decode:
    """pymavlink's own ``decode`` (no key: signatures are the framer's ``genuine``)."""
    decode: Decode = MAVLink(None, 0, 0).decode
    return decode


def default_decoder() -> Decode:
    """The decoder frames go to: :class:`~protocol.endpoint.decoding.Decoder`."""
    return Decoder()


class Framer:
    """Frames and decodes what one peer sends, chunk after chunk.

    :meth:`feed` returns the messages of the frames that the data completes, in order;
    the bytes of an unfinished frame wait for the next chunk (:attr:`pending`). Damage is
    counted in :attr:`bad` (corrupt regions), :attr:`unknown` (message ids outside the
    dialect) and :attr:`junk` (bytes outside any frame).
    """

    __slots__ = ("_decode", "_genuine", "bad", "junk", "rest", "shadow", "unknown")

    def __init__(self, genuine: Genuine | None = None, decode: Decode | None = None):
        self._decode = decode if decode is not None else default_decoder()
        self._genuine = genuine
        self.rest: bytearray | None = None
        #: Bytes of the rest already counted as part of a corrupt region.
        self.shadow = 0
        self.bad = 0
        self.unknown = 0
        self.junk = 0

    @property
    def pending(self) -> int:
        """Bytes held back for a frame not complete yet."""
        return 0 if self.rest is None else len(self.rest)

    def feed(self, data: bytes) -> list[Message]:
        """The messages of every frame ``data`` completes."""
        if self.rest is not None:
            buf = self.rest
            buf += data
        else:
            buf = bytearray(data)
        n = len(buf)
        i = 0
        shadow = self.shadow
        decode = self._decode
        genuine = self._genuine
        unknown_cls = UnknownMessage
        out: list[Message] = []
        bad = unknown = junk = 0
        while i < n:
            c = buf[i]
            if c == V2:
                if n - i < 12:
                    break
                flags = buf[i + 2]
                total = buf[i + 1] + (25 if flags & SIGNED else 12)
            elif c == V1:
                if n - i < 8:
                    break
                flags = 0
                total = buf[i + 1] + 8
            else:
                j = _next_marker(buf, i + 1)
                if j > shadow:
                    junk += j - (i if i > shadow else shadow)
                i = j
                continue
            if i + total > n:
                found = _resync(decode, buf, i, n)
                if found is None:
                    break
                if i >= shadow:
                    bad += 1
                i, total, flags, msg = found
            else:
                msg = None
                if not flags & 0xFE:
                    try:
                        msg = decode(buf[i : i + total])
                    except Exception:  # pymavlink raises several types on bad input
                        msg = None
                if msg is None or msg.__class__ is unknown_cls:
                    if i >= shadow:
                        if msg is None:
                            bad += 1
                        else:
                            unknown += 1
                        shadow = i + total
                    i += 1
                    continue
            if genuine is not None and flags & SIGNED:
                if genuine(msg._msgbuf):
                    msg._signed = True
                    msg._link_id = buf[i + total - SIGNATURE_LEN]
                else:
                    # Cut short in its signature? Then the next frame starts inside it.
                    nxt = _frame_within(buf, i + total - SIGNATURE_LEN, i + total, n)
                    if nxt is not None:
                        if i >= shadow:
                            bad += 1
                        i = nxt
                        shadow = 0
                        continue
            i += total
            shadow = 0
            out.append(msg)
        if i < n:
            self.rest = buf[i:]
            self.shadow = shadow - i if shadow > i else 0
        else:
            self.rest = None
            self.shadow = 0
        if bad or unknown or junk:
            self.bad += bad
            self.unknown += unknown
            self.junk += junk
        return out


def _resync(decode: Decode, buf: bytearray, i: int, n: int) -> tuple[int, int, int, Message] | None:
    """Find a complete valid frame after the unfinished candidate at ``i``."""
    j = i + 1
    while True:
        j = _next_marker(buf, j)
        if j >= n:
            return None
        if buf[j] == V2:
            flags = buf[j + 2] if n - j >= 3 else 0xFF
            total = buf[j + 1] + (25 if flags & SIGNED else 12) if n - j >= 2 else n
        else:
            flags = 0
            total = buf[j + 1] + 8 if n - j >= 2 else n
        if j + total <= n and not flags & 0xFE:
            try:
                msg = decode(buf[j : j + total])
            except Exception:  # not a frame after all
                msg = None
            if msg is not None and msg.__class__ is not UnknownMessage:
                return j, total, flags, msg
        j += 1


def _frame_within(buf: bytearray, lo: int, hi: int, n: int) -> int | None:
    """Where, in ``lo`` .. ``hi``, a complete frame with a valid checksum starts (its
    signature unchecked: it may still be decoded once, by the caller), or None."""
    j = _next_marker(buf, lo)
    while j < hi:
        if buf[j] == V2:
            if n - j >= 12 and not buf[j + 2] & 0xFE:
                end = j + 10 + buf[j + 1]  # where its checksum is
                msg_id = buf[j + 7] | buf[j + 8] << 8 | buf[j + 9] << 16
                sig = SIGNATURE_LEN if buf[j + 2] & SIGNED else 0
                if end + 2 + sig <= n and _checksum_ok(buf, j, end, msg_id):
                    return j
        elif n - j >= 8:
            end = j + 6 + buf[j + 1]
            if end + 2 <= n and _checksum_ok(buf, j, end, buf[j + 5]):
                return j
        j = _next_marker(buf, j + 1)
    return None


def _checksum_ok(buf: bytearray, start: int, end: int, msg_id: int) -> bool:
    cls = _mavlink_map.get(msg_id)
    if cls is None:
        return False
    crc = _x25crc(buf[start + 1 : end])
    crc.accumulate(bytes([cls.crc_extra]))
    return bool(crc.crc == (buf[end] | buf[end + 1] << 8))


def _next_marker(buf: bytearray, start: int) -> int:
    """Index of the next 0xFD or 0xFE at or after ``start``, or len(buf)."""
    a = buf.find(V2, start)
    b = buf.find(V1, start)
    if a < 0:
        return b if b >= 0 else len(buf)
    return a if b < 0 or a < b else b
