"""Channel and schema declarations: repeated in the chunk that first uses them, under its
CRC, so that a damaged declaration outside the chunks is named and never renames a
message; a declaration that disagrees with the dialect (another writer's log, an old
one) is named and its messages skipped.

Checked against mcap's own readers (the file stays what any MCAP reader reads) and
against the dialect."""

from __future__ import annotations

import io
import json
import struct
from pathlib import Path

import zstandard
from mcap.reader import NonSeekingReader, make_reader
from mcap.writer import Writer

from protocol import messages as m
from protocol.log import LogWriter, json_schema, log_records, read_log, topic_of
from protocol.log.layout import OP_CHANNEL, OP_CHUNK, OP_SCHEMA


def _records(data: bytes, at: int = 8) -> list[tuple[int, int, bytes]]:
    """(opcode, offset, body) of the records of ``data`` from ``at`` (an MCAP file's
    data section, or a chunk's records with ``at`` 0), to its end or its data end."""
    out = []
    while at + 9 <= len(data):
        op = data[at]
        (ln,) = struct.unpack_from("<Q", data, at + 1)
        out.append((op, at, data[at + 9 : at + 9 + ln]))
        if op == 0x0F:  # data end
            break
        at += 9 + ln
    return out


def _chunk_records(body: bytes) -> bytes:
    (n,) = struct.unpack_from("<I", body, 28)
    assert body[32 : 32 + n] == b"zstd"
    (size,) = struct.unpack_from("<Q", body, 32 + n)
    return zstandard.ZstdDecompressor().decompress(body[40 + n : 40 + n + size])


def _killed_recording() -> bytes:
    """A recording of ATTITUDE and HEARTBEAT whose writer was killed (no summary)."""
    buf = io.BytesIO()
    log = LogWriter(buf, source="recorder", clock="unix", flush_interval_ns=100_000_000)
    for k in range(300):
        msg = (
            m.Attitude(k, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6) if k % 3 else m.Heartbeat(2, 0, 0, 0, 4, 3)
        )
        log.write(msg, k * 5_000_000)
    log.flush()
    return buf.getvalue()


def test_each_channel_is_declared_again_in_the_first_chunk_that_uses_it(
    tmp_path: Path,
) -> None:
    data = _killed_recording()
    outside = {op for op, _at, _b in _records(data) if op in (OP_SCHEMA, OP_CHANNEL)}
    assert outside == {OP_SCHEMA, OP_CHANNEL}
    chunks = [_chunk_records(b) for op, _at, b in _records(data) if op == OP_CHUNK]
    first = [op for op, _at, _b in _records(chunks[0], 0)]
    # The chunk opens with the schemas and channels of its messages, then the messages.
    assert first[:4] == [OP_SCHEMA, OP_CHANNEL, OP_SCHEMA, OP_CHANNEL]
    assert OP_CHANNEL not in [op for op, _at, _b in _records(chunks[1], 0)]
    # mcap's own readers, streaming and seeking, read the same messages as ours.
    path = tmp_path / "a.mcap"
    with LogWriter(path, source="test") as log:
        for k in range(50):
            log.write(m.Heartbeat(2, 0, 0, 0, 4, 3), 10 + k)
            log.write(m.Attitude(k, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6), 10 + k)
    ours = [(r.name, r.log_time_ns) for r in log_records(read_log(path))]
    for reader in (make_reader, NonSeekingReader):
        with open(path, "rb") as f:
            theirs = [
                (c.topic.removeprefix("/mavlink/"), msg.log_time)
                for _s, c, msg in reader(f).iter_messages(log_time_order=False)
            ]
        assert sorted(theirs) == sorted(ours)
        assert len(theirs) == 100


def test_a_damaged_declaration_outside_the_chunks_renames_nothing(tmp_path: Path) -> None:
    data = bytearray(_killed_recording())
    for op, at, body in _records(bytes(data)):
        if op == OP_CHANNEL and b"ATTITUDE" in body:
            k = data.index(b"ATTITUDE", at)
            data[k + 4] ^= 0x02  # ATTITUDE -> ATTIVUDE, the topic outside the chunks
            break
    else:
        raise AssertionError("no ATTITUDE channel outside the chunks")
    path = tmp_path / "damaged.mcap"
    path.write_bytes(bytes(data))
    log = read_log(path)
    assert set(log.tables) == {"ATTITUDE", "HEARTBEAT"}
    assert len(log.tables["ATTITUDE"]) == 200
    assert any("damaged outside the chunks" in p and "ATTIVUDE" in p for p in log.problems)


def _other_writer(path: Path, *, schema_name: str, msgid: str) -> None:
    """An ATTITUDE channel declared outside the chunks only, as another writer (or an
    older version of this one) does: mcap's own writer, unchunked."""
    with open(path, "wb") as f:
        w = Writer(f, use_chunking=False)
        w.start()
        sid = w.register_schema(
            schema_name, "jsonschema", json.dumps(json_schema(m.Attitude)).encode()
        )
        cid = w.register_channel(topic_of("ATTITUDE"), "json", sid, {"msgid": msgid})
        w.add_metadata("log", {"source": "other", "dialect": "balancebot", "clock": "boot"})
        for k in range(20):
            fields = m.Attitude(k, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6).to_dict()
            del fields["mavpackettype"]
            w.add_message(cid, log_time=k, data=json.dumps(fields).encode(), publish_time=k)
        w.finish()


def test_a_declaration_against_the_dialect_is_named_and_its_messages_skipped(
    tmp_path: Path,
) -> None:
    good = tmp_path / "good.mcap"
    _other_writer(good, schema_name="ATTITUDE", msgid=str(m.Attitude.id))
    log = read_log(good)
    assert len(log.tables["ATTITUDE"]) == 20 and not log.problems
    for schema_name, msgid, why in (
        ("ATTIVUDE", str(m.Attitude.id), "schema is named 'ATTIVUDE'"),
        ("ATTITUDE", "31", "msgid is '31'"),
    ):
        bad = tmp_path / "bad.mcap"
        _other_writer(bad, schema_name=schema_name, msgid=msgid)
        log = read_log(bad)
        assert "ATTITUDE" not in log.tables or len(log.tables["ATTITUDE"]) == 0
        assert any(why in p and "20 messages skipped" in p for p in log.problems), log.problems
