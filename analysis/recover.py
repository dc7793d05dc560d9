"""`log recover`: a crashed recording rewritten whole, readable by every reader.

A writer killed before it finished leaves chunks without a summary and maybe a partial
chunk at the end; the seeking readers (Foxglove, `mcap` tools, the indexed Python
reader) cannot open it. Recovery copies every complete chunk as stored, drops the
partial one and any chunk that fails its CRC, keeps the metadata and channels, and
writes the message indexes, summary and footer of a finished file.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from analysis.errors import BadValueError
from analysis.outputs import atomic_output
from protocol.log.chunks import ChunkWriter, chunk_channels
from protocol.log.records import (
    ChannelRec,
    ChunkRec,
    MessageRec,
    MetadataRec,
    ScanState,
    SchemaRec,
    scan,
)


@dataclass
class Recovery:
    """What a recovery kept and lost."""

    source: str
    out: str
    chunks: int = 0
    chunks_lost: int = 0
    truncated: bool = False
    problems: list[str] = field(default_factory=list)

    def describe(self) -> str:
        state = "crashed (ends inside a record)" if self.truncated else "finished"
        lost = f", {self.chunks_lost} damaged chunks dropped" if self.chunks_lost else ""
        return f"{self.source}: {state}; {self.chunks} chunks kept{lost} -> {self.out}"


def recover(path: str | Path, out: str | Path) -> Recovery:
    """Rewrite the log at ``path`` whole at ``out`` (they must differ)."""
    src, dst = Path(path), Path(out)
    if dst.exists() and src.exists() and dst.resolve() == src.resolve():
        raise BadValueError(f"recover {src} into a new file, not over itself")
    try:
        stream = open(src, "rb")  # noqa: SIM115 - closed below
    except FileNotFoundError:
        from analysis.errors import LogFileError

        raise LogFileError(f"{src}: no such file") from None
    result = Recovery(str(src), str(dst))
    state = ScanState()
    with stream, atomic_output(dst) as tmp, open(tmp, "wb") as f:
        w = ChunkWriter(f)
        metadata: list[MetadataRec] = []
        loose: list[MessageRec] = []
        for rec in scan(stream, state, where=str(src)):
            if isinstance(rec, SchemaRec):
                w.add_schema(rec)
            elif isinstance(rec, ChannelRec):
                w.add_channel(rec)
            elif isinstance(rec, MetadataRec):
                metadata.append(rec)
            elif isinstance(rec, MessageRec):
                loose.append(rec)
            elif isinstance(rec, ChunkRec):
                if rec.records is None:
                    result.chunks_lost += 1
                    continue
                _declare_inner(w, rec)
                if not chunk_channels(rec.records) <= w.channel_ids:
                    result.chunks_lost += 1
                    result.problems.append(
                        f"chunk at {rec.start_ns / 1e9:.3f} s has messages on undeclared "
                        "channels: dropped"
                    )
                    continue
                w.copy_chunk(rec)
                result.chunks += 1
        for md in metadata:
            w.add_metadata(md.name, md.data)
        w.finish()
    result.truncated = state.truncated
    result.problems = state.problems + result.problems
    return result


def _declare_inner(w: ChunkWriter, chunk: ChunkRec) -> None:
    """Declare in the data section the schemas and channels a chunk declares inside."""
    from protocol.log import jsoncols as jc
    from protocol.log.layout import OP_CHANNEL, OP_SCHEMA
    from protocol.log.records import parse_channel, parse_schema

    buf = chunk.records
    assert buf is not None
    found = jc.record_index(buf)
    if found is None:
        return
    ops, starts, lens, _chans = found
    for k in range(ops.shape[0]):
        if ops[k] in (OP_SCHEMA, OP_CHANNEL):
            body = bytes(buf[starts[k] : starts[k] + lens[k]])
            if ops[k] == OP_SCHEMA:
                w.add_schema(parse_schema(body))
            else:
                w.add_channel(parse_channel(body))
