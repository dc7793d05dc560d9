"""How MAVLink telemetry is stored in MCAP: the one log layout of the project.

The robot's on-board logger, the ground station's recorder and the analysis reader all
go through this module, so the layout cannot drift between them:

- zstd-compressed chunks, flushed at least once per second of log time, so a recording
  that is killed loses at most about a second (the non-seeking reader recovers every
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
"""

from __future__ import annotations

import base64
import contextlib
import json
import math
import struct
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Final

import numpy as np
from mcap.exceptions import InvalidMagic, McapError
from mcap.records import Channel, Chunk, DataEnd, Footer, Metadata
from mcap.records import Message as McapMessage
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from protocol.errors import LogError
from protocol.messages import DIALECT_NAME, Message, message_classes

RAW_TOPIC: Final = "/raw/mavlink"
TOPIC_PREFIX: Final = "/mavlink/"
FLUSH_INTERVAL_NS: Final = 1_000_000_000
LIBRARY: Final = "balancebot-mcaplog 1"


def topic_of(name: str) -> str:
    """The MCAP topic of MAVLink message ``name``."""
    return TOPIC_PREFIX + name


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


class LogWriter:
    """Write MAVLink messages to an MCAP file in the project's layout.

    ``out`` is a path or a binary stream (tests pass ``BytesIO``). ``clock`` names the
    epoch of ``log_time`` (``boot`` or ``unix``). Call :meth:`close` (or use ``with``).
    """

    def __init__(
        self,
        out: str | Path | IO[bytes],
        *,
        source: str,
        clock: str = "boot",
        params: Mapping[str, float] | None = None,
        metadata: Mapping[str, str] | None = None,
        flush_interval_ns: int = FLUSH_INTERVAL_NS,
    ) -> None:
        if isinstance(out, str | Path):
            try:
                self._file: IO[bytes] | None = open(out, "wb")  # noqa: SIM115 - closed in close()
            except OSError as exc:
                raise LogError(f"cannot write log {out}: {exc.strerror}") from None
            stream: IO[bytes] = self._file
        else:
            self._file = None
            stream = out
        # The data section's CRC lets a reader tell damage outside the chunks (metadata,
        # channel declarations), which have no CRC of their own.
        self._writer = Writer(stream, compression=CompressionType.ZSTD, enable_data_crcs=True)
        self._writer.start(profile="", library=LIBRARY)
        info = {"source": source, "dialect": DIALECT_NAME, "clock": clock}
        info.update(metadata or {})
        self._writer.add_metadata("log", info)
        if params is not None:
            self._writer.add_metadata("params", {k: repr(float(v)) for k, v in params.items()})
        self._classes = message_classes()
        self._channels: dict[str, int] = {}
        self._raw_channel: int | None = None
        self._sequence = 0
        self._flush_interval = flush_interval_ns
        self._last_flush: int | None = None
        self._unflushed = False
        self._closed = False
        self.messages_written = 0

    def _channel(self, name: str) -> int:
        channel = self._channels.get(name)
        if channel is None:
            cls = self._classes.get(name)
            if cls is None:
                raise LogError(f"no MAVLink message named {name!r} in the {DIALECT_NAME} dialect")
            schema = self._writer.register_schema(
                name=name, encoding="jsonschema", data=json.dumps(json_schema(cls)).encode()
            )
            channel = self._writer.register_channel(
                topic=topic_of(name),
                message_encoding="json",
                schema_id=schema,
                metadata={"msgid": str(cls.id), "dialect": DIALECT_NAME},
            )
            self._channels[name] = channel
        return channel

    def _raw(self) -> int:
        if self._raw_channel is None:
            schema = self._writer.register_schema(
                name="RawFrame", encoding="jsonschema", data=json.dumps(RAW_SCHEMA).encode()
            )
            self._raw_channel = self._writer.register_channel(
                topic=RAW_TOPIC, message_encoding="json", schema_id=schema
            )
        return self._raw_channel

    def _after(self, log_time_ns: int) -> None:
        self.messages_written += 1
        self._unflushed = True
        if self._last_flush is None:
            self._last_flush = log_time_ns
        elif log_time_ns - self._last_flush >= self._flush_interval:
            self.flush()
            self._last_flush = log_time_ns

    def flush_if_due(self, log_time_ns: int) -> bool:
        """Flush what waits if the last flush is ``flush_interval_ns`` old at
        ``log_time_ns``: for a writer whose messages stop coming (a quiet link), so that
        what was written last does not wait in memory for the next message. Returns
        whether it flushed."""
        if not self._unflushed or self._last_flush is None:
            return False
        if log_time_ns - self._last_flush < self._flush_interval:
            return False
        self.flush()
        self._last_flush = log_time_ns
        return True

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Write a metadata record (``log`` and ``params`` are the writer's own, at the
        start; a recorder adds others, such as a new segment or its closing counts)."""
        if name in ("log", "params"):
            raise LogError(f"metadata {name!r} is written once, at the start")
        self._writer.add_metadata(name, dict(data))

    def write(
        self, msg: Message, log_time_ns: int, raw: bytes | None = None, peer: str = ""
    ) -> None:
        """Write one decoded message, and the frame it came from when given."""
        self.write_fields(msg.get_type(), msg.to_dict(), log_time_ns, raw=raw, peer=peer)

    def write_fields(
        self,
        name: str,
        fields: Mapping[str, Any],
        log_time_ns: int,
        *,
        raw: bytes | None = None,
        peer: str = "",
    ) -> None:
        """Write one message given as its dialect fields (``mavpackettype`` is dropped)."""
        channel = self._channel(name)
        self._sequence += 1
        if raw is not None:
            frame = {"peer": peer, "frame": base64.b64encode(raw).decode("ascii")}
            self._writer.add_message(
                self._raw(), log_time_ns, encode_fields(frame), log_time_ns, self._sequence
            )
        data = {k: v for k, v in fields.items() if k != "mavpackettype"}
        self._writer.add_message(
            channel, log_time_ns, encode_fields(data), log_time_ns, self._sequence
        )
        self._after(log_time_ns)

    def write_columns(self, tables: Mapping[str, Mapping[str, np.ndarray]]) -> None:
        """Bulk path for the lockstep simulator: whole columns of several message types.

        ``tables`` maps a message name to its columns (dialect field names; every table
        has a ``time_usec`` column, shape (n,)). Float columns are rounded to float32, as
        the wire would carry them, and written with 9 significant digits, which give the
        float32 back exactly. Rows are written merged in time order.
        """
        prepared: list[tuple[list[int], int, list[bytes]]] = []
        for name, columns in tables.items():
            cls = self._classes.get(name)
            if cls is None:
                raise LogError(f"no MAVLink message named {name!r} in the {DIALECT_NAME} dialect")
            missing = [f for f in cls.fieldnames if f not in columns]
            if missing:
                raise LogError(f"{name}: columns missing: {', '.join(missing)}")
            names = list(cls.fieldnames)
            cols: list[list[Any]] = []
            formats = []
            finite = np.ones(len(np.asarray(columns["time_usec"])), dtype=bool)
            for fname, ftype in zip(names, cls.fieldtypes, strict=True):
                col = np.asarray(columns[fname])
                if ftype.startswith("float"):
                    col32 = col.astype(np.float32)
                    finite &= np.isfinite(col32)
                    cols.append(col32.astype(np.float64).tolist())
                    formats.append("%.9g")
                else:
                    cols.append(col.astype(np.int64).tolist())
                    formats.append("%d")
            template = (
                "{" + ",".join(f'"{n}":{f}' for n, f in zip(names, formats, strict=True)) + "}"
            )
            rows = list(zip(*cols, strict=True))
            if finite.all():
                datas = [(template % row).encode() for row in rows]
            else:
                datas = [
                    (template % row).encode()
                    if ok
                    else encode_fields(dict(zip(names, row, strict=True)))
                    for row, ok in zip(rows, finite.tolist(), strict=True)
                ]
            times = (np.asarray(columns["time_usec"], dtype=np.int64) * 1000).tolist()
            prepared.append((times, self._channel(name), datas))
        # Merge the tables by time (each is already in time order).
        order = sorted(
            (t, k, i) for k, (times, _c, _d) in enumerate(prepared) for i, t in enumerate(times)
        )
        add = self._writer.add_message
        for t, k, i in order:
            _times, channel, datas = prepared[k]
            self._sequence += 1
            add(channel, t, datas[i], t, self._sequence)
            self._after(t)

    def flush(self) -> None:
        """Finish the chunk in progress and flush it to the stream."""
        self._writer.flush()
        self._unflushed = False

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._writer.finish()
        if self._file is not None:
            self._file.close()

    def abandon(self) -> None:
        """Close the file without finishing it, after a write failed (a full disk): what
        reached the file reads back up to its last complete chunk."""
        if self._closed:
            return
        self._closed = True
        if self._file is not None:
            with contextlib.suppress(OSError):  # the buffered tail cannot be written either
                self._file.close()

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass
class LogRecord:
    """One message read back: its MAVLink name, log time (ns), fields and MCAP sequence
    (shared with its raw frame on RAW_TOPIC, when the log has it)."""

    name: str
    log_time_ns: int
    fields: dict[str, Any]
    sequence: int


@dataclass
class LogContents:
    """What a log holds besides its messages, and what was wrong with it.

    ``truncated``: the file was not finished (its writer was killed), so it ends after
    its last complete chunk. ``corrupt``: damaged data was found and skipped; each
    ``problems`` line says what was lost. ``bad_messages`` counts the messages skipped
    because their JSON could not be read. ``metadata`` holds the other metadata records,
    (name, data) in file order (a recording's ``segment`` and ``recorder`` records).
    """

    info: dict[str, str] = field(default_factory=dict)
    params: dict[str, float] = field(default_factory=dict)
    metadata: list[tuple[str, dict[str, str]]] = field(default_factory=list)
    truncated: bool = False
    raw_frames: int = 0
    corrupt: bool = False
    bad_messages: int = 0
    problems: list[str] = field(default_factory=list)

    def _problem(self, text: str) -> None:
        self.corrupt = True
        self.problems.append(text)


def _open(path: str | Path) -> IO[bytes]:
    try:
        return open(path, "rb")
    except FileNotFoundError:
        raise LogError(f"{path}: no such file") from None
    except OSError as exc:
        raise LogError(f"cannot read {path}: {exc.strerror}") from None


def read_log(path: str | Path) -> tuple[LogContents, list[LogRecord]]:
    """Read every message of a log, sorted by log time.

    One pass over the records in file order, so a file whose writer was killed before
    closing reads the same way as a finished one, up to its last complete chunk, and is
    reported with ``truncated=True``. Damage is skipped and reported (``corrupt``,
    ``problems``): a chunk that does not decompress or fails its CRC is lost alone and
    reading resumes at the next one (the channels it declared come back from the summary
    of a finished file, if the summary's CRC holds); a message whose JSON cannot be read
    is counted and skipped. Damage to the records between chunks (their lengths) loses the
    rest of the file. In a finished file written with a data-section CRC (this module's
    writer writes one), damage outside the chunks (metadata, channel declarations) is
    reported too; an unfinished file has no such CRC, so damage to its metadata cannot be
    told. Raises LogError for a file that is not MCAP or where no message could be read.
    """
    contents = LogContents(truncated=True)
    records: list[LogRecord] = []
    topics: dict[int, str] = {}
    # Channels declared in the summary of a finished file: used only for messages whose
    # declaration was in a lost chunk, and only if the summary's CRC holds.
    summary_topics: dict[int, str] = {}
    footer: Footer | None = None
    data_end: DataEnd | None = None
    in_summary = False
    # Messages on a channel not declared (yet): its declaration was in a lost chunk.
    orphans: list[McapMessage] = []
    started = False

    def take(record: object) -> None:
        if isinstance(record, McapMessage):
            topic = topics.get(record.channel_id)
            if topic is None:
                orphans.append(record)
            else:
                _take_message(contents, records, topic, record)
        elif isinstance(record, Channel):
            (summary_topics if in_summary else topics)[record.id] = record.topic
        elif isinstance(record, Metadata):
            if not in_summary:
                _take_metadata(contents, record.name, record.metadata)
        elif isinstance(record, DataEnd | Footer):
            contents.truncated = False

    with _open(path) as stream:
        finished = _ends_with_magic(stream)
        size = stream.seek(0, 2)
        stream.seek(0)
        # No record is longer than the file: a damaged length is damage, not a request to
        # allocate gigabytes.
        reader = StreamReader(stream, skip_magic=False, emit_chunks=True, record_size_limit=size)
        try:
            for record in reader.records:
                started = True
                if isinstance(record, DataEnd):
                    in_summary = True
                    data_end = record
                if isinstance(record, Footer):
                    footer = record
                if not isinstance(record, Chunk):
                    take(record)
                    continue
                try:
                    inner = breakup_chunk(record, validate_crc=True)
                except Exception as exc:  # zstd, CRC or framing errors: this chunk is lost
                    contents._problem(
                        f"chunk of log time {record.message_start_time / 1e9:.3f}"
                        f" to {record.message_end_time / 1e9:.3f} s lost: {_why(exc)}"
                    )
                    continue
                for item in inner:
                    take(item)
        except InvalidMagic:
            if not started:
                raise LogError(f"{path}: not an MCAP file") from None
            contents._problem("the closing magic is damaged")
        except (
            McapError,
            EOFError,
            ValueError,
            OSError,
            struct.error,
            OverflowError,
            MemoryError,
        ) as exc:
            if not records and not contents.info:
                raise LogError(f"{path}: not a readable MCAP file ({_why(exc)})") from None
            if finished:
                # A finished file has no partial record at its end: this is damage.
                contents.truncated = False
                contents._problem(f"the rest of the file is unreadable: {_why(exc)}")
            else:
                # A killed writer leaves a partial record at the end: keep what came before.
                contents.truncated = True
    if (
        footer is not None
        and data_end is not None
        and not contents.corrupt
        and not _data_intact(path, footer, data_end, size)
    ):
        # Every chunk passed its own CRC: something between them was changed.
        contents._problem(
            "the data section fails its CRC: damage outside the chunks (metadata or"
            " channel declarations may be wrong)"
        )
    if summary_topics and footer is not None:
        if _summary_intact(path, footer, size):
            for channel_id, declared in summary_topics.items():
                topics.setdefault(channel_id, declared)
        else:
            contents._problem("the summary fails its CRC: its channel declarations were not used")
    lost = 0
    for record in orphans:
        topic = topics.get(record.channel_id)
        if topic is None:
            lost += 1
        else:
            _take_message(contents, records, topic, record)
    if lost:
        contents._problem(f"{lost} messages on channels that were never declared skipped")
    if contents.bad_messages:
        contents._problem(f"{contents.bad_messages} messages with unreadable JSON skipped")
    if contents.corrupt and not records:
        raise LogError(f"{path}: no message could be read ({contents.problems[0]})")
    records.sort(key=lambda r: (r.log_time_ns, r.sequence))
    return contents, records


_MAGIC: Final = b"\x89MCAP0\r\n"
_FOOTER_OPCODE: Final = 0x02
_FOOTER_LENGTH: Final = 8 + 8 + 4  # summary start, summary offset start, summary CRC


_DATA_END_SIZE: Final = 1 + 8 + 4  # opcode, length, data section CRC


def _crc_of(path: str | Path, start: int, end: int, crc: int = 0) -> int:
    with _open(path) as stream:
        stream.seek(start)
        left = end - start
        while left > 0:
            block = stream.read(min(left, 1 << 20))
            if not block:
                break
            crc = zlib.crc32(block, crc)
            left -= len(block)
    return crc


def _data_intact(path: str | Path, footer: Footer, data_end: DataEnd, size: int) -> bool:
    """Whether the data section (magic to DataEnd) matches its CRC (or it has none)."""
    if data_end.data_section_crc == 0:
        return True
    footer_at = size - len(_MAGIC) - (1 + 8 + _FOOTER_LENGTH)
    # The summary, if any, follows the DataEnd record directly.
    end = (footer.summary_start or footer_at) - _DATA_END_SIZE
    return 0 < end <= footer_at and bool(_crc_of(path, 0, end) == data_end.data_section_crc)


def _summary_intact(path: str | Path, footer: Footer, size: int) -> bool:
    """Whether the summary section and the footer match the footer's CRC (or it has none)."""
    if footer.summary_crc == 0:
        return True
    footer_at = size - len(_MAGIC) - (1 + 8 + _FOOTER_LENGTH)
    if not 0 < footer.summary_start <= footer_at:
        return False
    crc = _crc_of(path, footer.summary_start, footer_at)
    crc = zlib.crc32(
        struct.pack(
            "<BQQQ",
            _FOOTER_OPCODE,
            _FOOTER_LENGTH,
            footer.summary_start,
            footer.summary_offset_start,
        ),
        crc,
    )
    return bool(crc == footer.summary_crc)


def _ends_with_magic(stream: IO[bytes]) -> bool:
    """Whether the file ends as a finished MCAP file does; leaves the stream at its start."""
    try:
        size = stream.seek(0, 2)
        if size < 2 * len(_MAGIC):
            return False
        stream.seek(size - len(_MAGIC))
        return stream.read(len(_MAGIC)) == _MAGIC
    finally:
        stream.seek(0)


def _why(exc: BaseException) -> str:
    return str(exc) or type(exc).__name__


def _take_message(
    contents: LogContents, records: list[LogRecord], topic: str, record: McapMessage
) -> None:
    if topic == RAW_TOPIC:
        contents.raw_frames += 1
    elif topic.startswith(TOPIC_PREFIX):
        try:
            fields = json.loads(record.data)
        except (ValueError, RecursionError):  # garbage bytes, bad UTF-8, absurd nesting
            fields = None
        if not isinstance(fields, dict):
            contents.bad_messages += 1
            return
        records.append(
            LogRecord(topic[len(TOPIC_PREFIX) :], record.log_time, fields, record.sequence)
        )


def _take_metadata(contents: LogContents, name: str, data: Mapping[str, str]) -> None:
    if name == "log":
        contents.info = dict(data)
    elif name == "params":
        params: dict[str, float] = {}
        for key, text in data.items():
            try:
                params[key] = float(text)
            except ValueError:
                contents._problem(f"parameter {key!r} has an unreadable value {text!r}")
        contents.params = params
    else:
        contents.metadata.append((name, dict(data)))


def columns(records: list[LogRecord], name: str) -> dict[str, np.ndarray]:
    """The records of message ``name`` as columns, shape (n,): float64 for the dialect's
    float fields (null becomes NaN), int64 for its integer fields, objects otherwise."""
    rows = [r.fields for r in records if r.name == name]
    if not rows:
        return {}
    cls = message_classes().get(name)
    types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True)) if cls is not None else {}
    out: dict[str, np.ndarray] = {}
    for key in rows[0]:
        values = [row.get(key) for row in rows]
        ftype = types.get(key, "")
        if ftype.startswith(("float", "double")) and "[" not in ftype:
            out[key] = np.asarray([np.nan if v is None else v for v in values], dtype=np.float64)
        elif ftype.startswith(("int", "uint")) and "[" not in ftype:
            out[key] = np.asarray(values, dtype=np.int64)
        else:
            out[key] = np.asarray(values, dtype=object)
    return out
