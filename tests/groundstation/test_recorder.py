"""The recorder fed by hand, writing real MCAP files: a quiet link is flushed from tick,
a restart is a segment, a failing disk is one clear error with the file still readable."""

from __future__ import annotations

from pathlib import Path

import pytest

from groundstation.recorder import Recorder, RecordingError, open_recording
from protocol import messages as m
from protocol.client import Received
from protocol.errors import LogError
from protocol.links import Peer
from protocol.log import log_records, read_log

T0 = 1_800_000_000.0
PEER = Peer("udp", "127.0.0.1:14550")


class Frames:
    """Messages as the robot packs them and the ground station decodes them."""

    def __init__(self) -> None:
        self.packer = m.MAVLink(None, m.ROBOT_SYSID, m.ROBOT_COMPID)
        self.parser = m.MAVLink(None)

    def received(self, t: float, msg: m.Message) -> Received:
        frame = msg.pack(self.packer)
        self.packer.seq = (self.packer.seq + 1) % 256
        return Received(t, PEER, self.parser.decode(bytearray(frame)))

    def loop(self, t: float, boot_s: float) -> Received:
        return self.received(
            t, m.BalanceLoop(round(boot_s * 1e6), 200.0, 5000.0, 50.0, 90.0, 4.0, 1, 0)
        )


def test_a_quiet_link_is_flushed_from_tick(tmp_path: Path) -> None:
    path = tmp_path / "quiet.mcap"
    rec = Recorder(open_recording(path, source="test", params={"KF_R": 0.15}), path=path)
    frames = Frames()
    for k in range(20):
        rec.feed(frames.loop(T0 + 0.01 * k, 10.0 + 0.01 * k))
    # Nothing arrives any more; half a second later the tick flushes what waits.

    def on_disk() -> int:
        try:
            return len(log_records(read_log(path)))
        except LogError:  # not even a first chunk yet
            return 0

    rec.tick(T0 + 0.1)
    assert on_disk() < 20
    rec.tick(T0 + 0.7)
    contents = read_log(path)  # the file is not finished: read as a killed one
    records = log_records(contents)
    assert contents.truncated and len(records) == 20
    assert contents.params == {"KF_R": 0.15}
    rec.close()
    contents = read_log(path)
    records = log_records(contents)
    assert not contents.truncated
    (meta,) = [d for name, d in contents.metadata if name == "recorder"]
    assert meta["messages"] == "20" and meta["by_type"] == '{"BALANCE_LOOP": 20}'


def test_a_restart_is_a_new_segment(tmp_path: Path) -> None:
    path = tmp_path / "segments.mcap"
    segments: list[int] = []
    rec = Recorder(open_recording(path, source="test", params=None), on_segment=segments.append)
    frames = Frames()
    rec.feed(frames.loop(T0, 100.0))
    rec.feed(frames.loop(T0 + 1, 101.0))
    rec.feed(frames.loop(T0 + 2, 0.5))  # booted again
    rec.feed(frames.loop(T0 + 3, 1.5))
    rec.close()
    assert segments == [1]
    contents = read_log(path)
    records = log_records(contents)
    (segment,) = [d for name, d in contents.metadata if name == "segment"]
    assert segment == {
        "index": "1",
        "log_time_ns": str(int((T0 + 2) * 1e9)),
        "boot_s": "0.5",
        "previous_boot_s": "101.0",
    }
    assert len(records) == 4 and contents.raw_frames == 4


def test_a_full_disk_stops_the_recording_with_one_clear_error(tmp_path: Path) -> None:
    rec = Recorder(
        open_recording(Path("/dev/full"), source="test", params=None), path=Path("/dev/full")
    )
    frames = Frames()
    with pytest.raises(
        RecordingError, match=r"^cannot write /dev/full: disk full; recording stopped"
    ):
        for k in range(100_000):
            rec.feed(frames.loop(T0 + 0.001 * k, 0.001 * k))
            rec.tick(T0 + 0.001 * k)
    with pytest.raises(RecordingError):
        rec.feed(frames.loop(T0, 0.0))
    rec.close()  # closing a failed recording is harmless


def test_an_unwritable_path_is_refused() -> None:
    with pytest.raises(RecordingError, match=r"cannot write log /nonexistent/x\.mcap"):
        open_recording(Path("/nonexistent/x.mcap"), source="test", params=None)
