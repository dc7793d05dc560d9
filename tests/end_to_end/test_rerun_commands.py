"""``--rerun MODE`` on the commands against `sim serve`: the .rrd read back with rerun's
own reader (``rerun.chunk.RrdReader``), the MCAP of the same process beside it.

- ``record --rerun save=``: every BALANCE_STATE the process recorded is a row of the
  entities it feeds, at the same robot times, and the blueprint is in the file.
- ``record --rerun connect=`` to a closed port, and to a port that accepts connections
  but never speaks (a viewer that hangs): the recording holds every frame the robot sent
  (its sequence numbers show no gap), the command exits 0, and the feed's counts say
  what became of the messages.
- ``log compare A B --rerun save=``: both runs under their own entity prefix.

The robot is stopped before the recording is: then both consumers of the process have
seen exactly the same messages, and their counts can be compared exactly.
"""

from __future__ import annotations

import base64
import json
import math
import re
import signal
import socket
import time
from collections import Counter
from collections.abc import Callable, Iterator
from itertools import pairwise
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader

from groundstation.rerun import blueprint as bp
from groundstation.rerun import entities as e
from groundstation.rerun import robot3d
from groundstation.rerun.mapping import MAPPED_TYPES
from groundstation.rerun.readback import scalar_column, summarize
from groundstation.rerun.sink import free_port
from groundstation.rerun.timebase import RECEIVE_TIME, ROBOT_TIME
from protocol import messages as m
from protocol.log import RAW_TOPIC, log_records, read_log

Fixture = Callable[..., Any]
RECORD_S = 3.0
SUMMARY = re.compile(r"rerun: ([\d,]+) messages sent, ([\d,]+) dropped")
STATE_ENTITIES = (
    e.PITCH.path,
    e.PITCH_ACCEL.path,
    e.POSITION.path,
    e.YAW.path,
    e.TORQUE_LEFT.path,
    e.INNOVATION_BOUND,
    robot3d.ROBOT,
    robot3d.BODY,
)


def _robot_gaps(path: Path) -> tuple[int, int]:
    """(frames, missing) of the robot's frames in a recording, from their sequence numbers."""
    parser = m.MAVLink(None)
    seqs = []
    with open(path, "rb") as f:
        for _, _, message in make_reader(f).iter_messages(topics=[RAW_TOPIC]):
            msg = parser.decode(bytearray(base64.b64decode(json.loads(message.data)["frame"])))
            if msg.get_srcSystem() == m.ROBOT_SYSID:
                seqs.append(msg.get_seq())
    return len(seqs), sum((b - a - 1) % 256 for a, b in pairwise(seqs))


def _record(
    robot: Fixture, observe: Fixture, spawn: Fixture, tmp_path: Path, mode: str
) -> tuple[Path, str]:
    """``record FILE --rerun MODE`` for RECORD_S of the robot's time; the robot is
    stopped first, then the recording. The file and what the command printed."""
    r = robot()
    obs = observe(r.url)
    path = tmp_path / "session.mcap"
    rec = spawn(r.url, "record", str(path), "--rerun", mode)
    rec.wait_for("rerun: ")
    obs.wait_robot_s(RECORD_S)
    obs.close()
    r.stop()
    time.sleep(0.3)  # the last frames the robot sent, through both consumers
    assert rec.finish(signal.SIGINT) == 0, rec.text()
    return path, rec.text()


def _sent_dropped(out: str) -> tuple[int, int]:
    found = SUMMARY.search(out)
    assert found is not None, out
    sent, dropped = (int(g.replace(",", "")) for g in found.groups())
    return sent, dropped


def test_record_saves_the_stream_it_records(
    robot: Fixture, observe: Fixture, spawn: Fixture, tmp_path: Path
) -> None:
    rrd = tmp_path / "session.rrd"
    path, out = _record(robot, observe, spawn, tmp_path, f"save={rrd}")
    assert f"rerun: saving to {rrd}" in out
    contents = read_log(path)
    records = log_records(contents)
    counts = Counter(r.name for r in records)
    mapped = sum(counts[name] for name in MAPPED_TYPES)
    assert _sent_dropped(out) == (mapped, 0)
    assert counts["BALANCE_STATE"] >= 200 * RECORD_S  # RECORD_S of the robot's time

    got = summarize(rrd)
    for entity in STATE_ENTITIES:
        assert got.rows[entity] == counts["BALANCE_STATE"], entity
        assert got.timelines[entity] == {ROBOT_TIME, RECEIVE_TIME}, entity
    assert got.rows[e.PITCH_TRUE.path] == counts["BALANCE_TRUTH"]
    assert {name for _cls, name in got.views} == set(bp.ALL_VIEWS)
    # The plotted pitch is the recorded one in degrees, at the robot's own times.
    state = contents.tables["BALANCE_STATE"].columns
    t, pitch = scalar_column(rrd, e.PITCH.path, ROBOT_TIME)
    order = np.argsort(state["time_usec"], kind="stable")
    np.testing.assert_array_equal(t, state["time_usec"][order] * 1000)
    np.testing.assert_allclose(pitch, state["pitch"][order] * 180 / math.pi, rtol=1e-12)
    assert not contents.truncated


def test_record_with_no_viewer_keeps_every_frame_and_counts_the_drops(
    robot: Fixture, observe: Fixture, spawn: Fixture, tmp_path: Path
) -> None:
    port = free_port()  # nothing listens there
    path, out = _record(robot, observe, spawn, tmp_path, f"connect={port}")
    assert "no Rerun viewer answers" in out and "going on without it" in out
    contents = read_log(path)
    records = log_records(contents)
    counts = Counter(r.name for r in records)
    # Nothing reached Rerun, and every message it would have shown is counted.
    assert _sent_dropped(out) == (0, sum(counts[name] for name in MAPPED_TYPES))
    frames, missing = _robot_gaps(path)
    assert missing == 0 and frames >= 200 * RECORD_S  # BALANCE_STATE alone is 200 a second
    assert re.search(r"recorded \d+ messages in [\d.]+ s \(\d+/s\), 0 dropped", out)


@pytest.fixture
def silent_viewer() -> Iterator[int]:
    """A port that accepts connections (the kernel completes them) but never answers:
    a viewer that hangs."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        s.listen(16)
        yield int(s.getsockname()[1])


def test_record_to_a_viewer_that_hangs_keeps_every_frame_and_exits(
    robot: Fixture, observe: Fixture, spawn: Fixture, tmp_path: Path, silent_viewer: int
) -> None:
    path, out = _record(robot, observe, spawn, tmp_path, f"connect={silent_viewer}")
    contents = read_log(path)
    records = log_records(contents)
    counts = Counter(r.name for r in records)
    sent, dropped = _sent_dropped(out)
    # Handed to rerun-sdk's buffer (which never drains), or dropped: none is lost unsaid.
    assert sent + dropped == sum(counts[name] for name in MAPPED_TYPES)
    # rerun-sdk's connect returns at once or waits on the silent peer: either the stream
    # opened and the end says the viewer did not take it, or it is said not to open.
    url = f"rerun+http://127.0.0.1:{silent_viewer}/proxy"
    if f"rerun: streaming to the viewer at {url}" in out:
        assert "the viewer did not take them all" in out
    else:
        assert f"connect={url} did not open" in out and sent == 0
    frames, missing = _robot_gaps(path)
    assert missing == 0 and frames >= 200 * RECORD_S  # BALANCE_STATE alone is 200 a second


@pytest.mark.parametrize(
    ("command", "mode", "says"),
    [
        (("record", "TMP/x.mcap"), "save=TMP/x.txt", "a Rerun recording is a .rrd file"),
        (("monitor",), "bogus", "unknown Rerun mode 'bogus'"),
        (("drive",), "connect=host:0", "port must be a number in 1..65535"),
        (("log", "compare", "a.mcap"), "save=/nowhere/x.rrd", "no folder /nowhere"),
    ],
)
def test_a_bad_mode_is_one_line_and_a_usage_error(
    gs: Fixture, tmp_path: Path, command: tuple[str, ...], mode: str, says: str
) -> None:
    # Refused before anything is opened: no robot is needed, and no file is written.
    args = [a.replace("TMP", str(tmp_path)) for a in (*command, "--rerun", mode)]
    ran = gs(None, *args)
    assert ran.code == 2 and says in ran.one_error()
    assert not list(tmp_path.iterdir())
