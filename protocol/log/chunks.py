"""MCAP files written chunk by chunk: the record level of the one log writer.

:class:`ChunkWriter` writes the header, the schemas and channels (in the data section,
before the first chunk that uses them, and again at the start of that chunk, where its
CRC guards them: a reader takes a channel's name from there, so a damaged declaration
outside the chunks is named, not believed; mcap's own writer declares them in the chunk
too), metadata, chunks and a message index after each,
and at the end the data section's CRC, the summary (schemas, channels, statistics, chunk
and metadata indexes, summary offsets) and the footer. Any MCAP reader, seeking or
streaming, reads the result, and a streaming one reads a file whose writer was killed up
to its last complete chunk.

Chunks come from message records (:meth:`ChunkWriter.add_records`: the
:class:`~protocol.log.writer.LogWriter`'s messages, a re-filtering's estimate) or are
copied byte for byte as stored (:meth:`ChunkWriter.copy_chunk`): a re-filtering keeps
every channel of the log it came from, a recovered file is the readable part of a
crashed one, and decoding and encoding every message again would cost seconds per hour
of log.
"""

from __future__ import annotations

import struct
import zlib
from collections import defaultdict
from collections.abc import Mapping
from typing import IO, Any

import numpy as np
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.records import (
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from numpy.typing import NDArray

from protocol.log.layout import (
    LIBRARY,
    MAGIC,
    OP_CHANNEL,
    OP_CHUNK,
    OP_CHUNK_INDEX,
    OP_FOOTER,
    OP_MESSAGE_INDEX,
    OP_METADATA_INDEX,
    OP_SCHEMA,
    OP_STATISTICS,
)
from protocol.log.records import ChannelRec, ChunkRec, SchemaRec

MessageIndex = dict[int, tuple[NDArray[np.int64], NDArray[np.int64]]]
"""Per channel id: the log times and record offsets (in the chunk's records) of its
messages."""


class ChunkWriter:
    """Write an MCAP file to ``stream`` from schemas, channels, metadata, copied chunks
    and message records; :meth:`finish` writes the summary and footer."""

    def __init__(self, stream: IO[bytes], *, profile: str = "") -> None:
        self._out = stream
        self._pos = 0
        self._crc = 0
        self._schemas: dict[int, SchemaRec] = {}
        self._channels: dict[int, ChannelRec] = {}
        # Declared, and not yet repeated inside a chunk (the first chunk that uses them).
        self._unchunked: set[int] = set()
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._counts: defaultdict[int, int] = defaultdict(int)
        self._start: int | None = None
        self._end = 0
        self._chunks = 0
        self._zstd = zstandard.ZstdCompressor(level=3)
        self._write(MAGIC)
        self._record(Header(profile=profile, library=LIBRARY))

    # -- low level ---------------------------------------------------------------------
    def _write(self, data: bytes | bytearray | memoryview) -> None:
        self._out.write(data)
        self._pos += len(data)
        self._crc = zlib.crc32(data, self._crc)

    def _record(self, rec: Any) -> int:
        b = RecordBuilder()
        rec.write(b)
        data = b.end()
        at = self._pos
        self._write(data)
        return len(data) if at >= 0 else 0

    # -- declarations ------------------------------------------------------------------
    def add_schema(self, s: SchemaRec) -> None:
        if s.id in self._schemas:
            return
        self._schemas[s.id] = s
        self._record(Schema(id=s.id, data=s.data, encoding=s.encoding, name=s.name))

    def add_channel(self, c: ChannelRec) -> None:
        if c.id in self._channels:
            return
        self._channels[c.id] = c
        self._unchunked.add(c.id)
        self._record(_channel(c))

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        at = self._pos
        length = self._record(Metadata(name=name, metadata=dict(data)))
        self._metadata_indexes.append(MetadataIndex(offset=at, length=length, name=name))

    @property
    def channel_ids(self) -> set[int]:
        return set(self._channels)

    @property
    def schema_ids(self) -> set[int]:
        return set(self._schemas)

    # -- chunks ------------------------------------------------------------------------
    def copy_chunk(self, chunk: ChunkRec) -> None:
        """Copy a chunk as stored (it must have decompressed: its records index it)."""
        assert chunk.records is not None
        index = _index(chunk.records)
        if index is None:
            return
        self._chunk(chunk.raw, chunk.records.shape[0], index, _compression(chunk.raw))

    def add_records(
        self, records: bytes | bytearray | NDArray[np.uint8], index: MessageIndex | None = None
    ) -> None:
        """Write message records (opcode, length, body each; channels declared) as one
        zstd chunk with its message index (found in the records when not given)."""
        data = records.tobytes() if isinstance(records, np.ndarray) else bytes(records)
        if not data:
            return
        if index is None:
            index = _index(np.frombuffer(data, dtype=np.uint8))
        if index is None:
            raise ValueError("message records that do not parse")
        prefix = self._declarations([cid for cid in index if cid in self._unchunked])
        if prefix:
            data = prefix + data
            index = {cid: (t, o + len(prefix)) for cid, (t, o) in index.items()}
        times = np.concatenate([t for t, _o in index.values()])
        compressed = self._zstd.compress(data)
        body = bytearray()
        body += struct.pack(
            "<QQQI", int(times.min()), int(times.max()), len(data), zlib.crc32(data)
        )
        body += struct.pack("<I", 4) + b"zstd"
        body += struct.pack("<Q", len(compressed)) + compressed
        raw = struct.pack("<BQ", OP_CHUNK, len(body)) + bytes(body)
        self._chunk(raw, len(data), index, "zstd")

    def _declarations(self, channel_ids: list[int]) -> bytes:
        """The schema and channel records of ``channel_ids``, to open the chunk that
        first holds their messages (each schema once per chunk)."""
        b = RecordBuilder()
        schemas: set[int] = set()
        for cid in sorted(channel_ids):
            c = self._channels[cid]
            s = self._schemas.get(c.schema_id)
            if s is not None and s.id not in schemas:
                schemas.add(s.id)
                Schema(id=s.id, data=s.data, encoding=s.encoding, name=s.name).write(b)
            _channel(c).write(b)
            self._unchunked.discard(cid)
        return bytes(b.end())

    def _chunk(
        self,
        raw: bytes,
        uncompressed: int,
        index: MessageIndex,
        compression: str,
    ) -> None:
        start = self._pos
        self._write(raw)
        index_start = self._pos
        offsets: dict[int, int] = {}
        t0, t1 = None, 0
        for cid, (times, offs) in index.items():
            offsets[cid] = self._pos
            pairs = np.empty((times.shape[0], 2), dtype="<u8")
            pairs[:, 0] = times
            pairs[:, 1] = offs
            body = struct.pack("<HI", cid, pairs.nbytes) + pairs.tobytes()
            self._write(struct.pack("<BQ", OP_MESSAGE_INDEX, len(body)) + body)
            self._counts[cid] += int(times.shape[0])
            lo, hi = int(times.min()), int(times.max())
            t0 = lo if t0 is None else min(t0, lo)
            t1 = max(t1, hi)
        if t0 is None:
            t0 = 0
        self._start = t0 if self._start is None else min(self._start, t0)
        self._end = max(self._end, t1)
        self._chunks += 1
        comp_size = _compressed_size(raw)
        self._chunk_indexes.append(
            ChunkIndex(
                chunk_length=len(raw),
                chunk_start_offset=start,
                compression=compression,
                compressed_size=comp_size,
                message_end_time=t1,
                message_index_length=self._pos - index_start,
                message_index_offsets=offsets,
                message_start_time=t0,
                uncompressed_size=uncompressed,
            )
        )

    # -- the end -------------------------------------------------------------------------
    def flush(self) -> None:
        """Flush what was written to the stream (chunks are written whole when added)."""
        self._out.flush()

    def finish(self) -> None:
        """Write the data end (with the data section's CRC), the summary and the footer."""
        self._record(DataEnd(data_section_crc=self._crc))
        summary_start = self._pos
        b = RecordBuilder()
        groups: list[tuple[int, int, int]] = []

        def group(opcode: int, records: list[Any]) -> None:
            at = b.count
            for r in records:
                r.write(b)
            groups.append((opcode, summary_start + at, b.count - at))

        group(
            OP_SCHEMA,
            [
                Schema(id=s.id, data=s.data, encoding=s.encoding, name=s.name)
                for s in self._schemas.values()
            ],
        )
        group(OP_CHANNEL, [_channel(c) for c in self._channels.values()])
        group(
            OP_STATISTICS,
            [
                Statistics(
                    attachment_count=0,
                    channel_count=len(self._channels),
                    channel_message_counts=dict(self._counts),
                    chunk_count=self._chunks,
                    message_count=sum(self._counts.values()),
                    message_end_time=self._end,
                    message_start_time=self._start or 0,
                    metadata_count=len(self._metadata_indexes),
                    schema_count=len(self._schemas),
                )
            ],
        )
        group(OP_CHUNK_INDEX, list(self._chunk_indexes))
        group(OP_METADATA_INDEX, list(self._metadata_indexes))
        offsets_start = summary_start + b.count
        for opcode, start, length in groups:
            SummaryOffset(group_opcode=opcode, group_start=start, group_length=length).write(b)
        summary = b.end()
        crc = zlib.crc32(summary)
        crc = zlib.crc32(struct.pack("<BQQQ", OP_FOOTER, 20, summary_start, offsets_start), crc)
        self._write(summary)
        self._record(
            Footer(summary_start=summary_start, summary_offset_start=offsets_start, summary_crc=crc)
        )
        self._write(MAGIC)


def _channel(c: ChannelRec) -> Channel:
    return Channel(
        id=c.id,
        topic=c.topic,
        message_encoding=c.message_encoding,
        metadata=dict(c.metadata),
        schema_id=c.schema_id,
    )


def _index(buf: NDArray[np.uint8]) -> MessageIndex | None:
    """Per channel: log times and record offsets of the messages in a chunk's records."""
    from protocol.log import jsoncols as jc  # numba: only for records not indexed yet

    found = jc.record_index(buf)
    if found is None:
        return None
    _ops, starts, _lens, chans = found
    is_msg = chans >= 0
    ms = starts[is_msg]
    mc = chans[is_msg]
    times = np.empty(ms.shape[0], dtype=np.int64)
    seqs = np.empty(ms.shape[0], dtype=np.int64)
    jc.message_headers(buf, ms, times, seqs)
    out = {}
    for cid in np.unique(mc).tolist():
        sel = mc == cid
        out[int(cid)] = (times[sel], ms[sel] - 9)
    return out


def _compression(raw: bytes) -> str:
    (n,) = struct.unpack_from("<I", raw, 9 + 28)
    return raw[9 + 32 : 9 + 32 + n].decode()


def _compressed_size(raw: bytes) -> int:
    (n,) = struct.unpack_from("<I", raw, 9 + 28)
    (size,) = struct.unpack_from("<Q", raw, 9 + 32 + n)
    return int(size)


def chunk_channels(buf: NDArray[np.uint8] | None) -> set[int]:
    """The channel ids of the messages in a chunk's records."""
    if buf is None:
        return set()
    index = _index(buf)
    return set(index) if index else set()
