"""How names and numbers travel in MAVLink fields: NUL-padded char[16], float32."""

from __future__ import annotations

import math
import struct
from typing import Final

from protocol.errors import ParamError
from protocol.params import MAX_NAME_LEN

_F32: Final = struct.Struct("<f")


def decode_name(raw: str | bytes) -> str:
    """A MAVLink char[] field as text: up to the first NUL, which may be absent."""
    if isinstance(raw, bytes | bytearray):
        return bytes(raw).split(b"\x00", 1)[0].decode("ascii", errors="replace")
    return raw.split("\x00", 1)[0]


def encode_name(name: str) -> bytes:
    """A parameter name as the 16-byte param_id field takes it (ASCII, at most 16)."""
    raw = name.encode("ascii", errors="replace")
    if len(raw) > MAX_NAME_LEN:
        raise ParamError(f"parameter name {name!r} is longer than {MAX_NAME_LEN} characters")
    return raw


def float32(value: float) -> float:
    """``value`` rounded to the nearest float32, as it travels in MAVLink float fields."""
    try:
        result: float = _F32.unpack(_F32.pack(value))[0]
    except OverflowError:
        return math.copysign(math.inf, value)
    return result


def same_float32(a: float, b: float) -> bool:
    """Whether two values are the same float32 (NaN equals NaN here)."""
    fa, fb = float32(a), float32(b)
    return fa == fb or (math.isnan(fa) and math.isnan(fb))
