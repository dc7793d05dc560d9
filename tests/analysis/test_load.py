"""The one reader (through the analysis' view) against mcap's own readers, on real logs."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from analysis.errors import LogFileError
from analysis.load import load_log
from protocol.log import RAW_TOPIC
from protocol.log.segments import find_segments


def _streamed_counts(path: Path) -> dict[str, int]:
    """Messages per topic as mcap's StreamReader recovers them (it reads a killed file up
    to its last complete record, as the one reader does)."""
    from mcap.exceptions import McapError
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader

    topics: dict[int, str] = {}
    counts: dict[str, int] = {}
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f).records:
                if isinstance(record, Channel):
                    topics[record.id] = record.topic
                elif isinstance(record, Message):
                    topic = topics[record.channel_id]
                    counts[topic] = counts.get(topic, 0) + 1
        except (McapError, EOFError, ValueError):
            pass  # the partial record at the end of a killed file
    return counts


def _mcap_columns(path: Path) -> tuple[dict[str, dict[str, list[Any]]], list[str]]:
    """Each topic's fields as lists, and the STATUSTEXT texts, by mcap's own reader and
    json.loads: the second implementation the one reader is checked against."""
    from mcap.reader import make_reader

    cols: dict[str, dict[str, list[Any]]] = {}
    texts: list[str] = []
    with open(path, "rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            name = channel.topic.removeprefix("/mavlink/")
            fields = json.loads(message.data)
            if name == "STATUSTEXT":
                texts.append(fields["text"])
            table = cols.setdefault(name, {})
            for key, value in fields.items():
                table.setdefault(key, []).append(value)
    return cols, texts


def test_columns_equal_mcaps_own_reader_as_float32(scenario_log) -> None:
    log = load_log(scenario_log)
    ref_cols, ref_texts = _mcap_columns(scenario_log)
    assert log.info["source"] == "sim_robot" and log.params and not log.truncated
    for name in ("BALANCE_STATE", "BALANCE_TRUTH", "BALANCE_SENSORS"):
        ref = ref_cols[name]
        ours = log.tables[name].columns
        assert set(ref) == set(ours)
        for field, values in ref.items():
            col = np.asarray([np.nan if v is None else v for v in values])
            if ours[field].dtype == np.float64:
                # The JSON holds 9 significant digits of a float32: the loader gives the
                # float32 itself, json.loads the nearest double of the decimal.
                want = col.astype(np.float32).astype(np.float64)
                assert np.array_equal(ours[field], want, equal_nan=True), field
            else:
                assert np.array_equal(ours[field], col), field
    assert [t.text for t in log.texts] == ref_texts
    state = log.tables["BALANCE_STATE"]
    assert np.array_equal(state.robot_time_us * 1000, state.log_time_ns)  # boot clock
    assert state.robot_ns is not None and np.array_equal(state.robot_ns, state.log_time_ns)


def test_only_the_message_types_asked_for_are_decoded(scenario_log) -> None:
    log = load_log(scenario_log, ["BALANCE_TRUTH"])
    assert set(log.tables) == {"BALANCE_TRUTH", "STATUSTEXT"}
    # The channels are listed with their counts all the same.
    counts = {c.name: c.count for c in log.channels}
    assert counts["BALANCE_STATE"] == len(log.tables["BALANCE_TRUTH"])


def test_a_recording_has_receive_times_raw_frames_and_parameter_changes(recording) -> None:
    log = load_log(recording.path)
    counts = _streamed_counts(recording.path)
    decoded = sum(n for topic, n in counts.items() if topic != RAW_TOPIC)
    assert log.clock == "unix" and log.raw_frames == counts[RAW_TOPIC] == decoded
    state = log.tables["BALANCE_STATE"]
    assert np.all(np.diff(state.log_time_ns) >= 0)
    assert any(c.name == "KF_R" and c.value == pytest.approx(0.2) for c in log.param_changes)


def test_a_truncated_file_loads_its_whole_part(scenario_log, tmp_path) -> None:
    full = load_log(scenario_log)
    data = scenario_log.read_bytes()
    # A writer killed mid-file: everything up to somewhere inside the last chunks.
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    part = load_log(cut)
    assert part.truncated and part.params == full.params
    n = len(part.tables["BALANCE_STATE"])
    assert 0 < n < len(full.tables["BALANCE_STATE"])
    for field, col in part.tables["BALANCE_STATE"].columns.items():
        assert np.array_equal(col, full.tables["BALANCE_STATE"].columns[field][:n]), field
    # It is exactly what mcap's own streaming reader recovers.
    assert n == _streamed_counts(cut)["/mavlink/BALANCE_STATE"]


def test_a_damaged_chunk_is_skipped_and_reported(scenario_log, tmp_path) -> None:
    data = bytearray(scenario_log.read_bytes())
    chunks = _chunk_offsets(bytes(data))
    at, length = chunks[len(chunks) // 2]
    mid = at + length // 2
    data[mid : mid + 64] = bytes(64)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    log = load_log(bad)
    full = load_log(scenario_log)
    assert log.problems and "lost" in log.problems[0]
    assert 0 < len(log.tables["BALANCE_STATE"]) < len(full.tables["BALANCE_STATE"])


def test_a_chunk_whose_opcode_reads_as_a_footer_is_reported(scenario_log, tmp_path) -> None:
    # One bit turns a chunk (0x06) into a footer (0x02): the walk must not end there in
    # silence with the rest of the file unread.
    data = bytearray(scenario_log.read_bytes())
    at, _ = _chunk_offsets(bytes(data))[1]
    data[at] ^= 0x04
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    log, full = load_log(bad), load_log(scenario_log)
    assert any("end record where the data goes on" in p for p in log.problems), log.problems
    # Only that chunk is lost: the walk went on past it.
    n, whole = len(log.tables["BALANCE_STATE"]), len(full.tables["BALANCE_STATE"])
    assert whole // 2 < n < whole


def test_a_zeroed_chunk_header_fails_the_data_section_crc(scenario_log, tmp_path) -> None:
    # Zeroed from its start time to its data: size 0, CRC 0 (unchecked), no compression,
    # no data: a chunk that reads as empty. Only the data section's CRC tells.
    data = bytearray(scenario_log.read_bytes())
    at, _ = _chunk_offsets(bytes(data))[1]
    data[at + 9 : at + 9 + 44] = bytes(44)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    log, full = load_log(bad), load_log(scenario_log)
    assert any("data section fails its CRC" in p for p in log.problems), log.problems
    assert len(log.tables["BALANCE_STATE"]) < len(full.tables["BALANCE_STATE"])
    assert not full.problems


def test_an_impossible_message_count_in_the_summary_is_only_a_hint(
    scenario_log, tmp_path
) -> None:
    # The Statistics record's per-channel counts size the columns up front: a count of
    # 2^46 (a flipped bit) must not ask for petabytes.
    data = bytearray(scenario_log.read_bytes())
    summary_start = int.from_bytes(data[-28:-20], "little")  # the footer's first field
    at = summary_start
    while data[at] != 0x0B:  # Statistics
        at += 9 + int.from_bytes(data[at + 1 : at + 9], "little")
    # After the counts and times (42 bytes), the map's length (4) and the first channel
    # id (2): the first count.
    first_count = at + 9 + 42 + 4 + 2
    data[first_count + 5] |= 0x40  # about 2^46 more
    assert int.from_bytes(data[first_count : first_count + 8], "little") > 2**45
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    log, full = load_log(bad), load_log(scenario_log)
    for name, table in full.tables.items():
        assert len(log.tables[name]) == len(table), name


def _chunk_offsets(data: bytes) -> list[tuple[int, int]]:
    """(offset, length) of every chunk record, walking the top-level records."""
    out, at = [], 8
    while at + 9 <= len(data):
        op, length = data[at], int.from_bytes(data[at + 1 : at + 9], "little")
        if op == 0x06:
            out.append((at, 9 + length))
        if op == 0x0F:
            break
        at += 9 + length
    return out


def test_not_an_mcap_file(tmp_path) -> None:
    p = tmp_path / "x.mcap"
    p.write_bytes(b"hello, not a log" * 10)
    with pytest.raises(LogFileError, match="not an MCAP file"):
        load_log(p)
    with pytest.raises(LogFileError, match="no such file"):
        load_log(tmp_path / "missing.mcap")
    with pytest.raises(LogFileError, match="folder"):
        load_log(tmp_path)


def test_segments_of_hand_made_times() -> None:
    t = np.array([0, 5000, 10000, 25000, 30000, 0, 5000, 5000, 10000])
    segs = find_segments(t, 5000.0)
    assert [(s.start, s.stop, s.begins_with, s.missing) for s in segs] == [
        (0, 3, "start", 0),
        (3, 5, "gap", 2),
        (5, 7, "restart", 0),
        (7, 9, "repeat", 0),
    ]
    assert segs[1].t0_s == pytest.approx(0.025)


def test_copy_keeps_loading_identical(scenario_log, tmp_path) -> None:
    copy = tmp_path / "copy.mcap"
    shutil.copy(scenario_log, copy)
    a, b = load_log(scenario_log), load_log(copy)
    assert all(np.array_equal(a.tables[k].log_time_ns, b.tables[k].log_time_ns) for k in a.tables)
