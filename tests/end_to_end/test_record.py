"""`groundstation record` against `sim serve`: the file read back with the mcap reader.

Checked against the file's own raw frames (decoded again by pymavlink, their MAVLink
sequence numbers showing that nothing the robot sent went missing), the JSON schemas the
file carries (validated with jsonschema), the recorder's closing counts, and the wall
clock of a kill -9.
"""

from __future__ import annotations

import base64
import itertools
import json
import math
import resource
import signal
import subprocess
import sys
import time
from collections import Counter, defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jsonschema
import pytest
from mcap.reader import make_reader

from protocol import messages as m
from protocol.log import RAW_TOPIC, TOPIC_PREFIX, log_records, read_log

Fixture = Callable[..., Any]


def _fields(msg: m.Message) -> dict[str, Any]:
    out = {}
    for k, v in msg.to_dict().items():
        if k == "mavpackettype":
            continue
        if isinstance(v, float) and not math.isfinite(v):
            v = None
        elif isinstance(v, bytes | bytearray):
            v = v.decode("latin-1")
        out[k] = v
    return out


def test_recording_holds_every_frame_with_schemas_while_another_process_commands(
    robot: Fixture, gs: Fixture, spawn: Fixture, tmp_path: Path
) -> None:
    r = robot()
    path = tmp_path / "session.mcap"
    rec = spawn(r.url, "record", str(path))
    rec.wait_for("recording")
    gs(r.url, "balance", "--wait").ok()
    gs(r.url, "param", "set", "KF_R", "0.2").ok()
    gs(r.url, "goto", "0.3", "--wait").ok()
    assert rec.finish(signal.SIGINT) == 0
    assert "0 dropped" in rec.text()

    # The mcap library's own reader: a finished file, a jsonschema schema per channel.
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        schemas = {s.id: s for s in summary.schemas.values()}
        by_topic: dict[str, Any] = {}
        for channel in summary.channels.values():
            schema = schemas[channel.schema_id]
            assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
            by_topic[channel.topic] = jsonschema.Draft202012Validator(json.loads(schema.data))
        decoded: dict[int, tuple[str, dict[str, Any]]] = {}
        raw: dict[int, bytes] = {}
        for _schema, channel, message in reader.iter_messages():
            data = json.loads(message.data)
            by_topic[channel.topic].validate(data)
            if channel.topic == RAW_TOPIC:
                raw[message.sequence] = base64.b64decode(data["frame"])
            else:
                decoded[message.sequence] = (channel.topic[len(TOPIC_PREFIX) :], data)
    assert {f"/mavlink/{n}" for n in ("BALANCE_STATE", "HEARTBEAT", "PARAM_VALUE")} <= set(by_topic)

    # Every decoded message has its frame, and the frame decodes to the same message.
    assert set(raw) == set(decoded)
    parser = m.MAVLink(None)
    seqs: dict[tuple[int, int], list[int]] = defaultdict(list)
    for sequence, frame in raw.items():
        msg = parser.decode(bytearray(frame))
        name, data = decoded[sequence]
        assert msg.get_type() == name and _fields(msg) == data
        seqs[(msg.get_srcSystem(), msg.get_srcComponent())].append(msg.get_seq())
    # The robot's frames carry their sequence numbers: none is missing from the file.
    robot_seqs = seqs[(m.ROBOT_SYSID, m.ROBOT_COMPID)]
    gaps = sum((b - a - 1) % 256 for a, b in itertools.pairwise(robot_seqs))
    assert gaps == 0 and robot_seqs
    # And every tick's state, from the first recorded to the last (LOOP_RATE 200 Hz),
    # through the balance and the goto: the counts are the robot's, not this machine's.
    ticks = sorted(d["time_usec"] for name, d in decoded.values() if name == "BALANCE_STATE")
    assert {b - a for a, b in itertools.pairwise(ticks)} == {5000}
    modes = {d["mode"] for name, d in decoded.values() if name == "BALANCE_STATE"}
    assert {int(m.BalanceMode.BALANCE), int(m.BalanceMode.GOTO)} <= modes

    contents = read_log(path)
    records = log_records(contents)
    assert not contents.truncated and contents.info["clock"] == "unix"
    assert contents.params["KF_R"] == pytest.approx(0.15)
    (recorder,) = [d for name, d in contents.metadata if name == "recorder"]
    counts = Counter(r.name for r in records)
    assert json.loads(recorder["by_type"]) == dict(counts)
    assert int(recorder["messages"]) == len(records) and recorder["dropped"] == "0"
    # The change after the start is a PARAM_VALUE; the commands show in the telemetry.
    kf_r = [r.fields["param_value"] for r in records if r.name == "PARAM_VALUE"]
    assert kf_r and any(v == pytest.approx(0.2) for v in kf_r)
    state = contents.tables["BALANCE_STATE"].columns
    modes = set(state["mode"].tolist())
    assert {m.BalanceMode.STARTUP, m.BalanceMode.BALANCE, m.BalanceMode.GOTO} <= modes
    assert state["x"][-1] == pytest.approx(0.3, abs=0.05)


def test_kill_9_loses_at_most_a_second(robot: Fixture, spawn: Fixture, tmp_path: Path) -> None:
    r = robot()
    path = tmp_path / "killed.mcap"
    rec = spawn(r.url, "record", str(path))
    rec.wait_for("recording")
    time.sleep(3.0)
    killed_at = time.time()
    rec.finish(signal.SIGKILL)
    contents = read_log(path)
    records = log_records(contents)
    assert contents.truncated and records
    last = max(rec.log_time_ns for rec in records) * 1e-9
    assert killed_at - last <= 1.0, f"{killed_at - last:.2f} s lost"


def test_a_restarted_robot_starts_a_new_segment(
    robot: Fixture, spawn: Fixture, tmp_path: Path
) -> None:
    first = robot()
    path = tmp_path / "restart.mcap"
    rec = spawn(first.url, "record", str(path))
    rec.wait_for("recording")
    time.sleep(3.0)  # the new robot's clock starts again from 0: well behind this one
    first.stop()
    # The same address again: the recorder's heartbeats reach the new robot, which then
    # streams to it.
    robot(listen=first.where)
    rec.wait_for("new segment", timeout=30)
    time.sleep(1.5)
    assert rec.finish() == 0
    contents = read_log(path)
    records = log_records(contents)
    segments = [d for name, d in contents.metadata if name == "segment"]
    assert len(segments) == 1 and segments[0]["index"] == "1"
    start = int(segments[0]["log_time_ns"])
    before = [r for r in records if r.name == "BALANCE_STATE" and r.log_time_ns < start]
    after = [r for r in records if r.name == "BALANCE_STATE" and r.log_time_ns >= start]
    assert before and after
    assert after[0].fields["time_usec"] < before[-1].fields["time_usec"]
    # The new robot's parameters were listed again into the recording.
    listed = {
        r.fields["param_id"] for r in records if r.name == "PARAM_VALUE" and r.log_time_ns >= start
    }
    assert "BAL_K1" in listed and len(listed) > 50


def _limit_file_size(limit: int) -> Callable[[], None]:
    def apply() -> None:
        # A small file-size limit stands in for a full disk: writes past it fail (EFBIG)
        # as they would with ENOSPC, and what was written before stays in the file.
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return apply


def test_a_full_disk_is_one_clear_line_and_the_file_stays_readable(
    robot: Fixture, gs: Fixture, tmp_path: Path
) -> None:
    r = robot()
    path = tmp_path / "full.mcap"
    proc = subprocess.run(
        [sys.executable, "-m", "groundstation.cli", "--connect", r.url, "record", str(path)],
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=_limit_file_size(96 * 1024),
    )
    assert proc.returncode == 1, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in proc.stderr
    assert str(path) in lines[0] and "file too large" in lines[0]
    contents = read_log(path)
    records = log_records(contents)
    assert contents.truncated and len(records) > 100
    # The robot and the link went on: another command still works.
    gs(r.url, "balance").ok()

    # /dev/full refuses every write with ENOSPC, the real full disk's error.
    ran = gs(r.url, "record", "/dev/full", timeout=120)
    assert ran.code == 1 and "disk full" in ran.one_error()
