"""Round trip of every message of the dialect: drawn field values, packed, parsed back.

Checked against the drawn values themselves: each field must come back exactly (floats
bit for bit as float32 or float64, NaN as NaN, strings and arrays element by element),
through the endpoint's receive path, signed or not.
"""

from __future__ import annotations

import math
import string
import struct
import time
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol.endpoint import EndpointCore
from protocol.links import Peer
from protocol.messages import Message, message_classes

CLASSES = message_classes()
KEY = bytes(range(7, 39))
PEER = Peer("udp", "127.0.0.1:1")

_INT_RANGES = {
    "int8_t": (-(2**7), 2**7 - 1),
    "uint8_t": (0, 2**8 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
    "uint64_t": (0, 2**64 - 1),
}
_TEXT = string.ascii_letters + string.digits + string.punctuation + " "


def scalar(ftype: str) -> st.SearchStrategy[Any]:
    if ftype in _INT_RANGES:
        low, high = _INT_RANGES[ftype]
        return st.integers(min_value=low, max_value=high)
    if ftype == "float":
        return st.floats(width=32)
    if ftype == "double":
        return st.floats()
    raise AssertionError(f"no strategy for {ftype}")


def field_strategy(ftype: str, length: int) -> st.SearchStrategy[Any]:
    if ftype == "char":
        return st.text(_TEXT, max_size=max(length, 1))
    if length:
        return st.lists(scalar(ftype), min_size=length, max_size=length)
    return scalar(ftype)


def fields_of(cls: type[Message]) -> list[tuple[str, str, int]]:
    """(name, C type, array length or 0) in constructor order."""
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    return [(n, t, lengths[n]) for n, t in zip(cls.fieldnames, cls.fieldtypes, strict=True)]


def same(ftype: str, drawn: Any, got: Any) -> bool:
    if isinstance(drawn, list):
        return len(drawn) == len(got) and all(
            same(ftype, a, b) for a, b in zip(drawn, got, strict=True)
        )
    if ftype in ("float", "double"):
        if math.isnan(drawn):
            return math.isnan(got)
        code = "<f" if ftype == "float" else "<d"
        return struct.pack(code, drawn) == struct.pack(code, got)
    return bool(drawn == got)


def _declared(xml: Path, seen: set[Path]) -> set[str]:
    """The message names an XML declares, with those of what it includes (beside it, or
    among pymavlink's definitions)."""
    import xml.etree.ElementTree as ET

    import pymavlink

    if xml in seen:
        return set()
    seen.add(xml)
    tree = ET.parse(xml)
    names = {e.get("name", "") for e in tree.iter("message")}
    shipped = Path(pymavlink.__file__).resolve().parent / "dialects" / "v20"
    for inc in tree.iter("include"):
        name = (inc.text or "").strip()
        path = xml.parent / name if (xml.parent / name).exists() else shipped / name
        names |= _declared(path, seen)
    return names


def test_the_dialect_has_all_its_messages() -> None:
    dialect = Path(__file__).resolve().parents[2] / "protocol" / "balancebot.xml"
    assert set(CLASSES) == _declared(dialect, set())
    for name in ("BALANCE_STATE", "BALANCE_TRUTH", "HEARTBEAT", "PARAM_VALUE", "STATUSTEXT"):
        assert name in CLASSES


@pytest.mark.parametrize("name", sorted(CLASSES))
@settings(max_examples=12, deadline=None)
@given(data=st.data())
def test_round_trip(name: str, data: st.DataObject) -> None:
    cls = CLASSES[name]
    layout = fields_of(cls)
    drawn = {f: data.draw(field_strategy(t, n), label=f) for f, t, n in layout}
    signed = data.draw(st.booleans(), label="signed")
    system_id = data.draw(st.integers(1, 255), label="system_id")
    args = [drawn[f].encode("ascii") if t == "char" else drawn[f] for f, t, _ in layout]
    msg = cls(*args)

    key = KEY if signed else None
    wall = time.time()
    sender = EndpointCore(system_id, 17, key, wall=wall)
    receiver = EndpointCore(250, 190, key, wall=wall)
    frame = sender.pack(msg, wall)
    (got,) = receiver.receive(PEER, frame, 0.0)

    assert type(got) is cls
    assert (got.get_srcSystem(), got.get_srcComponent()) == (system_id, 17)
    assert got.get_signed() == signed
    for field, ftype, _ in layout:
        assert same(ftype, drawn[field], getattr(got, field)), field
    assert bytes(got.get_msgbuf()) == frame
