"""The one log reader: an MCAP log of the project's layout as columns per message type.

Every consumer of a log goes through it: the ``log`` commands, ``log view`` and ``log
compare --rerun``, the demo, the tests. :func:`read_log` streams a log (the robot's
on-board log, a ground-station recording, an imported tlog, a re-filtered log) into a
:class:`Log`: per message type a :class:`Table` of numpy columns named as the dialect's
fields, with each message's ``log_time_ns`` (receive time in a recording, robot time in
an on-board log) and its robot time (:mod:`protocol.log.robot_time`). Only the
message types asked for are decoded; the chunks are decompressed one at a time and
parsed by compiled code straight into columns allocated once (from the file's own
message counts when it is finished), so the log is never held twice.

A crashed file reads up to its last whole chunk (``truncated``); damaged chunks are
skipped and each loss is a line of ``problems``.

Channel declarations: the project's writer declares each channel and its schema outside
the chunks (where no CRC guards them) and again at the start of the chunk that first
holds its messages (under the chunk's CRC). A declaration read in a chunk is the one in
force; one outside that disagrees with it is named as damage and not believed. A
channel declared only outside (a log written before the writer repeated them, or
another writer's) is checked against the dialect before its messages are read: a
``/mavlink/NAME`` topic whose schema is not named NAME, whose ``msgid`` is not NAME's,
or whose encoding is not JSON, a raw-frame schema on another topic, is damage, named,
and its messages are skipped, never read under a name they do not have.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Collection, Generator, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Final, TypeVar, overload

import numpy as np
from numpy.typing import NDArray

from protocol.errors import LogDataError, LogError
from protocol.log.layout import (
    OP_CHANNEL,
    OP_MESSAGE,
    OP_SCHEMA,
    RAW_SCHEMA,
    RAW_TOPIC,
    TOPIC_PREFIX,
    Clock,
)
from protocol.log.records import (
    ChannelRec,
    ChunkRec,
    MessageRec,
    MetadataRec,
    ScanState,
    SchemaRec,
    file_size,
    parse_channel,
    parse_schema,
    read_summary,
    scan,
)
from protocol.log.robot_time import robot_times
from protocol.log.table import Table, Telemetry
from protocol.messages import message_classes

Progress = Callable[[int, int], None]
"""progress(bytes_done, bytes_total)."""

Wanted = Collection[str] | Mapping[str, Collection[str] | None] | None
"""Message types to decode: names, or name -> the fields to keep (None: all of them)."""

#: Tables whose rows carry strings; decoded the slow way (they are rare).
_TEXT_TABLES: Final = ("STATUSTEXT", "PARAM_VALUE")


@dataclass(frozen=True)
class ParamChange:
    """A PARAM_VALUE in the log: the value in force from then on."""

    log_time_ns: int
    sequence: int
    name: str
    value: float


@dataclass(frozen=True)
class Text:
    """A STATUSTEXT (chunks of one id joined)."""

    log_time_ns: int
    severity: int
    text: str


@dataclass(frozen=True)
class ChannelInfo:
    topic: str
    name: str
    message_encoding: str
    count: int


@dataclass
class Log:
    """A loaded log. ``info`` is the ``log`` metadata (source, clock, scenario ...),
    ``params`` the parameters in force at the start, ``tables`` the decoded message
    types by name, ``metadata`` the other metadata records, (name, data) in file order
    (a recording's ``segment`` and ``recorder`` records).

    Damage: ``truncated`` says the file was not finished (its writer was killed), so it
    ends after its last complete chunk; each line of ``problems`` says what damaged data
    was found and skipped (``corrupt``); ``bad_messages`` counts the messages skipped
    because their JSON could not be read.
    """

    #: What :meth:`table` raises for a message type the log does not have.
    missing_error: ClassVar[type[Exception]] = LogDataError

    path: str
    info: dict[str, str]
    params: dict[str, float]
    tables: dict[str, Table]
    channels: list[ChannelInfo]
    param_changes: list[ParamChange] = field(default_factory=list)
    texts: list[Text] = field(default_factory=list)
    raw_frames: int = 0
    truncated: bool = False
    problems: list[str] = field(default_factory=list)
    bad_messages: int = 0
    size_bytes: int = 0
    max_channel_id: int = 0
    max_schema_id: int = 0
    metadata: list[tuple[str, dict[str, str]]] = field(default_factory=list)

    @property
    def corrupt(self) -> bool:
        """Whether damaged data was found (and skipped): see ``problems``."""
        return bool(self.problems)

    @property
    def clock(self) -> Clock:
        """``boot`` (log time is robot time) or ``unix`` (receive time)."""
        return "unix" if self.info.get("clock") == "unix" else "boot"

    @property
    def source(self) -> str:
        return self.info.get("source", "unknown")

    def table(self, name: str) -> Table:
        """The table of message ``name``; raises :attr:`missing_error` naming what the log
        has when it has none."""
        t = self.tables.get(name)
        if t is None or len(t) == 0:
            have = ", ".join(sorted(n for n, v in self.tables.items() if len(v))) or "nothing"
            raise self.missing_error(f"{self.path}: no {name} messages in the log (it has {have})")
        return t

    def counts(self) -> dict[str, int]:
        """Messages per type in the whole log, decoded or not."""
        out: dict[str, int] = {}
        for ch in self.channels:
            if ch.topic.startswith(TOPIC_PREFIX) and ch.count:
                out[ch.name] = out.get(ch.name, 0) + ch.count
        return out

    def telemetry(self) -> Telemetry:
        """Message name -> field -> column: the shape the simulator's runs have, so the
        metrics and figures take a log and a run alike."""
        return {name: t.columns for name, t in self.tables.items() if len(t)}

    def params_at(self, log_time_ns: int | None = None) -> dict[str, float]:
        """The parameters in force at ``log_time_ns`` (None: at the end of the log)."""
        out = dict(self.params)
        for change in self.param_changes:
            if log_time_ns is not None and change.log_time_ns > log_time_ns:
                break
            out[change.name] = change.value
        return out


# ---------------------------------------------------------------- decoding sinks
@dataclass
class _Fields:
    names: list[str]
    kinds: NDArray[np.int64]  # jc.K_*
    fast: bool  # every field a numeric scalar


def _dialect_fields(name: str) -> _Fields | None:
    from protocol.log import jsoncols as jc  # numba: imported when first decoding

    cls = message_classes().get(name)
    if cls is None:
        return None
    names: list[str] = []
    kinds: list[int] = []
    fast = name not in _TEXT_TABLES
    # pymavlink keeps array lengths apart from the types, in wire order.
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    for fname, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        names.append(fname)
        if lengths.get(fname, 0) or "[" in ftype or ftype.startswith("char"):
            fast = False
            kinds.append(jc.K_FLOAT64)
        elif ftype.startswith("float"):
            kinds.append(jc.K_FLOAT32)
        elif ftype.startswith("double"):
            kinds.append(jc.K_FLOAT64)
        else:
            kinds.append(jc.K_INT)
    return _Fields(names, np.asarray(kinds, dtype=np.int64), fast)


def _schema_fields(schema: SchemaRec | None) -> _Fields | None:
    """Fields of a JSON-schema channel that is not a MAVLink message (a re-filtering)."""
    from protocol.log import jsoncols as jc  # numba: imported when first decoding

    if schema is None or schema.encoding != "jsonschema":
        return None
    try:
        props = json.loads(schema.data).get("properties", {})
    except (ValueError, AttributeError):
        return None
    names, kinds, fast = [], [], True
    for fname, spec in props.items():
        types = spec.get("type", "") if isinstance(spec, dict) else ""
        types = types if isinstance(types, list) else [types]
        names.append(fname)
        desc = str(spec.get("description", "")) if isinstance(spec, dict) else ""
        if "integer" in types:
            kinds.append(jc.K_INT)
        elif "number" in types:
            # The project's schemas name the MAVLink type first: "float, unit rad ...".
            kinds.append(jc.K_FLOAT32 if desc.startswith("float") else jc.K_FLOAT64)
        else:
            kinds.append(jc.K_FLOAT64)
            fast = False
    return _Fields(names, np.asarray(kinds, dtype=np.int64), fast)


class _FastSink:
    """Columns of one message type, grown by doubling (or allocated once, exactly)."""

    def __init__(self, name: str, topic: str, f: _Fields, capacity: int) -> None:
        from protocol.log import jsoncols as jc  # numba: imported when first decoding

        self.name, self.topic, self.f = name, topic, f
        enc = [n.encode() for n in f.names]
        self.keys = np.frombuffer(b"".join(enc) or b"\0", dtype=np.uint8).copy()
        self.koff = np.cumsum([0, *[len(e) for e in enc]]).astype(np.int64)
        is_int = f.kinds == jc.K_INT
        self.slot = np.where(is_int, np.cumsum(is_int) - 1, np.cumsum(~is_int) - 1)
        self.n_int = int(is_int.sum())
        self.n_float = len(f.names) - self.n_int
        self.n = 0
        self.fcols: NDArray[np.float64] = np.empty((0, 0))
        self.icols: NDArray[np.int64] = np.empty((0, 0), dtype=np.int64)
        self.log_time: NDArray[np.int64] = np.empty(0, dtype=np.int64)
        self.sequence: NDArray[np.int64] = np.empty(0, dtype=np.int64)
        self.cap = 0
        self._alloc(max(16, capacity))
        self.seen = np.zeros(len(f.names), dtype=np.int64)
        self.slow_rows: list[tuple[int, bytes]] = []

    def _alloc(self, cap: int) -> None:
        old = self.fcols if self.cap else None
        fcols = np.empty((self.n_float, cap))
        icols = np.empty((self.n_int, cap), dtype=np.int64)
        lt = np.empty(cap, dtype=np.int64)
        sq = np.empty(cap, dtype=np.int64)
        if old is not None:
            n = self.n
            fcols[:, :n] = self.fcols[:, :n]
            icols[:, :n] = self.icols[:, :n]
            lt[:n] = self.log_time[:n]
            sq[:n] = self.sequence[:n]
        self.fcols, self.icols, self.log_time, self.sequence = fcols, icols, lt, sq
        self.cap = cap

    def add(
        self, buf: NDArray[np.uint8], starts: NDArray[np.int64], lens: NDArray[np.int64]
    ) -> None:
        from protocol.log import jsoncols as jc  # numba: imported when first decoding

        m = starts.shape[0]
        if self.n + m > self.cap:
            self._alloc(max(2 * self.cap, self.n + m))
        bad = np.zeros(m, dtype=np.bool_)
        nbad = jc.decode_flat(
            buf,
            starts,
            lens,
            self.keys,
            self.koff,
            self.f.kinds,
            self.slot,
            self.fcols,
            self.icols,
            self.log_time,
            self.sequence,
            bad,
            self.seen,
            self.n,
        )
        if nbad:
            for k in np.flatnonzero(bad):
                s, ln = int(starts[k]), int(lens[k])
                self.slow_rows.append((self.n + int(k), bytes(buf[s + 22 : s + ln])))
        self.n += m

    def table(self) -> tuple[Table, int]:
        """The finished table and the number of messages that could not be read."""
        from protocol.log import jsoncols as jc  # numba: imported when first decoding

        n = self.n
        keep = np.ones(n, dtype=np.bool_)
        lost = 0
        for row, data in self.slow_rows:
            fields = _json_fields(data)
            if fields is None:
                keep[row] = False
                lost += 1
                continue
            for j, fname in enumerate(self.f.names):
                if fname in fields:
                    self.seen[j] += 1
                v = fields.get(fname)
                if self.f.kinds[j] == jc.K_INT:
                    self.icols[self.slot[j], row] = int(v) if isinstance(v, int | float) else 0
                else:
                    fv = float(v) if isinstance(v, int | float) else math.nan
                    if self.f.kinds[j] == jc.K_FLOAT32:
                        fv = float(np.float32(fv))
                    self.fcols[self.slot[j], row] = fv
        cols: dict[str, NDArray[Any]] = {}
        for j, fname in enumerate(self.f.names):
            if n and not self.seen[j]:
                continue  # in no message: not a column (another dialect version's log)
            src = self.icols if self.f.kinds[j] == jc.K_INT else self.fcols
            cols[fname] = src[self.slot[j], :n]
        table = Table(self.name, cols, self.log_time[:n], self.sequence[:n], topic=self.topic)
        if lost:
            table = table.take(keep)
        return table, lost


class _SlowSink:
    """Rows decoded one ``json.loads`` at a time (strings, arrays: rare messages)."""

    def __init__(self, name: str, topic: str, f: _Fields | None) -> None:
        self.name, self.topic, self.f = name, topic, f
        self.rows: list[dict[str, Any]] = []
        self.log_time: list[int] = []
        self.sequence: list[int] = []
        self.lost = 0

    def add_body(self, body: bytes | memoryview) -> None:
        fields = _json_fields(bytes(body[22:]))
        if fields is None:
            self.lost += 1
            return
        self.rows.append(fields)
        self.sequence.append(int.from_bytes(body[2:6], "little"))
        self.log_time.append(int.from_bytes(body[6:14], "little"))

    def add(
        self, buf: NDArray[np.uint8], starts: NDArray[np.int64], lens: NDArray[np.int64]
    ) -> None:
        for s, ln in zip(starts.tolist(), lens.tolist(), strict=True):
            self.add_body(buf[s : s + ln].tobytes())

    def table(self) -> tuple[Table, int]:
        from protocol.log import jsoncols as jc  # numba: imported when first decoding

        names = self.f.names if self.f is not None else list(self.rows[0] if self.rows else {})
        kinds = dict(zip(names, self.f.kinds.tolist(), strict=True)) if self.f else {}
        cols: dict[str, NDArray[Any]] = {}
        for fname in names:
            if self.rows and not any(fname in r for r in self.rows):
                continue  # in no message: not a column
            values = [r.get(fname) for r in self.rows]
            kind = kinds.get(fname)
            if all(isinstance(v, int | float) or v is None for v in values) and kind is not None:
                if kind == jc.K_INT:
                    cols[fname] = np.asarray([v or 0 for v in values], dtype=np.int64)
                else:
                    arr = np.asarray([math.nan if v is None else v for v in values], dtype=float)
                    cols[fname] = arr.astype(np.float32).astype(np.float64) if kind == 0 else arr
            else:
                obj = np.empty(len(values), dtype=object)
                obj[:] = values
                cols[fname] = obj
        lt = np.asarray(self.log_time, dtype=np.int64)
        sq = np.asarray(self.sequence, dtype=np.int64)
        return Table(self.name, cols, lt, sq, topic=self.topic), self.lost


def _json_fields(data: bytes) -> dict[str, Any] | None:
    try:
        fields = json.loads(data)
    except (ValueError, RecursionError):
        return None
    return fields if isinstance(fields, dict) else None


Sink = _FastSink | _SlowSink


# ---------------------------------------------------------------- the loader
class _Loader:
    def __init__(self, where: str, wanted: Wanted) -> None:
        self.where = where
        self.wanted: dict[str, set[str] | None] | None = None
        if isinstance(wanted, Mapping):
            self.wanted = {k: None if v is None else set(v) for k, v in wanted.items()}
        elif wanted is not None:
            self.wanted = dict.fromkeys(wanted)
        self.schemas: dict[int, SchemaRec] = {}
        self.channels: dict[int, ChannelRec] = {}
        # Ids declared inside a chunk (under its CRC): those declarations are in force.
        self.chunked_schemas: set[int] = set()
        self.chunked_channels: set[int] = set()
        # Channel id -> why its declaration is not believed (its messages are skipped).
        self.rejected: dict[int, str] = {}
        self.counts: dict[int, int] = {}
        self.sinks: dict[str, Sink] = {}
        # channel id -> sink, or None to skip; a lookup table for whole chunks at once
        self.by_channel: dict[int, Sink | None] = {}
        self.channel_counts: dict[int, int] = {}
        self.raw_channels: set[int] = set()
        self.raw_frames = 0
        self.info: dict[str, str] = {}
        self.params: dict[str, float] = {}
        self.problems: list[str] = []
        self.metadata: list[tuple[str, dict[str, str]]] = []
        self.state = ScanState()
        self.size = 0
        self.orphans = 0
        self._ops = np.empty(0, dtype=np.uint8)
        self._starts = np.empty(0, dtype=np.int64)
        self._lens = np.empty(0, dtype=np.int64)
        self._chans = np.empty(0, dtype=np.int64)

    def drain(self) -> tuple[dict[str, Table], int]:
        """The tables decoded so far and the count of messages that could not be read;
        what follows is decoded into new tables."""
        tables: dict[str, Table] = {}
        bad = 0
        for name, sink in self.sinks.items():
            table, lost = sink.table()
            bad += lost
            tables[name] = table
        self.sinks = {}
        self.by_channel = {}
        return tables, bad

    def add_schema(self, s: SchemaRec, *, in_chunk: bool = False) -> None:
        """A schema declaration; ``in_chunk``: read inside a chunk, under its CRC."""
        known = self.schemas.get(s.id)
        if in_chunk:
            if known is not None and known != s and s.id not in self.chunked_schemas:
                self.problems.append(
                    f"schema {s.id} is damaged outside the chunks (declared there as"
                    f" {known.name!r}, in its chunk as {s.name!r}); its chunk's is read"
                )
            self.chunked_schemas.add(s.id)
        elif known is not None and known != s:
            self.problems.append(
                f"schema {s.id} declared twice, as {known.name!r} and as {s.name!r}:"
                " a damaged declaration outside the chunks"
            )
            if s.id in self.chunked_schemas:
                return
        self.schemas[s.id] = s
        self._forget_schema(s.id)

    def _forget_schema(self, sid: int) -> None:
        for cid, ch in self.channels.items():
            if ch.schema_id == sid:
                self.by_channel.pop(cid, None)
                self.rejected.pop(cid, None)

    def add_channel(self, ch: ChannelRec, *, in_chunk: bool = False) -> None:
        """A channel declaration; ``in_chunk``: read inside a chunk, under its CRC."""
        known = self.channels.get(ch.id)
        if in_chunk:
            if known is not None and known != ch and ch.id not in self.chunked_channels:
                self.problems.append(
                    f"channel {ch.id} is damaged outside the chunks (declared there as"
                    f" {known.topic!r}, in its chunk as {ch.topic!r}); its chunk's is read"
                )
            self.chunked_channels.add(ch.id)
        elif known is not None and known != ch:
            self.problems.append(
                f"channel {ch.id} declared twice, as {known.topic!r} and as {ch.topic!r}:"
                " a damaged declaration outside the chunks"
            )
            if ch.id in self.chunked_channels:
                return
        self.channels[ch.id] = ch
        self.by_channel.pop(ch.id, None)
        self.rejected.pop(ch.id, None)

    def _disagreement(self, ch: ChannelRec) -> str | None:
        """Why the declaration of ``ch`` (with its schema) disagrees with the layout and
        the dialect, or None."""
        schema = self.schemas.get(ch.schema_id)
        raw_name = str(RAW_SCHEMA["title"])
        if ch.topic == RAW_TOPIC:
            if schema is not None and schema.name != raw_name:
                return f"its schema is {schema.name!r}, not {raw_name!r}"
            return None
        if schema is not None and schema.name == raw_name:
            return f"a {raw_name} schema on topic {ch.topic!r}, not {RAW_TOPIC!r}"
        classes = message_classes()
        if not ch.topic.startswith(TOPIC_PREFIX):
            if "msgid" in ch.metadata and schema is not None and schema.name in classes:
                return f"a MAVLink message on topic {ch.topic!r}, not {TOPIC_PREFIX}NAME"
            return None
        name = ch.topic[len(TOPIC_PREFIX) :]
        if ch.message_encoding != "json":
            return f"its message encoding is {ch.message_encoding!r}, not 'json'"
        if schema is not None and schema.name != name:
            return f"its schema is named {schema.name!r}, not {name!r}"
        cls = classes.get(name)
        msgid = ch.metadata.get("msgid")
        if cls is not None and msgid is not None and msgid != str(cls.id):
            return f"its msgid is {msgid!r}, and {name}'s is {cls.id}"
        return None

    def sink_of(self, cid: int) -> Sink | None:
        if cid in self.by_channel:
            return self.by_channel[cid]
        ch = self.channels.get(cid)
        sink: Sink | None = None
        if ch is None:
            return None
        why = self._disagreement(ch)
        if why is not None:
            self.rejected[cid] = why
            self.by_channel[cid] = None
            return None
        if ch.topic == RAW_TOPIC:
            self.raw_channels.add(cid)
        elif ch.message_encoding == "json":
            schema = self.schemas.get(ch.schema_id)
            name = schema.name if schema is not None else ch.topic
            if ch.topic.startswith(TOPIC_PREFIX):
                name = ch.topic[len(TOPIC_PREFIX) :]
                fields = _dialect_fields(name) or _schema_fields(schema)
            else:
                fields = _schema_fields(schema)
            if self.wanted is None or name in self.wanted:
                sink = self.sinks.get(name)
                only = None if self.wanted is None else self.wanted[name]
                if sink is None and fields is not None and only is not None:
                    keep = [i for i, f in enumerate(fields.names) if f in only]
                    fields = _Fields(
                        [fields.names[i] for i in keep], fields.kinds[keep], fields.fast
                    )
                if sink is None:
                    if fields is not None and fields.fast:
                        sink = _FastSink(name, ch.topic, fields, self.counts.get(cid, 0))
                    else:
                        sink = _SlowSink(name, ch.topic, fields)
                    self.sinks[name] = sink
            elif name in _TEXT_TABLES:
                # Parameter changes and texts are always read: replay and info need them.
                sink = self.sinks.get(name)
                if sink is None:
                    sink = self.sinks[name] = _SlowSink(name, ch.topic, fields)
        self.by_channel[cid] = sink
        return sink

    def take_chunk(self, chunk: ChunkRec) -> None:
        from protocol.log import jsoncols as jc  # numba: imported when first decoding

        buf = chunk.records
        if buf is None:
            return
        cap = buf.shape[0] // 9 + 1
        if self._ops.shape[0] < cap:
            self._ops = np.empty(cap, dtype=np.uint8)
            self._starts = np.empty(cap, dtype=np.int64)
            self._lens = np.empty(cap, dtype=np.int64)
            self._chans = np.empty(cap, dtype=np.int64)
        n = jc.index_records(buf, self._ops, self._starts, self._lens, self._chans)
        if n < 0:
            self.state.chunk_damage = True
            self.problems.append(
                f"chunk of log time {chunk.start_ns / 1e9:.3f} s damaged at byte {-n - 1}:"
                " the messages after it are lost"
            )
            return
        ops, starts, lens, chans = (
            self._ops[:n],
            self._starts[:n],
            self._lens[:n],
            self._chans[:n],
        )
        for k in np.flatnonzero(ops != OP_MESSAGE).tolist():
            body = bytes(buf[starts[k] : starts[k] + lens[k]])
            try:
                if ops[k] == OP_SCHEMA:
                    self.add_schema(parse_schema(body), in_chunk=True)
                elif ops[k] == OP_CHANNEL:
                    self.add_channel(parse_channel(body), in_chunk=True)
            except (ValueError, UnicodeDecodeError):
                self.state.chunk_damage = True
                self.problems.append("a damaged channel or schema record skipped")
        is_msg = chans >= 0
        if not is_msg.any():
            return
        mchans = chans[is_msg]
        mstarts = starts[is_msg]
        mlens = lens[is_msg]
        self._check_times(chunk, buf, mstarts)
        present = np.unique(mchans)
        for cid in present.tolist():
            self.channel_counts[cid] = self.channel_counts.get(cid, 0)
            sel = mchans == cid
            count = int(np.count_nonzero(sel))
            self.channel_counts[cid] += count
            if cid not in self.channels:
                self.orphans += count
                continue
            sink = self.sink_of(cid)
            if cid in self.raw_channels:
                self.raw_frames += count
            if sink is None:
                continue
            if present.shape[0] == 1:
                sink.add(buf, mstarts, mlens)
            else:
                sink.add(buf, mstarts[sel], mlens[sel])

    def _check_times(
        self, chunk: ChunkRec, buf: NDArray[np.uint8], mstarts: NDArray[np.int64]
    ) -> None:
        """Name a chunk whose header's times are not its messages' (the header's times
        are outside the chunk's CRC, inside the data section's): its records read well,
        so the damage is the header's, not outside the chunks."""
        # A message body: channel u16, sequence u32, log time u64 at byte 6.
        at = mstarts[:, None] + (6 + np.arange(8))
        times = np.ascontiguousarray(buf[at]).view("<u8")
        first, last = int(times.min()), int(times.max())
        if (first, last) != (chunk.start_ns, chunk.end_ns):
            self.state.chunk_damage = True
            self.problems.append(
                f"chunk of log time {first / 1e9:.3f} to {last / 1e9:.3f} s has a damaged"
                f" header (it says {chunk.start_ns / 1e9:.3f} to {chunk.end_ns / 1e9:.3f} s);"
                " its messages are read"
            )

    def take_message(self, msg: MessageRec) -> None:
        self.channel_counts[msg.channel_id] = self.channel_counts.get(msg.channel_id, 0) + 1
        if msg.channel_id not in self.channels:
            self.orphans += 1
            return
        sink = self.sink_of(msg.channel_id)
        if msg.channel_id in self.raw_channels:
            self.raw_frames += 1
        if sink is None:
            return
        buf = np.frombuffer(msg.body, dtype=np.uint8)
        sink.add(buf, np.zeros(1, dtype=np.int64), np.array([len(msg.body)], dtype=np.int64))

    def take_metadata(self, md: MetadataRec) -> None:
        if md.name == "log":
            self.info = dict(md.data)
        elif md.name == "params":
            for key, text in md.data.items():
                try:
                    self.params[key] = float(text)
                except ValueError:
                    self.problems.append(f"parameter {key!r} has an unreadable value {text!r}")
        else:
            self.metadata.append((md.name, dict(md.data)))


L = TypeVar("L", bound=Log)


@overload
def read_log(
    path: str | Path, messages: Wanted = None, *, progress: Progress | None = None
) -> Log: ...


@overload
def read_log(
    path: str | Path, messages: Wanted = None, *, progress: Progress | None = None, cls: type[L]
) -> L: ...


def read_log(
    path: str | Path,
    messages: Wanted = None,
    *,
    progress: Progress | None = None,
    cls: type[Log] = Log,
) -> Log:
    """Read the log at ``path``: the message types named in ``messages`` (None: all;
    a mapping keeps only the fields it lists for each), plus PARAM_VALUE and STATUSTEXT,
    as a ``cls`` (a :class:`Log`, or a subclass with its own error for a missing table).

    One pass over the records in file order, so a file whose writer was killed before
    closing reads the same way as a finished one, up to its last complete chunk, and is
    reported ``truncated``. Damage is skipped and reported (``problems``): a chunk that
    does not decompress or fails its CRC is lost alone and reading resumes at the next
    one; a message whose JSON cannot be read is counted and skipped; in a finished file
    with a data-section CRC, damage outside the chunks (metadata, channel declarations)
    is reported too. Raises LogError for a missing file, a file that is not MCAP or one
    with no readable message.
    """
    loader = _Loader(str(path), messages)
    for _ in _walk(path, loader, progress, stream=False):
        pass
    tables, bad = loader.drain()
    return _finish(loader, tables, bad, cls)


def stream_log(
    path: str | Path, messages: Wanted = None, *, progress: Progress | None = None
) -> Generator[dict[str, Table], None, Log]:
    """Read the log at ``path`` chunk by chunk: yields, for each chunk read, the tables
    (message name -> :class:`Table`) of the message types named in ``messages`` (as for
    :func:`read_log`; PARAM_VALUE and STATUSTEXT always) that the chunk holds, in file
    order. Memory holds one chunk and its tables, whatever the length of the log.

    The generator returns (``StopIteration.value``; see :class:`LogStream` for a
    friendlier handle) the :class:`Log` of what the whole log says: metadata, parameters
    and their changes, texts, channels and their counts, damage; its tables empty. Robot
    time of untimed messages in a recording is estimated within each chunk. Raises as
    :func:`read_log` does.
    """
    loader = _Loader(str(path), messages)
    bad = 0
    changes: list[Table] = []
    texts: list[Table] = []
    for _ in _walk(path, loader, progress, stream=True):
        tables, lost = loader.drain()
        bad += lost
        tables = {n: t for n, t in tables.items() if len(t)}
        _timed(tables, loader.info)
        if "PARAM_VALUE" in tables:
            changes.append(tables["PARAM_VALUE"])
        if "STATUSTEXT" in tables:
            texts.append(tables["STATUSTEXT"])
        if tables:
            yield tables
    log = _finish(loader, {}, bad, Log)
    log.param_changes = sorted(
        (c for t in changes for c in _param_changes(t)), key=lambda c: (c.log_time_ns, c.sequence)
    )
    log.texts = _texts(_concat(texts)) if texts else []
    return log


class LogStream:
    """:func:`stream_log` as an iterable whose :attr:`log` is filled once iterated."""

    def __init__(
        self, path: str | Path, messages: Wanted = None, *, progress: Progress | None = None
    ) -> None:
        self._chunks = stream_log(path, messages, progress=progress)
        self.log: Log | None = None

    def __iter__(self) -> Iterator[dict[str, Table]]:
        self.log = yield from self._chunks


def _concat(tables: list[Table]) -> Table:
    """Tables of one message type, one after the other (the columns of the first)."""
    first = tables[0]
    cols = {
        k: np.concatenate([t.columns[k] for t in tables if k in t.columns]) for k in first.columns
    }
    return Table(
        first.name,
        cols,
        np.concatenate([t.log_time_ns for t in tables]),
        np.concatenate([t.sequence for t in tables]),
        first.clock,
        None,
        first.topic,
    )


def _walk(
    path: str | Path, loader: _Loader, progress: Progress | None, *, stream: bool
) -> Iterator[None]:
    """Feed the records of the file at ``path`` to ``loader``; yields after each chunk
    (and once at the end). ``stream``: size the columns per chunk, not from the summary's
    counts for the whole file."""
    where = loader.where
    try:
        f = open(path, "rb")  # noqa: SIM115 - closed below
    except FileNotFoundError:
        raise LogError(f"{where}: no such file") from None
    except IsADirectoryError:
        raise LogError(f"{where}: is a folder, not a log file") from None
    except OSError as exc:
        raise LogError(f"cannot read {where}: {exc.strerror}") from None
    with f:
        size = loader.size = file_size(f)
        summary = read_summary(f, size)
        f.seek(0)
        if summary is not None:
            for s in summary.schemas.values():
                loader.add_schema(s)
            for ch in summary.channels.values():
                loader.add_channel(ch)
            # The summary's counts size the columns at once; a damaged count must not
            # ask for petabytes: no more messages than the file has bytes (a message
            # takes at least one byte of a chunk, however well it compresses), so an
            # impossible count only costs the columns their doubling.
            if not stream:
                loader.counts = {
                    cid: min(count, size) for cid, count in summary.message_counts.items()
                }
        tick = (lambda done: progress(done, size)) if progress is not None else None
        for rec in scan(f, loader.state, where=where, progress=tick):
            if isinstance(rec, ChunkRec):
                loader.take_chunk(rec)
                yield
            elif isinstance(rec, SchemaRec):
                loader.add_schema(rec)
            elif isinstance(rec, ChannelRec):
                loader.add_channel(rec)
            elif isinstance(rec, MetadataRec):
                loader.take_metadata(rec)
            elif isinstance(rec, MessageRec):
                loader.take_message(rec)
        yield
        if progress is not None:
            progress(size, size)


def _timed(tables: dict[str, Table], info: Mapping[str, str]) -> Clock:
    clock: Clock = "unix" if info.get("clock") == "unix" else "boot"
    robot = robot_times({n: (t.columns, t.log_time_ns) for n, t in tables.items()}, clock)
    for name, table in tables.items():
        table.clock = clock
        if not _has_own_time(table.columns):
            table.given_robot_ns = robot[name]
    return clock


def _has_own_time(columns: Mapping[str, Any]) -> bool:
    return "time_usec" in columns or "time_boot_ms" in columns


def _finish(loader: _Loader, tables: dict[str, Table], bad: int, cls: type[L]) -> L:
    """The log the loader read (``tables`` its decoded tables, ``bad`` the messages with
    unreadable JSON); raises LogError for one where no message could be read."""
    where, state = loader.where, loader.state
    problems = state.problems + loader.problems
    for cid, why in sorted(loader.rejected.items()):
        ch = loader.channels[cid]
        count = loader.channel_counts.get(cid, 0)
        problems.append(
            f"channel {cid} ({ch.topic}) has a damaged declaration ({why}):"
            f" its {count} messages skipped"
        )
    if loader.orphans:
        problems.append(f"{loader.orphans} messages on channels that were never declared skipped")
    if bad:
        problems.append(f"{bad} messages with unreadable JSON skipped")
    total = sum(loader.channel_counts.values())
    if total == 0 and (problems or not loader.info):
        why = f" ({problems[0]})" if problems else ""
        raise LogError(f"{where}: no message could be read{why}")
    channels = []
    for cid, ch in sorted(loader.channels.items()):
        schema = loader.schemas.get(ch.schema_id)
        name = (
            ch.topic[len(TOPIC_PREFIX) :]
            if ch.topic.startswith(TOPIC_PREFIX)
            else (schema.name if schema is not None else ch.topic)
        )
        channels.append(
            ChannelInfo(ch.topic, name, ch.message_encoding, loader.channel_counts.get(cid, 0))
        )
    _timed(tables, loader.info)
    log = cls(
        path=where,
        info=loader.info,
        params=loader.params,
        tables=tables,
        channels=channels,
        raw_frames=loader.raw_frames,
        truncated=state.truncated,
        problems=problems,
        bad_messages=bad,
        size_bytes=loader.size,
        max_channel_id=max(loader.channels, default=0),
        max_schema_id=max(loader.schemas, default=0),
        metadata=loader.metadata,
    )
    log.param_changes = _param_changes(tables.get("PARAM_VALUE"))
    log.texts = _texts(tables.get("STATUSTEXT"))
    return log


@dataclass(frozen=True)
class Record:
    """One decoded message as a row: its MAVLink name, log time (ns), MCAP sequence
    (shared with its raw frame on RAW_TOPIC, when the log has it) and fields (numpy
    scalars as Python ones; a float written as null is NaN)."""

    name: str
    log_time_ns: int
    sequence: int
    fields: dict[str, Any]


def log_records(log: Log) -> list[Record]:
    """Every decoded message of ``log`` one at a time, in log-time order: a row view of
    its tables, for short logs and checks (a long log is read by column)."""
    out: list[Record] = []
    for name, table in log.tables.items():
        names = list(table.columns)
        values = [table.columns[n].tolist() for n in names]
        for k, (t, q) in enumerate(
            zip(table.log_time_ns.tolist(), table.sequence.tolist(), strict=True)
        ):
            out.append(Record(name, t, q, {n: v[k] for n, v in zip(names, values, strict=True)}))
    out.sort(key=lambda r: (r.log_time_ns, r.sequence))
    return out


def _param_changes(table: Table | None) -> list[ParamChange]:
    if table is None or len(table) == 0:
        return []
    ids = table.columns.get("param_id")
    values = table.columns.get("param_value")
    if ids is None or values is None:
        return []
    out = []
    for t, s, name, value in zip(
        table.log_time_ns.tolist(), table.sequence.tolist(), ids, values, strict=True
    ):
        if isinstance(name, str) and value is not None and math.isfinite(float(value)):
            out.append(ParamChange(t, s, name.rstrip("\0"), float(value)))
    out.sort(key=lambda c: (c.log_time_ns, c.sequence))
    return out


def _texts(table: Table | None) -> list[Text]:
    if table is None or len(table) == 0:
        return []
    out: list[Text] = []
    pending: dict[int, list[Any]] = {}
    zeros = np.zeros(len(table), dtype=np.int64)
    texts = table.columns.get("text", np.full(len(table), "", dtype=object))
    ids = table.columns.get("id", zeros)
    severities = table.columns.get("severity", zeros)
    for k in range(len(table)):
        text = str(texts[k] or "").rstrip("\0")
        tid = int(ids[k] or 0)
        sev = int(severities[k] or 0)
        t = int(table.log_time_ns[k])
        if tid == 0:
            out.append(Text(t, sev, text))
            continue
        part = pending.setdefault(tid, [t, sev, ""])
        part[2] += text
        if len(text) < 50:
            out.append(Text(part[0], part[1], part[2]))
            del pending[tid]
    out.extend(Text(t, sev, text) for t, sev, text in pending.values())
    out.sort(key=lambda x: x.log_time_ns)
    return out
