"""Export, recovery and tlog import, read back by other readers."""

from __future__ import annotations

import csv
import json
import os

import numpy as np
import pytest

from analysis.errors import BadValueError, LogFileError
from analysis.export import export_log
from analysis.load import load_log
from analysis.recover import recover
from analysis.tlog import import_tlog


def test_parquet_export_reads_back_with_pyarrow(recording, tmp_path) -> None:
    import pyarrow.parquet as pq

    written = export_log(recording.path, "parquet", tmp_path / "pq")
    log = load_log(recording.path)
    assert {p.stem for p in written} == set(log.tables)
    for name, table in log.tables.items():
        back = pq.read_table(tmp_path / "pq" / f"{name}.parquet")
        assert back.column_names == ["log_time_ns", "sequence", *table.columns]
        assert np.array_equal(back["log_time_ns"].to_numpy(), table.log_time_ns)
        for field, col in table.columns.items():
            got = back[field].to_pylist()
            if col.dtype == object:
                # Strings as they are; arrays (BALANCE_LINK's, a batch's) as JSON text.
                want = [v if v is None or isinstance(v, str) else json.dumps(v) for v in col]
                assert got == want, (name, field)
            else:
                assert np.array_equal(np.asarray(got, dtype=col.dtype), col, equal_nan=True), (
                    name,
                    field,
                )
    meta = pq.read_table(written[0]).schema.metadata
    assert b"params" in meta and b"KF_R" in meta[b"params"]


def test_csv_export_reads_back(scenario_log, tmp_path) -> None:
    (path,) = export_log(scenario_log, "csv", tmp_path / "csv", ["BALANCE_STATE"])
    with open(path) as f:
        rows = list(csv.reader(f))
    log = load_log(scenario_log)
    state = log.tables["BALANCE_STATE"]
    assert rows[0][2:] == list(state.columns)
    pitch = np.array([float(r[rows[0].index("pitch")]) for r in rows[1:]])
    assert np.array_equal(pitch, state.columns["pitch"])
    with pytest.raises(BadValueError, match="no NOPE messages"):
        export_log(scenario_log, "csv", tmp_path / "x", ["NOPE"])
    with pytest.raises(BadValueError, match="unknown export format"):
        export_log(scenario_log, "xlsx", tmp_path / "x")


def test_recover_a_crashed_recording(scenario_log, tmp_path) -> None:
    from mcap.reader import make_reader

    data = scenario_log.read_bytes()
    crashed = tmp_path / "crashed.mcap"
    crashed.write_bytes(data[: int(len(data) * 0.7)])
    # The seeking reader finds no summary in a crashed file.
    with open(crashed, "rb") as f, pytest.raises(Exception):  # noqa: B017 - mcap raises several kinds
        _ = make_reader(f).get_summary().statistics  # type: ignore[union-attr]
    result = recover(crashed, tmp_path / "fixed.mcap")
    assert result.truncated and result.chunks > 0
    part = load_log(crashed)
    with open(tmp_path / "fixed.mcap", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        n_state = sum(1 for _ in reader.iter_messages(topics=["/mavlink/BALANCE_STATE"]))
    assert summary is not None and n_state == len(part.tables["BALANCE_STATE"])
    fixed = load_log(tmp_path / "fixed.mcap")
    assert not fixed.truncated and fixed.params == part.params and fixed.info == part.info
    for field, col in part.tables["BALANCE_STATE"].columns.items():
        assert np.array_equal(fixed.tables["BALANCE_STATE"].columns[field], col)
    with pytest.raises(BadValueError, match="not over itself"):
        recover(crashed, crashed)


def test_import_a_tlog_written_by_pymavlink(tmp_path) -> None:
    os.environ.setdefault("MAVLINK20", "1")
    from protocol.messages import register_with_mavutil
    from sim_robot.realtime import running_robot

    register_with_mavutil()
    from pymavlink import mavutil

    tlog = tmp_path / "flight.tlog"
    with running_robot() as (_server, url), open(tlog, "wb") as out:
        conn = mavutil.mavlink_connection(url, dialect="balancebot", source_system=255)
        try:
            import struct
            import time

            end = time.monotonic() + 2.0
            while time.monotonic() < end:
                conn.mav.heartbeat_send(6, 8, 0, 0, 0)
                while (msg := conn.recv_match(blocking=True, timeout=0.05)) is not None:
                    # MAVProxy's tlog record: big-endian microseconds, then the frame.
                    usec = int(time.time() * 1e6) & ~3
                    out.write(struct.pack(">Q", usec) + msg.get_msgbuf())
        finally:
            conn.close()
    done = import_tlog(tlog, tmp_path / "flight.mcap")
    log = load_log(tmp_path / "flight.mcap")
    assert log.clock == "unix" and log.raw_frames == done.messages > 100
    state = log.tables["BALANCE_STATE"]
    assert len(state) > 100 and np.all(np.diff(state.columns["time_usec"]) > 0)
    with pytest.raises(LogFileError, match="not a tlog"):
        (tmp_path / "junk.tlog").write_bytes(b"\0" * 64)
        import_tlog(tmp_path / "junk.tlog", tmp_path / "junk.mcap")
    assert not (tmp_path / "junk.mcap").exists()
