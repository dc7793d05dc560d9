"""How MAVLink telemetry is stored in MCAP: the one log layout of the project.

The robot's on-board logger, the ground station's recorder and the analysis all go
through ``protocol.log``, so the layout cannot drift between them:

- zstd-compressed chunks, flushed at least once per second of log time, so a recording
  that is killed loses at most about a second (a streaming reader recovers every
  complete chunk);
- one channel per MAVLink message type, topic ``/mavlink/<MESSAGE_NAME>``, message
  encoding ``json``, schema encoding ``jsonschema``, fields named as in the dialect
  (a JSON message equals what a MAVLink decoder gives for the frame: float fields are
  float32 values, from the bulk column path with 9 significant digits, which give the
  float32 back exactly; NaN and infinities are written as ``null``);
- the frames exactly as received, when the writer has them, on ``/raw/mavlink``
  (base64 in JSON, with the peer they came from; the decoded message on its own channel
  carries the same MCAP ``sequence`` number as its raw frame);
- metadata ``log`` (source, dialect, clock, and what the writer was told) and
  ``params`` (the parameters in force at the start); later changes are PARAM_VALUE
  messages on their channel.

Times: ``log_time`` is nanoseconds on the clock named in the ``log`` metadata, ``boot``
(time since robot boot: the on-board log) or ``unix`` (receive time: the recorder).

This module also holds the MCAP constants (magic, opcodes) the record-level reader and
writer share.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any, Final, Literal

from protocol.messages import DIALECT_NAME, Message

RAW_TOPIC: Final = "/raw/mavlink"
TOPIC_PREFIX: Final = "/mavlink/"
FLUSH_INTERVAL_NS: Final = 1_000_000_000
MAX_CHUNK_BYTES: Final = 64 * 1024 * 1024
"""The most a chunk may hold decompressed (64 MiB): the writers of the project close a
chunk at about 1 MiB, so a chunk that declares more, or decompresses to more, is damage
(or a decompression bomb), reported and skipped without allocating beyond this."""
LIBRARY: Final = "balancebot-log 1"

Clock = Literal["boot", "unix"]
"""What ``log_time`` counts: robot time since boot, or receive time since the Unix epoch."""

# MCAP's framing (https://mcap.dev/spec): every record is opcode (1 byte), length (8).
MAGIC: Final = b"\x89MCAP0\r\n"
OP_HEADER: Final = 0x01
OP_FOOTER: Final = 0x02
OP_SCHEMA: Final = 0x03
OP_CHANNEL: Final = 0x04
OP_MESSAGE: Final = 0x05
OP_CHUNK: Final = 0x06
OP_MESSAGE_INDEX: Final = 0x07
OP_CHUNK_INDEX: Final = 0x08
OP_STATISTICS: Final = 0x0B
OP_METADATA: Final = 0x0C
OP_METADATA_INDEX: Final = 0x0D
OP_SUMMARY_OFFSET: Final = 0x0E
OP_DATA_END: Final = 0x0F
RECORD_HEAD: Final = 1 + 8
"""Opcode and length."""
MESSAGE_HEAD: Final = 2 + 4 + 8 + 8
"""A message record's body before its data: channel, sequence, log and publish time."""
FOOTER_LEN: Final = RECORD_HEAD + 8 + 8 + 4
"""The footer record: summary start, summary offset start, summary CRC."""
DATA_END_LEN: Final = RECORD_HEAD + 4
"""The data end record: the data section's CRC."""


def topic_of(name: str) -> str:
    """The MCAP topic of MAVLink message ``name``."""
    return TOPIC_PREFIX + name


def message_name(topic: str) -> str | None:
    """The MAVLink message name of a topic of the layout, or None for another topic."""
    return topic[len(TOPIC_PREFIX) :] if topic.startswith(TOPIC_PREFIX) else None


def json_schema(cls: type[Message]) -> dict[str, Any]:
    """The JSON schema of one MAVLink message class, from the dialect's field definitions."""
    props: dict[str, Any] = {}
    units: dict[str, str] = getattr(cls, "fieldunits_by_name", {})
    enums: dict[str, str] = getattr(cls, "fieldenums_by_name", {})
    # fieldtypes follows fieldnames (declaration order), array suffixes included.
    for name, ftype, alen in zip(cls.fieldnames, cls.fieldtypes, _lengths(cls), strict=True):
        base = ftype.split("[")[0]
        scalar: dict[str, Any]
        if base.startswith(("float", "double")):
            scalar = {"type": ["number", "null"]}  # NaN is written as null
        elif base == "char":
            scalar = {"type": "string"}
        else:
            scalar = {"type": "integer"}
        desc = [ftype]
        if name in units:
            desc.append(f"unit {units[name]}")
        if name in enums:
            desc.append(f"enum {enums[name]}")
        if base == "char" or alen == 0:
            prop: dict[str, Any] = dict(scalar)
        else:
            prop = {"type": "array", "items": scalar, "maxItems": alen}
        prop["description"] = ", ".join(desc)
        props[name] = prop
    return {
        "title": cls.msgname,
        "description": f"MAVLink message {cls.msgname} (id {cls.id}) of the {DIALECT_NAME} dialect",
        "type": "object",
        "properties": props,
    }


def _lengths(cls: type[Message]) -> list[int]:
    # array_lengths is in wire order; map back to declaration order.
    by_name = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    return [by_name[n] for n in cls.fieldnames]


RAW_SCHEMA: Final = {
    "title": "RawFrame",
    "description": "A MAVLink frame exactly as received",
    "type": "object",
    "properties": {
        "peer": {"type": "string", "description": "where the frame came from"},
        "frame": {"type": "string", "contentEncoding": "base64"},
    },
}


def _jsonable(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, bytes | bytearray):
        return value.decode("latin-1")
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    return value


def encode_fields(fields: Mapping[str, Any]) -> bytes:
    """JSON bytes of one message's fields; non-finite floats become null."""
    try:
        return json.dumps(fields, allow_nan=False, separators=(",", ":")).encode()
    except (ValueError, TypeError):
        return json.dumps(
            {k: _jsonable(v) for k, v in fields.items()}, separators=(",", ":")
        ).encode()
