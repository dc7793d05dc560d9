"""Compiled decoding of one MCAP chunk's records and of flat JSON messages into columns.

The fast path under the one reader (:mod:`protocol.log.reader`) and the bulk encoder of
the chunk-copying writer. It is the only module of the log stack that needs numba, and
is imported when a chunk is first decoded, not with the package.

The project's logs store every MAVLink message as a flat JSON object of numbers (the
dialect's scalar fields; NaN written as ``null``). Decoding them one ``json.loads`` at a
time gives about 56k BALANCE_STATE messages a second; these kernels walk the records
of a decompressed chunk and parse the numbers straight into preallocated columns, one
pass over the bytes, so decoding costs less than reading.

- :func:`index_records`: opcode, offset and length of every record in a chunk, and the
  channel id of every message record.
- :func:`decode_flat` parses the messages of one channel into float and integer columns
  (shape (n_fields, capacity), filled from row ``row0``). Keys are matched against the
  schema's field names in order, so a message written in declaration order costs one
  comparison per key; any order is accepted. A float field (MAVLink ``float``) is
  rounded to float32, which gives back exactly the value the wire carried (the writer
  prints 9 significant digits or more); ``double`` fields keep the parsed float64.
  Anything but a number, ``null``, ``true`` or ``false`` (a string, an array, broken
  JSON) marks the message ``bad``: the caller decodes it again the slow way.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Final, TypeVar, cast

import numba
import numpy as np

from protocol.log.layout import OP_MESSAGE

F = TypeVar("F", bound=Callable[..., Any])


def njit(fn: F) -> F:
    """Compile ``fn`` in nopython mode, GIL released (the kernels run on worker threads
    while others read files), cached on disk; the cast keeps the signature for mypy."""
    return cast(F, numba.njit(cache=True, nogil=True)(fn))

# Field kinds.
K_FLOAT32: Final = 0
K_INT: Final = 1
K_FLOAT64: Final = 2

_POW10 = np.array([10.0**i for i in range(23)])


@njit
def index_records(buf: Any, ops: Any, starts: Any, lens: Any, chans: Any) -> int:
    """Walk the records of a decompressed chunk ``buf`` (uint8). Fills ``ops``, ``starts``
    (offset of each record's body), ``lens`` (body length) and ``chans`` (channel id of a
    message, -1 otherwise); returns the number of records, or -(offset + 1) where a
    record runs past the end (a damaged chunk)."""
    n = 0
    i = 0
    size = buf.shape[0]
    while i < size:
        if i + 9 > size or n >= ops.shape[0]:
            return -(i + 1)
        op = buf[i]
        ln = 0
        for b in range(8):
            ln |= int(buf[i + 1 + b]) << (8 * b)
        body = i + 9
        if ln < 0 or body + ln > size:
            return -(i + 1)
        ops[n] = op
        starts[n] = body
        lens[n] = ln
        if op == OP_MESSAGE and ln >= 22:
            chans[n] = int(buf[body]) | (int(buf[body + 1]) << 8)
        else:
            chans[n] = -1
        n += 1
        i = body + ln
    return n


@njit
def _uint(buf: Any, at: int, size: int) -> int:
    """The little-endian unsigned integer of ``size`` bytes at ``at``."""
    v = 0
    for b in range(size):
        v |= int(buf[at + b]) << (8 * b)
    return v


@njit
def _ws(buf: Any, i: int, end: int) -> int:
    while i < end and (buf[i] == 32 or buf[i] == 9 or buf[i] == 10 or buf[i] == 13):
        i += 1
    return i


@njit
def _key_is(buf: Any, ks: int, ke: int, keys: Any, koff: Any, j: int) -> bool:
    a = koff[j]
    b = koff[j + 1]
    if b - a != ke - ks:
        return False
    for t in range(b - a):  # noqa: SIM110 - compiled: a plain loop, no generator
        if buf[ks + t] != keys[a + t]:
            return False
    return True


@njit
def decode_flat(
    buf: Any,
    starts: Any,
    lens: Any,
    keys: Any,
    koff: Any,
    kinds: Any,
    slot: Any,
    fcols: Any,
    icols: Any,
    log_time: Any,
    sequence: Any,
    bad: Any,
    seen: Any,
    row0: int,
) -> int:
    """Decode the message records at ``starts``/``lens`` (record bodies in ``buf``) into
    rows ``row0 ..``: ``fcols[slot[f], row]`` for float fields, ``icols[slot[f], row]``
    for integer fields, ``log_time`` (ns) and ``sequence`` from the record header.
    ``keys``/``koff`` hold the field names (UTF-8, concatenated; offsets, shape (nf+1,)),
    ``kinds`` their K_ kind. A field absent from a message is NaN (float) or 0 (int).
    Sets ``bad[m]`` for a message this parser cannot read and counts in ``seen[f]`` the
    messages that have field ``f``. Returns the count of bad."""
    nf = kinds.shape[0]
    nbad = 0
    for m in range(starts.shape[0]):
        row = row0 + m
        body = starts[m]
        end = body + lens[m]
        sequence[row] = _uint(buf, body + 2, 4)
        log_time[row] = _uint(buf, body + 6, 8)
        for f in range(nf):
            if kinds[f] == K_INT:
                icols[slot[f], row] = 0
            else:
                fcols[slot[f], row] = np.nan
        i = _ws(buf, body + 22, end)
        ok = i < end and buf[i] == 123  # {
        i += 1
        expected = 0
        while ok:
            i = _ws(buf, i, end)
            if i >= end:
                ok = False
                break
            if buf[i] == 125:  # }
                break
            if buf[i] != 34:  # "
                ok = False
                break
            ks = i + 1
            ke = ks
            while ke < end and buf[ke] != 34 and buf[ke] != 92:
                ke += 1
            if ke >= end or buf[ke] != 34:
                ok = False
                break
            i = _ws(buf, ke + 1, end)
            if i >= end or buf[i] != 58:  # :
                ok = False
                break
            i = _ws(buf, i + 1, end)
            if i >= end:
                ok = False
                break
            f = -1
            if expected < nf and _key_is(buf, ks, ke, keys, koff, expected):
                f = expected
            else:
                for j in range(nf):
                    if _key_is(buf, ks, ke, keys, koff, j):
                        f = j
                        break
            c = buf[i]
            is_int = True
            ival = 0
            fval = 0.0
            if c == 110:  # null
                if i + 4 > end:
                    ok = False
                    break
                i += 4
                is_int = False
                fval = np.nan
            elif c == 116:  # true
                i += 4
                ival = 1
                fval = 1.0
            elif c == 102:  # false
                i += 5
            elif c == 45 or (48 <= c <= 57):
                neg = c == 45
                if neg:
                    i += 1
                mant = 0
                sig = 0
                exp10 = 0
                digits = 0
                while i < end and 48 <= buf[i] <= 57:
                    d = buf[i] - 48
                    digits += 1
                    if sig < 18:
                        mant = mant * 10 + d
                        if mant > 0:
                            sig += 1
                    else:
                        exp10 += 1
                    i += 1
                if i < end and buf[i] == 46:  # .
                    is_int = False
                    i += 1
                    while i < end and 48 <= buf[i] <= 57:
                        d = buf[i] - 48
                        digits += 1
                        if sig < 18:
                            mant = mant * 10 + d
                            if mant > 0:
                                sig += 1
                            exp10 -= 1
                        i += 1
                if i < end and (buf[i] == 101 or buf[i] == 69):  # e E
                    is_int = False
                    i += 1
                    eneg = False
                    if i < end and (buf[i] == 45 or buf[i] == 43):
                        eneg = buf[i] == 45
                        i += 1
                    e = 0
                    while i < end and 48 <= buf[i] <= 57:
                        e = e * 10 + (buf[i] - 48)
                        i += 1
                    exp10 += -e if eneg else e
                if digits == 0:
                    ok = False
                    break
                if is_int and exp10 == 0:
                    ival = -mant if neg else mant
                    fval = float(ival)
                else:
                    fm = float(mant)
                    if 0 <= exp10 <= 22:
                        fval = fm * _POW10[exp10]
                    elif -22 <= exp10 < 0:
                        fval = fm / _POW10[-exp10]
                    else:
                        fval = fm * 10.0**exp10
                    if neg:
                        fval = -fval
                    is_int = False
            else:
                ok = False  # a string, array or object: not a flat numeric message
                break
            if f >= 0:
                seen[f] += 1
                k = kinds[f]
                if k == K_INT:
                    if is_int:
                        icols[slot[f], row] = ival
                    elif fval == fval:
                        icols[slot[f], row] = np.int64(fval)
                elif k == K_FLOAT32:
                    fcols[slot[f], row] = np.float64(np.float32(fval))
                else:
                    fcols[slot[f], row] = fval
                expected = f + 1
            i = _ws(buf, i, end)
            if i < end and buf[i] == 44:  # ,
                i += 1
            elif i < end and buf[i] == 125:
                break
            else:
                ok = False
        if not ok:
            bad[m] = True
            nbad += 1
    return nbad


@njit
def message_headers(buf: Any, starts: Any, log_time: Any, sequence: Any) -> None:
    """Log time (ns) and sequence of the message records whose bodies start at ``starts``."""
    for m in range(starts.shape[0]):
        s = starts[m]
        sequence[m] = _uint(buf, s + 2, 4)
        log_time[m] = _uint(buf, s + 6, 8)


def record_index(buf: Any) -> tuple[Any, Any, Any, Any] | None:
    """:func:`index_records` of a whole chunk: (ops, starts, lens, chans), each of the
    record count's length; None for a damaged chunk."""
    cap = buf.shape[0] // 9 + 1
    ops = np.empty(cap, dtype=np.uint8)
    starts = np.empty(cap, dtype=np.int64)
    lens = np.empty(cap, dtype=np.int64)
    chans = np.empty(cap, dtype=np.int64)
    n = index_records(buf, ops, starts, lens, chans)
    if n < 0:
        return None
    return ops[:n], starts[:n], lens[:n], chans[:n]


_POW10_ALL = np.array([10.0**k for k in range(-60, 61)])


@njit
def _write_uint(out: Any, at: int, v: int) -> int:
    digits = np.empty(20, dtype=np.uint8)
    n = 0
    while True:
        digits[n] = 48 + v % 10
        v //= 10
        n += 1
        if v == 0:
            break
    for i in range(n):
        out[at + i] = digits[n - 1 - i]
    return at + n


@njit
def _write_text(out: Any, at: int, text: Any) -> int:
    n: int = text.shape[0]
    for i in range(n):
        out[at + i] = text[i]
    return at + n


@njit
def write_float32(out: Any, at: int, v: float) -> int:
    """Write float32 value ``v`` as a JSON number of 9 significant digits (mantissa and
    exponent, ``-123456789e-12``), which gives the float32 back exactly; NaN and
    infinities as ``null``. Returns the position after it."""
    if v != v or v == np.inf or v == -np.inf:
        out[at] = 110  # n
        out[at + 1] = 117  # u
        out[at + 2] = 108  # l
        out[at + 3] = 108
        return at + 4
    if v == 0.0:
        out[at] = 48
        return at + 1
    if v < 0.0:
        out[at] = 45
        at += 1
        v = -v
    e = int(np.floor(np.log10(v))) - 8
    m = int(np.rint(v / _POW10_ALL[e + 60]))
    if m >= 1_000_000_000:
        e += 1
        m = int(np.rint(v / _POW10_ALL[e + 60]))
    elif m < 100_000_000:
        e -= 1
        m = int(np.rint(v / _POW10_ALL[e + 60]))
    while m % 10 == 0:
        m //= 10
        e += 1
    at = _write_uint(out, at, m)
    if e != 0:
        out[at] = 101  # e
        at += 1
        if e < 0:
            out[at] = 45
            at += 1
            e = -e
        at = _write_uint(out, at, e)
    return at


@njit
def encode_messages(
    channel: int,
    int_keys: Any,
    int_cols: Any,
    float_keys: Any,
    float_cols: Any,
    log_time: Any,
    sequence: Any,
    out: Any,
) -> int:
    """Message records (opcode, length, header, flat JSON) for ``n`` rows into ``out``
    (uint8, large enough: see :func:`message_bytes_bound`). The JSON has the integer
    fields first (``int_keys[j]`` is the bytes ``"name":``, ``int_cols`` shape (ki, n)),
    then the float fields as float32 numbers. Returns the bytes written."""
    at = 0
    n = log_time.shape[0]
    for k in range(n):
        start = at
        out[at] = OP_MESSAGE
        at += 9
        out[at] = channel & 0xFF
        out[at + 1] = (channel >> 8) & 0xFF
        s = sequence[k]
        for b in range(4):
            out[at + 2 + b] = (s >> (8 * b)) & 0xFF
        t = log_time[k]
        for b in range(8):
            out[at + 6 + b] = (t >> (8 * b)) & 0xFF
            out[at + 14 + b] = (t >> (8 * b)) & 0xFF
        at += 22
        out[at] = 123  # {
        at += 1
        first = True
        for j in range(len(int_keys)):
            if not first:
                out[at] = 44
                at += 1
            first = False
            at = _write_text(out, at, int_keys[j])
            v = int_cols[j, k]
            if v < 0:
                out[at] = 45
                at += 1
                v = -v
            at = _write_uint(out, at, v)
        for j in range(len(float_keys)):
            if not first:
                out[at] = 44
                at += 1
            first = False
            at = _write_text(out, at, float_keys[j])
            at = write_float32(out, at, float_cols[j, k])
        out[at] = 125  # }
        at += 1
        length = at - start - 9
        for b in range(8):
            out[start + 1 + b] = (length >> (8 * b)) & 0xFF
    return at
