"""The one writer of the log layout (:mod:`protocol.log.layout`): decoded MAVLink
messages, their raw frames, metadata and whole columns into an MCAP file.

Messages are gathered as MCAP message records into the chunk in progress, which is
written (zstd, with its message index) by :class:`~protocol.log.chunks.ChunkWriter` when
it holds a second of log time or a megabyte, or when flushed."""

from __future__ import annotations

import base64
import contextlib
import json
import struct
from collections.abc import Mapping
from pathlib import Path
from typing import IO, Any, Final

import numpy as np

from protocol.errors import LogError
from protocol.log.chunks import ChunkWriter
from protocol.log.layout import (
    FLUSH_INTERVAL_NS,
    MESSAGE_HEAD,
    OP_MESSAGE,
    RAW_SCHEMA,
    RAW_TOPIC,
    encode_fields,
    json_schema,
    topic_of,
)
from protocol.log.records import ChannelRec, SchemaRec
from protocol.messages import DIALECT_NAME, Message, message_classes

#: A chunk is written once its records reach this size (mcap's own writer's default).
CHUNK_SIZE: Final = 1024 * 1024
_HEAD: Final = struct.Struct("<BQHIQQ")  # opcode, length, channel, sequence, times


class _Chunk:
    """The message records of the chunk in progress and their index."""

    def __init__(self) -> None:
        self.records = bytearray()
        self.times: dict[int, list[int]] = {}
        self.offsets: dict[int, list[int]] = {}

    def clear(self) -> None:
        self.records = bytearray()
        self.times.clear()
        self.offsets.clear()

    def add(self, channel: int, log_time_ns: int, data: bytes, sequence: int) -> None:
        self.times.setdefault(channel, []).append(log_time_ns)
        self.offsets.setdefault(channel, []).append(len(self.records))
        self.records += _HEAD.pack(
            OP_MESSAGE, MESSAGE_HEAD + len(data), channel, sequence, log_time_ns, log_time_ns
        )
        self.records += data

    def write_to(self, out: ChunkWriter) -> None:
        if not self.records:
            return
        index = {
            channel: (
                np.asarray(times, dtype=np.int64),
                np.asarray(self.offsets[channel], dtype=np.int64),
            )
            for channel, times in self.times.items()
        }
        out.add_records(self.records, index)
        self.clear()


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
        self._writer = ChunkWriter(stream)
        self._chunk = _Chunk()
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
            schema = self._declare(name, json_schema(cls))
            channel = len(self._writer.channel_ids) + 1
            self._writer.add_channel(
                ChannelRec(
                    channel,
                    schema,
                    topic_of(name),
                    "json",
                    {"msgid": str(cls.id), "dialect": DIALECT_NAME},
                )
            )
            self._channels[name] = channel
        return channel

    def _raw(self) -> int:
        if self._raw_channel is None:
            schema = self._declare("RawFrame", RAW_SCHEMA)
            self._raw_channel = len(self._writer.channel_ids) + 1
            self._writer.add_channel(ChannelRec(self._raw_channel, schema, RAW_TOPIC, "json", {}))
        return self._raw_channel

    def _declare(self, name: str, schema: Mapping[str, Any]) -> int:
        sid = len(self._writer.schema_ids) + 1
        self._writer.add_schema(SchemaRec(sid, name, "jsonschema", json.dumps(schema).encode()))
        return sid

    def _add(self, channel: int, log_time_ns: int, data: bytes) -> None:
        self._chunk.add(channel, log_time_ns, data, self._sequence & 0xFFFFFFFF)

    def _after(self, log_time_ns: int) -> None:
        self.messages_written += 1
        self._unflushed = True
        if len(self._chunk.records) > CHUNK_SIZE:
            self._chunk.write_to(self._writer)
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
            self._add(self._raw(), log_time_ns, encode_fields(frame))
        data = {k: v for k, v in fields.items() if k != "mavpackettype"}
        self._add(channel, log_time_ns, encode_fields(data))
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
        for t, k, i in order:
            _times, channel, datas = prepared[k]
            self._sequence += 1
            self._add(channel, t, datas[i])
            self._after(t)

    def flush(self) -> None:
        """Finish the chunk in progress and flush it to the stream."""
        self._chunk.write_to(self._writer)
        self._writer.flush()
        self._unflushed = False

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._chunk.write_to(self._writer)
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
