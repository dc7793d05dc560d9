"""The MCAP layout: write/read round trips, the raw frames, a killed writer, bad files."""

from __future__ import annotations

import base64
import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader

from protocol import messages as m
from protocol.errors import LogError
from protocol.log import (
    RAW_TOPIC,
    LogStream,
    LogWriter,
    json_schema,
    log_records,
    read_log,
    topic_of,
)


def _state(t_us: int, pitch: float) -> m.Message:
    return m.BalanceState(
        t_us,
        0.01,
        -0.02,
        pitch,
        0.0,
        0.001,
        1e-4,
        1e-5,
        1e-6,
        0.0,
        1e-3,
        0.0,
        0.5,
        0.6,
        0.1,
        0.2,
        0.25,
        1.5,
        -1.5,
        m.BalanceMode.BALANCE,
        1,
    )


def test_round_trip_with_raw_frames_and_metadata(tmp_path: Path) -> None:
    mav = m.MAVLink(None, srcSystem=1, srcComponent=1)
    path = tmp_path / "rec.mcap"
    sent = []
    with LogWriter(path, source="test", clock="unix", params={"BAL_K1": 110.5}) as log:
        for i in range(50):
            msg = _state(i * 5000, 0.1 * i)
            frame = bytes(msg.pack(mav))
            decoded = m.MAVLink(None).parse_buffer(frame)[0]
            sent.append((frame, decoded))
            log.write(decoded, 1_000_000_000 + i * 5_000_000, raw=frame, peer="udp:127.0.0.1:5")
    info = read_log(path)
    records = log_records(info)
    assert info.info["source"] == "test" and info.info["clock"] == "unix"
    assert info.params == {"BAL_K1": 110.5}
    assert not info.truncated
    assert info.raw_frames == 50
    assert len(records) == 50
    for (_frame, decoded), rec in zip(sent, records, strict=True):
        assert rec.name == "BALANCE_STATE"
        want = decoded.to_dict()
        del want["mavpackettype"]
        assert rec.fields == want
    # The raw channel re-decodes to the same fields, exactly.
    with open(path, "rb") as f:
        reader = make_reader(f)
        raws = [json.loads(msg.data) for _s, _c, msg in reader.iter_messages(topics=[RAW_TOPIC])]
    parser = m.MAVLink(None)
    for raw, (frame, decoded) in zip(raws, sent, strict=True):
        again = parser.parse_buffer(base64.b64decode(raw["frame"]))[0]
        assert base64.b64decode(raw["frame"]) == frame
        assert again.to_dict() == decoded.to_dict()


def test_layout_is_what_foxglove_reads(tmp_path: Path) -> None:
    path = tmp_path / "a.mcap"
    with LogWriter(path, source="test") as log:
        log.write(m.Heartbeat(2, 0, 0, 0, 4, 3), 10)
        log.write(_state(1, 0.0), 20)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        chans = {c.topic: c for c in summary.channels.values()}
        assert set(chans) == {topic_of("HEARTBEAT"), topic_of("BALANCE_STATE")}
        for c in chans.values():
            assert c.message_encoding == "json"
            schema = summary.schemas[c.schema_id]
            assert schema.encoding == "jsonschema"
            js = json.loads(schema.data)
            assert js["type"] == "object"
        assert all(ci.compression == "zstd" for ci in summary.chunk_indexes)


def test_schema_names_every_field_in_order() -> None:
    for name, cls in m.message_classes().items():
        js = json_schema(cls)
        assert list(js["properties"]) == list(cls.fieldnames), name


def test_columns_round_trip_as_float32() -> None:
    rng = np.random.default_rng(3)
    n = 400
    t = np.arange(n, dtype=np.int64) * 5000
    cols: dict[str, np.ndarray] = {f: rng.normal(size=n) for f in m.BalanceTruth.fieldnames}
    cols["time_usec"] = t
    buf = io.BytesIO()
    log = LogWriter(buf, source="test")
    log.write_columns({"BALANCE_TRUTH": cols})
    log.close()
    path_bytes = buf.getvalue()
    tmp = io.BytesIO(path_bytes)
    reader = make_reader(tmp)
    got = [json.loads(msg.data) for _s, _c, msg in reader.iter_messages()]
    assert len(got) == n
    for key in m.BalanceTruth.fieldnames:
        values = np.array([g[key] for g in got])
        if key == "time_usec":
            assert (values == t).all()
        else:
            # 9 significant digits give the float32 back exactly.
            assert np.array_equal(values.astype(np.float32), cols[key].astype(np.float32))


def test_non_finite_values_become_null(tmp_path: Path) -> None:
    cols = {f: np.zeros(3) for f in m.BalanceTruth.fieldnames}
    cols["time_usec"] = np.arange(3)
    cols["theta"] = np.array([0.0, math.nan, math.inf])
    path = tmp_path / "n.mcap"
    with LogWriter(path, source="t") as log:
        log.write_columns({"BALANCE_TRUTH": cols})
    info = read_log(path)
    theta = info.tables["BALANCE_TRUTH"].columns["theta"]
    assert theta[0] == 0.0 and math.isnan(theta[1]) and math.isnan(theta[2])


def test_killed_writer_loses_at_most_one_second(tmp_path: Path) -> None:
    # 200 Hz for 10 s, then the process "dies": the file is never finished.
    buf = io.BytesIO()
    log = LogWriter(buf, source="test")
    for i in range(2000):
        log.write(_state(i * 5000, 0.0), i * 5_000_000)
    data = buf.getvalue()  # what reached the disk; no close()
    path = tmp_path / "killed.mcap"
    path.write_bytes(data + b"\x05\x00garbage-partial-record")
    info = read_log(path)
    records = log_records(info)
    assert info.truncated and not info.corrupt
    last = records[-1].log_time_ns
    assert last >= (2000 - 1) * 5_000_000 - 1_000_000_000
    assert [r.log_time_ns for r in records] == [i * 5_000_000 for i in range(len(records))]


@pytest.mark.parametrize("content", [b"", b"not an mcap file at all", b"\x89MCAP0\r\n"])
def test_bad_files_raise_log_error(tmp_path: Path, content: bytes) -> None:
    path = tmp_path / "bad.mcap"
    path.write_bytes(content)
    with pytest.raises(LogError) as err:
        read_log(path)
    assert str(path) in str(err.value)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(LogError, match="no such file"):
        read_log(tmp_path / "nope.mcap")


def test_unknown_message_name_is_refused() -> None:
    log = LogWriter(io.BytesIO(), source="t")
    with pytest.raises(LogError, match="NOT_A_MESSAGE"):
        log.write_fields("NOT_A_MESSAGE", {}, 0)


def _ten_seconds(path: Path) -> bytes:
    """A finished 200 Hz log of 10 s: ten chunks of one second."""
    with LogWriter(path, source="test", params={"BAL_K1": 110.5}) as log:
        for i in range(2000):
            log.write(_state(i * 5000, 0.0), i * 5_000_000)
    return path.read_bytes()


def _flip(data: bytes, offset: int, count: int = 8) -> bytes:
    return (
        data[:offset]
        + bytes(b ^ 0xFF for b in data[offset : offset + count])
        + data[offset + count :]
    )


def test_a_corrupt_chunk_is_skipped_and_reported(tmp_path: Path) -> None:
    path = tmp_path / "rec.mcap"
    data = _ten_seconds(path)
    start, chunk = _chunks(data)[0]
    path.write_bytes(_flip(data, start + len(chunk.data) // 2))  # inside the first chunk
    info = read_log(path)
    records = log_records(info)
    assert info.corrupt and not info.truncated
    assert len(info.problems) == 1
    assert "chunk of log time 0.000 to 1.000 s lost" in info.problems[0]
    # zstd notices the damage, or the chunk's CRC does: either way the reason is named.
    assert any(w in info.problems[0] for w in ("Data corruption", "crc validation failed"))
    assert info.info["source"] == "test" and info.params == {"BAL_K1": 110.5}
    # The channel is declared outside the chunks: every later chunk is read back in full.
    times = [r.log_time_ns for r in records]
    assert times == [i * 5_000_000 for i in range(2000) if i * 5_000_000 > 1_000_000_000]
    assert {r.name for r in records} == {"BALANCE_STATE"}


def _chunks(data: bytes) -> list[tuple[int, Any]]:
    """(offset of its compressed data, record) of every chunk of an MCAP file."""
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    stream = io.BytesIO(data)
    out = []
    for record in StreamReader(stream, emit_chunks=True).records:
        if isinstance(record, Chunk):
            out.append((stream.tell() - len(record.data), record))
    return out


def test_a_chunk_that_decompresses_but_fails_its_crc(tmp_path: Path) -> None:
    import zstandard

    path = tmp_path / "rec.mcap"
    data = _ten_seconds(path)
    start, chunk = _chunks(data)[3]
    # Most single-bit flips still decompress, to other bytes: the CRC catches those.
    for k in range(len(chunk.data) // 2, len(chunk.data)):
        damaged = bytearray(chunk.data)
        damaged[k] ^= 0x01
        try:
            if zstandard.decompress(
                bytes(damaged), chunk.uncompressed_size
            ) != zstandard.decompress(chunk.data):
                break
        except zstandard.ZstdError:
            continue
    else:
        pytest.fail("no flip that decompresses")
    path.write_bytes(data[: start + k] + bytes([data[start + k] ^ 0x01]) + data[start + k + 1 :])
    info = read_log(path)
    records = log_records(info)
    assert info.corrupt and not info.truncated
    (problem,) = info.problems
    assert problem.startswith(f"chunk of log time 3.005 to 4.000 s lost: {_crc_text(chunk)}")
    times = [r.log_time_ns for r in records]
    assert times == [i * 5_000_000 for i in range(2000) if not 600 < i <= 800]


def _crc_text(chunk: Any) -> str:
    return f"crc validation failed in Chunk, expected: {chunk.uncompressed_crc}, calculated: "


def _heartbeat(i: int) -> dict[str, int]:
    return {
        "type": 10,
        "autopilot": 8,
        "base_mode": 0,
        "custom_mode": i,
        "system_status": 4,
        "mavlink_version": 3,
    }


def test_nothing_readable_is_a_log_error(tmp_path: Path) -> None:
    path = tmp_path / "rec.mcap"
    data = _ten_seconds(path)
    # Flip bytes in the middle of every chunk's compressed data.
    chunks = _chunks(data)
    assert len(chunks) == 10
    for start, chunk in chunks:
        data = _flip(data, start + len(chunk.data) // 2)
    path.write_bytes(data)
    with pytest.raises(LogError, match=r"no message could be read \(chunk of log time 0\.000"):
        read_log(path)


def test_garbage_message_data_is_counted_and_skipped(tmp_path: Path) -> None:
    from mcap.writer import Writer

    path = tmp_path / "rec.mcap"
    with open(path, "wb") as out:
        writer = Writer(out)
        writer.start()
        schema = writer.register_schema("HEARTBEAT", "jsonschema", b"{}")
        channel = writer.register_channel(topic_of("HEARTBEAT"), "json", schema)
        payloads = [
            json.dumps(_heartbeat(0)).encode(),
            b"\xff\xfe not JSON",
            b"[1, 2, 3]",  # JSON, but not a message's fields
            b"[" * 100_000,  # nesting deep enough to exhaust the recursion limit
            json.dumps(_heartbeat(4)).encode(),
        ]
        for k, data in enumerate(payloads):
            writer.add_message(channel, k, data, k, k)
        writer.finish()
    info = read_log(path)
    records = log_records(info)
    assert [r.fields["custom_mode"] for r in records] == [0, 4]
    assert info.bad_messages == 3 and info.corrupt and not info.truncated
    assert info.problems == ["3 messages with unreadable JSON skipped"]


def test_a_finished_log_is_neither_truncated_nor_corrupt(tmp_path: Path) -> None:
    path = tmp_path / "rec.mcap"
    _ten_seconds(path)
    info = read_log(path)
    records = log_records(info)
    assert not info.truncated and not info.corrupt and info.problems == []
    assert info.bad_messages == 0 and len(records) == 2000


def test_a_log_streamed_chunk_by_chunk_is_the_log_read_whole(tmp_path: Path) -> None:
    path = tmp_path / "rec.mcap"
    _ten_seconds(path)
    whole = read_log(path)
    stream = LogStream(path, {"BALANCE_STATE": ("time_usec", "pitch", "mode")})
    parts = [tables["BALANCE_STATE"] for tables in stream]
    assert len(parts) == 10  # one a chunk: a second of log each
    state = whole.tables["BALANCE_STATE"]
    for field in ("time_usec", "pitch", "mode"):
        joined = np.concatenate([p.columns[field] for p in parts])
        assert np.array_equal(joined, state.columns[field]), field
    assert set(parts[0].columns) == {"time_usec", "pitch", "mode"}  # only what was asked
    assert np.array_equal(np.concatenate([p.robot_ns for p in parts]), state.robot_ns)
    assert stream.log is not None and stream.log.tables == {}
    assert stream.log.params == whole.params and stream.log.counts() == whole.counts()
    assert not stream.log.truncated and not stream.log.corrupt


def _zstd_zeros(n: int) -> bytes:
    """zstd of ``n`` zero bytes, compressed a MiB at a time (never ``n`` in memory)."""
    import zstandard

    out = io.BytesIO()
    with zstandard.ZstdCompressor(level=3).stream_writer(out, size=n, closefd=False) as w:
        block = bytes(1 << 20)
        for _ in range(n >> 20):
            w.write(block)
    return out.getvalue()


def _with_chunk(
    data: bytes, k: int, declared: int, compressed: bytes, compression: bytes = b"zstd"
) -> bytes:
    """The finished file ``data`` with its chunk ``k`` replaced by one that declares
    ``declared`` bytes decompressed and holds ``compressed``, its CRC 0 (none);
    the footer's offsets and the data section's CRC follow, as its writer would have
    written them."""
    import struct
    import zlib

    data_at, chunk = _chunks(data)[k]
    head = 9 + 8 + 8 + 8 + 4 + 4 + len(chunk.compression) + 8
    start, end = data_at - head, data_at + len(chunk.data)
    body = struct.pack("<QQQI", chunk.message_start_time, chunk.message_end_time, declared, 0)
    body += struct.pack("<I", len(compression)) + compression
    body += struct.pack("<Q", len(compressed)) + compressed
    out = bytearray(data[:start] + struct.pack("<BQ", 0x06, len(body)) + body + data[end:])
    shift = len(out) - len(data)
    footer = len(out) - 8 - 29
    summary, offsets = struct.unpack_from("<QQ", out, footer + 9)
    struct.pack_into("<QQI", out, footer + 9, summary + shift, offsets + shift, 0)
    data_end = summary + shift - 13
    assert out[data_end] == 0x0F
    struct.pack_into("<I", out, data_end + 9, zlib.crc32(out[:data_end]))
    return bytes(out)


@pytest.fixture(scope="module")
def gib_of_zeros() -> bytes:
    return _zstd_zeros(1 << 30)  # about 32 KB


@pytest.mark.parametrize(
    ("declared", "reason"),
    [
        (1 << 30, f"it declares {1 << 30} bytes decompressed, beyond the limit of 64 MiB a chunk"),
        (4096, "it decompresses beyond the 4096 bytes it declares (the limit is 64 MiB a chunk)"),
    ],
)
def test_a_decompression_bomb_is_a_damaged_chunk(
    tmp_path: Path, gib_of_zeros: bytes, declared: int, reason: str
) -> None:
    path = tmp_path / "rec.mcap"
    path.write_bytes(_with_chunk(_ten_seconds(path), 3, declared, gib_of_zeros))
    assert path.stat().st_size < 100_000
    expected = [i * 5_000_000 for i in range(2000) if not 600 < i <= 800]
    info = read_log(path)
    assert info.corrupt and not info.truncated
    assert info.problems == [f"chunk of log time 3.005 to 4.000 s lost: {reason}"]
    assert [r.log_time_ns for r in log_records(info)] == expected
    stream = LogStream(path, {"BALANCE_STATE": ("pitch",)})
    assert sum(t["BALANCE_STATE"].robot_ns.shape[0] for t in stream) == len(expected)
    assert stream.log is not None and stream.log.problems == info.problems


def test_log_info_on_a_bomb_stays_in_bounded_memory(tmp_path: Path, gib_of_zeros: bytes) -> None:
    import resource
    import subprocess
    import sys

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (3 << 29, 3 << 29))  # 1.5 GiB

    path = tmp_path / "rec.mcap"
    damaged = tmp_path / "damaged.mcap"
    data = _ten_seconds(path)
    path.write_bytes(_with_chunk(data, 3, 1 << 30, gib_of_zeros))
    damaged.write_bytes(_flip(data, _chunks(data)[3][0] + 100))  # a chunk zstd refuses
    runs = [
        subprocess.run(
            [sys.executable, "-m", "groundstation.cli", "log", "info", str(p)],
            capture_output=True,
            text=True,
            preexec_fn=limit,
            check=False,
        )
        for p in (path, damaged)
    ]
    bomb, other = runs
    assert "Traceback" not in bomb.stderr and "Traceback" not in bomb.stdout
    assert bomb.returncode == other.returncode
    assert "beyond the limit of 64 MiB a chunk" in bomb.stdout + bomb.stderr


def test_damage_inside_a_chunk_is_not_damage_outside(tmp_path: Path) -> None:
    """An uncompressed chunk with no CRC (MCAP allows both) whose records are damaged on
    disk: the chunk is named, and the data section's CRC, which that damage breaks too,
    does not say "outside the chunks"."""
    import zstandard

    path = tmp_path / "rec.mcap"
    data = _ten_seconds(path)
    _, chunk = _chunks(data)[3]
    records = zstandard.decompress(chunk.data, chunk.uncompressed_size)
    written = _with_chunk(data, 3, len(records), records, b"")
    at = written.index(records)
    path.write_bytes(_flip(written, at + 1))  # the first record's length
    info = read_log(path)
    assert info.problems == [
        "chunk of log time 3.005 s damaged at byte 0: the messages after it are lost"
    ]
    times = [r.log_time_ns for r in log_records(info)]
    assert times == [i * 5_000_000 for i in range(2000) if not 600 < i <= 800]


def test_damage_to_a_chunks_header_times_is_named_as_such(tmp_path: Path) -> None:
    """A chunk's start and end times are outside its CRC (which covers its records) and
    inside the data section's: damaged, the chunk's records still read in full, and the
    damage is named as the header's, not as damage outside the chunks."""
    path = tmp_path / "rec.mcap"
    data = _ten_seconds(path)
    data_at, chunk = _chunks(data)[3]
    head = 9 + 8 + 8 + 8 + 4 + 4 + len(chunk.compression) + 8
    at = data_at - head + 9  # the chunk's start time, then its end time
    path.write_bytes(data[:at] + bytes(16) + data[at + 16 :])  # zeroed
    info = read_log(path)
    assert info.corrupt
    assert info.problems == [
        "chunk of log time 3.005 to 4.000 s has a damaged header (it says 0.000 to 0.000 s);"
        " its messages are read"
    ]
    times = [r.log_time_ns for r in log_records(info)]
    assert times == [i * 5_000_000 for i in range(2000)]


def test_damage_outside_the_chunks_is_still_reported(tmp_path: Path) -> None:
    path = tmp_path / "rec.mcap"
    data = _ten_seconds(path)
    at = data.index(b"BAL_K1")  # the params metadata, stored outside the chunks
    path.write_bytes(data[:at] + b"BAL_K2" + data[at + 6 :])
    info = read_log(path)
    assert info.corrupt
    assert info.problems == [
        "the data section fails its CRC: damage outside the chunks"
        " (metadata or channel declarations may be wrong)"
    ]


def test_an_lz4_bomb_is_a_damaged_chunk_too(tmp_path: Path) -> None:
    lz4_frame = pytest.importorskip("lz4.frame")
    writer = lz4_frame.LZ4FrameCompressor()
    parts = [writer.begin(source_size=128 << 20)]
    block = bytes(1 << 20)
    parts += [writer.compress(block) for _ in range(128)]  # 128 MiB of zeros, 0.5 MB
    bomb = b"".join([*parts, writer.flush()])
    path = tmp_path / "rec.mcap"
    path.write_bytes(_with_chunk(_ten_seconds(path), 3, 4096, bomb, b"lz4"))
    info = read_log(path)
    assert info.problems == [
        "chunk of log time 3.005 to 4.000 s lost: it decompresses beyond the 4096 bytes it"
        " declares (the limit is 64 MiB a chunk)"
    ]
    assert len(log_records(info)) == 1800
