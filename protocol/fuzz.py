"""Random and mutated MAVLink, for testing what receives it: datagrams and serial bytes.

:class:`Garbage` draws, from a seeded ``random.Random``:

- frames of any message of the dialect with random field values (NaN, infinities and
  range limits included), from random systems, unsigned or signed with a key of its own;
- those frames damaged as links damage them: bits flipped, bytes overwritten or zeroed,
  cut short or run on, their length, flags, message id or checksum changed, the
  protocol marker swapped;
- random bytes (with more start markers than chance gives), and mixtures of all of it.

For a receiver that signs, nothing Garbage makes can be valid: its frames are unsigned
or signed with another key. For a receiver that does not sign, random valid frames are
messages like any other, so :meth:`Garbage.datagram` takes ``refuse``: a test of
the messages the receiver must not get (a command, a parameter set). Each datagram then
ends with a valid frame the receiver ignores, which ends any frame left unfinished, so
that what the receiver decodes from it does not depend on the datagrams before; and a
datagram from which a fresh parser decodes a refused message is drawn again. The
receiver's parser gets every datagram as it is.
"""

from __future__ import annotations

import math
import random
import struct
from collections.abc import Callable, Sequence
from typing import Any, Final

from protocol.messages import Attitude, MAVLink, Message, message_classes

#: The receiver's parser for one datagram from a fresh start: its decoded messages, or
#: None when it keeps bytes back for a frame the datagram does not finish.
Parse = Callable[[bytes], Sequence[Message] | None]

_INT_RANGES: Final = {
    "int8_t": (-(2**7), 2**7 - 1),
    "uint8_t": (0, 2**8 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
    "uint64_t": (0, 2**64 - 1),
}
_FLOAT32_MAX: Final = 3.4028234663852886e38
_SPECIAL: Final = (math.nan, math.inf, -math.inf, 0.0, -0.0, 1e-45, _FLOAT32_MAX)
_MARKERS: Final = (0xFD, 0xFE)
#: The system that sends the datagrams' closing frames (no robot or ground station).
CLOSING_SYSTEM: Final = 42
_DRAWS: Final = 100  # tries for a datagram that passes ``refuse``


class Garbage:
    """Seeded garbage for a MAVLink receiver (see the module docstring).

    ``key``: the key Garbage signs some of its frames with (a receiver's own key makes
    its signed frames valid: pass another). ``systems``: the system ids its frames claim.
    """

    def __init__(
        self,
        rng: random.Random,
        *,
        key: bytes | None = None,
        systems: Sequence[int] = (1, 255, 254, 42, 0),
    ):
        self._rng = rng
        self._classes = sorted(message_classes().values(), key=lambda c: c.msgname)
        self._systems = list(systems)
        self._plain = MAVLink(None, 255, 190)
        self._signed: MAVLink | None = None
        if key is not None:
            self._signed = MAVLink(None, 255, 190)
            self._signed.signing.secret_key = key
            self._signed.signing.sign_outgoing = True
            self._signed.signing.timestamp = rng.randrange(1 << 40)
        self._closer = MAVLink(None, CLOSING_SYSTEM, 1)

    # -- frames ----------------------------------------------------------------------------

    def message(self) -> Message:
        """A message of a random type with random field values."""
        cls = self._rng.choice(self._classes)
        lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
        types = zip(cls.fieldnames, cls.fieldtypes, strict=True)
        args = [self._value(ftype, lengths[name]) for name, ftype in types]
        return cls(*args)

    def _value(self, ftype: str, length: int) -> Any:
        rng = self._rng
        if ftype == "char":
            return bytes(rng.randrange(256) for _ in range(rng.randint(0, max(length, 1))))
        if length:
            return [self._scalar(ftype) for _ in range(length)]
        return self._scalar(ftype)

    def _scalar(self, ftype: str) -> Any:
        rng = self._rng
        if ftype in _INT_RANGES:
            low, high = _INT_RANGES[ftype]
            return rng.choice((low, high, 0, rng.randint(low, high), rng.randint(low, high)))
        if rng.random() < 0.3:
            return rng.choice(_SPECIAL) * rng.choice((1.0, -1.0))
        scale = _FLOAT32_MAX if ftype == "float" else 1e300
        return rng.uniform(-1.0, 1.0) * scale ** rng.random()

    def frame(self) -> bytes:
        """A valid frame of a random message (MAVLink 2, at times 1), maybe signed."""
        rng = self._rng
        mav = self._signed if self._signed is not None and rng.random() < 0.5 else self._plain
        mav.srcSystem = rng.choice(self._systems)
        mav.srcComponent = rng.randrange(256)
        mav.seq = rng.randrange(256)
        msg = self.message()
        v1 = mav is self._plain and msg.id < 256 and rng.random() < 0.1
        try:
            data: bytes = msg.pack(mav, force_mavlink1=v1)
        except (struct.error, OverflowError, ValueError):  # a value its field cannot hold
            data = Attitude(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0).pack(mav)
        return data

    def mutate(self, frame: bytes) -> bytes:
        """``frame`` damaged in one of the ways a link damages frames."""
        rng = self._rng
        buf = bytearray(frame)
        how = rng.randrange(10)
        if how == 0:  # bits flipped
            for _ in range(rng.choice((1, 1, 2, 8))):
                bit = rng.randrange(8 * len(buf))
                buf[bit >> 3] ^= 1 << (bit & 7)
        elif how == 1:  # a byte overwritten
            buf[rng.randrange(len(buf))] = rng.randrange(256)
        elif how == 2:  # cut short
            buf = buf[: rng.randrange(1, len(buf))]
        elif how == 3:  # run on
            buf += self.blob(rng.randint(1, 40))
        elif how == 4 and len(buf) > 1:  # another length
            buf[1] = rng.randrange(256)
        elif how == 5 and len(buf) > 3:  # other flags
            buf[2], buf[3] = rng.randrange(256), rng.randrange(256)
        elif how == 6 and len(buf) > 9:  # another message id
            buf[7:10] = bytes(rng.randrange(256) for _ in range(3))
        elif how == 7:  # another checksum (or signature byte)
            buf[-rng.randint(1, min(len(buf), 13))] ^= rng.randrange(1, 256)
        elif how == 8:  # the other protocol's marker
            buf[0] = 0xFE if buf[0] == 0xFD else 0xFD
        else:  # a run of zeros
            at = rng.randrange(len(buf))
            buf[at : at + rng.randint(1, 16)] = bytes(min(16, len(buf) - at))
        return bytes(buf)

    def blob(self, size: int | None = None) -> bytes:
        """Random bytes, with a start marker now and then."""
        rng = self._rng
        n = rng.randint(0, 280) if size is None else size
        out = bytearray(rng.randrange(256) for _ in range(n))
        for _ in range(rng.randint(0, 3) if n else 0):
            out[rng.randrange(n)] = rng.choice(_MARKERS)
        return bytes(out)

    def piece(self) -> bytes:
        """One part of a datagram: junk, a damaged frame, or (now and then) a whole one."""
        rng = self._rng
        kind = rng.random()
        if kind < 0.2:
            return self.blob()
        if kind < 0.3:
            return self.frame()
        if kind < 0.35:
            return bytes([rng.choice(_MARKERS)]) * rng.randint(1, 40)
        return self.mutate(self.frame())

    def _mixture(self) -> bytes:
        rng = self._rng
        if rng.random() < 0.01:
            return b""
        return b"".join(self.piece() for _ in range(rng.choice((1, 1, 1, 2, 3, 5))))

    def _closing(self) -> bytes:
        """A valid frame a robot or ground station ignores (an ATTITUDE from system 42)."""
        self._closer.seq = (self._closer.seq + 1) & 0xFF
        data: bytes = Attitude(self._rng.randrange(1 << 32), 0, 0, 0, 0, 0, 0).pack(self._closer)
        return data

    # -- what a test sends -----------------------------------------------------------------

    def datagram(
        self,
        refuse: Callable[[Message], bool] | None = None,
        parse: Parse | None = None,
    ) -> bytes:
        """One datagram of garbage. With ``refuse`` (and ``parse``, the receiver's own
        parser from a fresh start), one that ends with a closing frame, that leaves the
        parser nothing to wait for (so that it parses alike whatever comes after it) and
        from which ``parse`` decodes no message that ``refuse`` refuses."""
        if refuse is None:
            return self._mixture()
        if parse is None:
            raise ValueError("refuse needs the receiver's parse")
        for _ in range(_DRAWS):
            data = self._mixture() + self._closing()
            msgs = parse(data)
            if msgs is not None and not any(refuse(msg) for msg in msgs):
                return data
        return self._closing()

    def stream(self, size: int) -> bytes:
        """About ``size`` bytes of garbage for a serial line (datagrams end to end)."""
        out = bytearray()
        while len(out) < size:
            out += self._mixture()
        return bytes(out)
