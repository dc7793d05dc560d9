"""MCAP files at the level of records: a streaming walk that survives damage.

This is the one record layer of the log reader (:mod:`protocol.log.reader` builds on it)
and of the chunk-copying writer (:mod:`protocol.log.chunks`).

:func:`scan` reads an MCAP file front to back, one top-level record at a time, and
yields what the analysis needs: schemas, channels, metadata, chunks (the record exactly
as stored, for verbatim copying, and its decompressed records), and messages stored
outside chunks. Memory holds one chunk at a time. It never seeks except to read the
summary of a finished file first (its channels and message counts, so columns can be
allocated once).

A file whose writer was killed ends inside a record: the walk stops there and reports
``truncated``. A chunk that does not decompress, fails its CRC, or holds more than
MAX_CHUNK_BYTES (64 MiB) decompressed is reported and skipped (decompression stops at
the limit, whatever the chunk declares); reading goes on at the next record. Damaged
record lengths lose the rest of the file (reported).
"""

from __future__ import annotations

import io
import struct
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import IO

import numpy as np
from numpy.typing import NDArray

from protocol.errors import LogError
from protocol.log.layout import (
    FOOTER_LEN,
    MAGIC,
    MAX_CHUNK_BYTES,
    OP_CHANNEL,
    OP_CHUNK,
    OP_DATA_END,
    OP_FOOTER,
    OP_MESSAGE,
    OP_MESSAGE_INDEX,
    OP_METADATA,
    OP_SCHEMA,
    OP_STATISTICS,
)


@dataclass(frozen=True)
class SchemaRec:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass(frozen=True)
class ChannelRec:
    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str]


@dataclass
class ChunkRec:
    """One chunk: ``raw`` is the whole record as stored (opcode and length included);
    ``records`` its decompressed records (None when it could not be read: ``error``)."""

    start_ns: int
    end_ns: int
    raw: bytes
    records: NDArray[np.uint8] | None
    error: str = ""


@dataclass(frozen=True)
class MetadataRec:
    name: str
    data: dict[str, str]


@dataclass(frozen=True)
class MessageRec:
    """A message record stored outside any chunk (its body: header and data)."""

    channel_id: int
    body: bytes


@dataclass
class Summary:
    """What the summary of a finished file says (empty for an unfinished one)."""

    schemas: dict[int, SchemaRec] = field(default_factory=dict)
    channels: dict[int, ChannelRec] = field(default_factory=dict)
    message_counts: dict[int, int] = field(default_factory=dict)


@dataclass
class ScanState:
    """How the walk ended: ``finished`` (DataEnd or Footer reached), ``truncated`` (the
    file ends inside a record), ``problems`` (damage found and skipped).
    ``chunk_damage`` is set by whoever finds damage inside a chunk that decompressed
    (its records), so that the data section's CRC, which that damage breaks too, is not
    reported as damage outside the chunks."""

    size: int = 0
    finished: bool = False
    truncated: bool = False
    problems: list[str] = field(default_factory=list)
    chunk_damage: bool = False


Record = SchemaRec | ChannelRec | ChunkRec | MetadataRec | MessageRec


class _Body:
    """A little-endian reader over one record body."""

    def __init__(self, data: bytes) -> None:
        self.data = data
        self.at = 0

    def take(self, n: int) -> bytes:
        if n < 0 or self.at + n > len(self.data):
            raise ValueError("record shorter than its fields")
        out = self.data[self.at : self.at + n]
        self.at += n
        return out

    def u16(self) -> int:
        return int.from_bytes(self.take(2), "little")

    def u32(self) -> int:
        return int.from_bytes(self.take(4), "little")

    def u64(self) -> int:
        return int.from_bytes(self.take(8), "little")

    def string(self) -> str:
        return self.take(self.u32()).decode("utf-8")

    def string_map(self) -> dict[str, str]:
        end = self.at + self.u32()
        out: dict[str, str] = {}
        while self.at < end:
            key = self.string()
            out[key] = self.string()
        return out


def parse_schema(body: bytes) -> SchemaRec:
    b = _Body(body)
    sid = b.u16()
    name = b.string()
    encoding = b.string()
    data = b.take(b.u32())
    return SchemaRec(sid, name, encoding, data)


def parse_channel(body: bytes) -> ChannelRec:
    b = _Body(body)
    cid = b.u16()
    sid = b.u16()
    topic = b.string()
    encoding = b.string()
    return ChannelRec(cid, sid, topic, encoding, b.string_map())


def parse_metadata(body: bytes) -> MetadataRec:
    b = _Body(body)
    name = b.string()
    return MetadataRec(name, b.string_map())


def _statistics_counts(body: bytes) -> dict[int, int]:
    b = _Body(body)
    b.take(8 + 2 + 4 + 4 + 4 + 4 + 8 + 8)
    end = b.at + b.u32()
    counts: dict[int, int] = {}
    while b.at < end:
        cid = b.u16()
        counts[cid] = b.u64()
    return counts


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    """The chunk's records, never more than ``size + 1`` bytes of them (``size`` is at
    most MAX_CHUNK_BYTES): a frame that claims more, or lies, cannot allocate beyond."""
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard

        with zstandard.ZstdDecompressor().stream_reader(
            io.BytesIO(data), read_across_frames=True
        ) as reader:
            return _read_bounded(reader, size + 1)
    if compression == "lz4":
        try:
            import lz4.frame  # type: ignore[import-untyped, import-not-found, unused-ignore]
        except ImportError:
            raise ValueError("lz4 compression needs the lz4 package") from None
        return bytes(lz4.frame.LZ4FrameDecompressor().decompress(data, max_length=size + 1))
    raise ValueError(f"unknown compression {compression!r}")


def _read_bounded(reader: IO[bytes], limit: int) -> bytes:
    out = bytearray()
    while len(out) < limit:
        block = reader.read(min(limit - len(out), 1 << 20))
        if not block:
            break
        out += block
    return bytes(out)


def open_chunk(raw: bytes) -> ChunkRec:
    """Decompress and check one chunk record (``raw``: opcode, length and body)."""
    b = _Body(raw[9:])
    start, end = b.u64(), b.u64()
    size, crc = b.u64(), b.u32()
    compression = b.string()
    data = b.take(b.u64())
    try:
        if size > MAX_CHUNK_BYTES:
            raise ValueError(
                f"it declares {size} bytes decompressed, beyond the limit of"
                f" {MAX_CHUNK_BYTES // (1 << 20)} MiB a chunk"
            )
        records = _decompress(compression, data, size)
        if len(records) > size:
            raise ValueError(
                f"it decompresses beyond the {size} bytes it declares"
                f" (the limit is {MAX_CHUNK_BYTES // (1 << 20)} MiB a chunk)"
            )
        if len(records) != size:
            raise ValueError(f"{len(records)} bytes where {size} were declared")
        calculated = zlib.crc32(records) if crc != 0 else 0
        if calculated != crc:
            raise ValueError(
                f"crc validation failed in Chunk, expected: {crc}, calculated: {calculated}"
            )
    except Exception as exc:  # zstd's own errors have no common root worth naming
        why = str(exc) or type(exc).__name__
        return ChunkRec(start, end, raw, None, why)
    return ChunkRec(start, end, raw, np.frombuffer(records, dtype=np.uint8))


def read_summary(stream: IO[bytes], size: int) -> Summary | None:
    """The summary section of a finished file (None when the file has no valid footer)."""
    footer_at = size - len(MAGIC) - FOOTER_LEN
    if footer_at < len(MAGIC):
        return None
    stream.seek(footer_at)
    footer = stream.read(FOOTER_LEN + len(MAGIC))
    if footer[-len(MAGIC) :] != MAGIC or footer[0] != OP_FOOTER:
        return None
    summary_start = int.from_bytes(footer[9:17], "little")
    out = Summary()
    if summary_start == 0 or not (0 < summary_start < footer_at):
        return out
    stream.seek(summary_start)
    data = stream.read(footer_at - summary_start)
    at = 0
    try:
        while at + 9 <= len(data):
            op = data[at]
            (ln,) = struct.unpack_from("<Q", data, at + 1)
            body = data[at + 9 : at + 9 + ln]
            at += 9 + ln
            if op == OP_SCHEMA:
                s = parse_schema(body)
                out.schemas[s.id] = s
            elif op == OP_CHANNEL:
                c = parse_channel(body)
                out.channels[c.id] = c
            elif op == OP_STATISTICS:
                out.message_counts = _statistics_counts(body)
    except (ValueError, UnicodeDecodeError):
        return None
    return out


def _data_end_at(stream: IO[bytes], size: int) -> int | None:
    """Where a finished file's DataEnd record starts, from its footer (None when the
    footer is unreadable)."""
    footer_at = size - len(MAGIC) - FOOTER_LEN
    if footer_at < len(MAGIC):
        return None
    stream.seek(footer_at)
    footer = stream.read(FOOTER_LEN)
    if len(footer) != FOOTER_LEN or footer[0] != OP_FOOTER:
        return None
    summary_start = int.from_bytes(footer[9:17], "little")
    end = (summary_start if summary_start else footer_at) - 13  # DataEnd: 9 + 4 bytes
    return end if len(MAGIC) <= end < footer_at else None


def file_size(stream: IO[bytes]) -> int:
    size = stream.seek(0, io.SEEK_END)
    stream.seek(0)
    return size


def scan(
    stream: IO[bytes],
    state: ScanState,
    *,
    where: str = "log",
    progress: Callable[[int], None] | None = None,
) -> Iterator[Record]:
    """Walk the records of the MCAP file on ``stream`` (seekable, at any position).

    Yields schemas, channels, metadata, chunks and unchunked messages in file order;
    fills ``state``. ``progress(bytes_read)`` is called after each record. Raises
    LogError when the file is not MCAP.
    """
    state.size = file_size(stream)
    if stream.read(len(MAGIC)) != MAGIC:
        raise LogError(f"{where}: not an MCAP file")
    pos = len(MAGIC)
    # The data section's CRC (in DataEnd) covers what no chunk CRC does: the records
    # outside the chunks and the chunks' own headers (a zeroed header reads as an empty
    # chunk).
    crc = zlib.crc32(MAGIC)
    finished_file = False
    data_end_at: int | None = None
    if state.size >= 2 * len(MAGIC):
        stream.seek(state.size - len(MAGIC))
        finished_file = stream.read(len(MAGIC)) == MAGIC
        data_end_at = _data_end_at(stream, state.size) if finished_file else None
        stream.seek(pos)
    footer_at = state.size - len(MAGIC) - FOOTER_LEN
    while True:
        head = stream.read(9)
        if len(head) == 0:
            state.truncated = not state.finished
            return
        if len(head) < 9:
            if head == MAGIC[: len(head)] and state.finished:
                return
            state.truncated = True
            return
        op = head[0]
        (ln,) = struct.unpack_from("<Q", head, 1)
        if op in (OP_DATA_END, OP_FOOTER):
            # Where the data section can end: a chunk's opcode with one bit flipped
            # (0x06 -> 0x02) reads as a footer, and must not end the walk in silence.
            if op == OP_FOOTER and ln == FOOTER_LEN - 9 and pos == footer_at:
                state.finished = True
                return
            if op == OP_DATA_END and ln == 4 and data_end_at in (None, pos):
                state.finished = True
                expected = int.from_bytes(stream.read(4), "little")
                # A lost chunk breaks this CRC too: it only tells something more when
                # every chunk read well.
                if expected not in (0, crc) and not state.problems and not state.chunk_damage:
                    state.problems.append(
                        "the data section fails its CRC: damage outside the chunks"
                        " (metadata or channel declarations may be wrong)"
                    )
                return
            state.problems.append(
                f"damaged record at byte {pos} skipped: an end record where the data goes on"
            )
        if ln > state.size - pos - 9:
            if finished_file:
                state.problems.append(
                    f"damaged record at byte {pos}: the rest of the file is unreadable"
                )
            else:
                state.truncated = True
            return
        if op in (OP_MESSAGE_INDEX, OP_STATISTICS) or op not in (
            OP_SCHEMA,
            OP_CHANNEL,
            OP_CHUNK,
            OP_METADATA,
            OP_MESSAGE,
        ):
            crc = zlib.crc32(stream.read(ln), zlib.crc32(head, crc))
            pos += 9 + ln
            continue
        body = stream.read(ln)
        crc = zlib.crc32(body, zlib.crc32(head, crc))
        pos += 9 + ln
        try:
            if op == OP_CHUNK:
                chunk = open_chunk(head + body)
                if chunk.error:
                    state.problems.append(
                        f"chunk of log time {chunk.start_ns / 1e9:.3f} to"
                        f" {chunk.end_ns / 1e9:.3f} s lost: {chunk.error}"
                    )
                yield chunk
            elif op == OP_SCHEMA:
                yield parse_schema(body)
            elif op == OP_CHANNEL:
                yield parse_channel(body)
            elif op == OP_METADATA:
                yield parse_metadata(body)
            elif op == OP_MESSAGE and len(body) >= 22:
                yield MessageRec(int.from_bytes(body[:2], "little"), body)
        except (ValueError, UnicodeDecodeError) as exc:
            state.problems.append(f"damaged record at byte {pos - 9 - ln} skipped: {exc}")
        if progress is not None:
            progress(pos)
