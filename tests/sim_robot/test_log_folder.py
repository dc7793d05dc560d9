"""The robot's log folder: one log per arming, ids oldest first, the cap kept by removing
the oldest finished logs, never the one being written. Checked against the files on
disk, and by the robot's own shell on a virtual clock (arming starts a log, disarming
finishes it)."""

from __future__ import annotations

from pathlib import Path

import pytest

from protocol import messages as m
from protocol.endpoint import Endpoint
from protocol.links import open_link, reaching_url
from protocol.log import read_log
from sim_robot.lockstep import Robot
from sim_robot.log_folder import LogFolder, LogFolderError
from sim_robot.params import RobotParams
from sim_robot.realtime import RobotServer


def _fill(folder: LogFolder, ticks: int) -> None:
    params = RobotParams()
    robot = Robot(params, 0)
    writer = folder.start(params, {"mode": "test"})
    for _ in range(ticks):
        writer.write_columns(robot.run(1))
    folder.finish()


def test_one_log_per_start_ids_oldest_first(tmp_path: Path) -> None:
    clock = iter(range(1_700_000_000, 1_800_000_000, 60))
    folder = LogFolder(tmp_path / "logs", clock=lambda: next(clock))
    for _ in range(3):
        _fill(folder, 50)
    entries = folder.entries()
    files = sorted((tmp_path / "logs").glob("*.mcap"))
    assert [e.id for e in entries] == [1, 2, 3]
    assert [e.size for e in entries] == [f.stat().st_size for f in files]
    assert [e.time_utc for e in entries] == [1_700_000_000, 1_700_000_060, 1_700_000_120]
    assert folder.read(2, 0, 10**9) == files[1].read_bytes()
    assert len(read_log(files[0]).table("BALANCE_STATE")) == 50


def test_the_cap_removes_the_oldest_finished_logs_first(tmp_path: Path) -> None:
    folder = LogFolder(tmp_path, max_bytes=10**9)
    for _ in range(4):
        _fill(folder, 100)
    sizes = [e.size for e in folder.entries()]
    names = [f.name for f in sorted(tmp_path.glob("*.mcap"))]
    folder.max_bytes = sizes[-1] + sizes[-2]  # room for the two newest
    folder.enforce_cap()
    assert [e.size for e in folder.entries()] == sizes[-2:]
    assert folder.removed == names[:2]
    # The log being written stays, whatever the cap; erase leaves it too.
    folder.max_bytes = 1
    writer = folder.start(RobotParams(), {})
    writer.write_columns(Robot(RobotParams(), 0).run(10))
    assert [e.writing for e in folder.entries()] == [True]
    assert folder.erase() == 0
    folder.finish()
    assert folder.entries() == []  # finished, it is over the cap: removed at once


def test_a_file_for_a_folder_is_refused(tmp_path: Path) -> None:
    (tmp_path / "f").write_text("")
    with pytest.raises(LogFolderError, match=r"not a folder|cannot make"):
        LogFolder(tmp_path / "f")


def test_the_robot_starts_a_log_when_it_arms_and_finishes_it_when_it_disarms(
    tmp_path: Path,
) -> None:
    params = RobotParams()
    now = [0.0]
    link = open_link("udpin:127.0.0.1:0")
    client = Endpoint(open_link(reaching_url(link.url)), 255, 190)
    folder = LogFolder(tmp_path)
    try:
        server = RobotServer(
            Robot(params, 0),
            Endpoint(link, 1, 1, clock=lambda: now[0]),
            clock=lambda: now[0],
            log_folder=folder,
        )

        def run(seconds: float) -> None:
            for _ in range(round(seconds * params.loop_rate_hz)):
                server.tick(now[0])
                now[0] += 1.0 / params.loop_rate_hz

        run(0.5)
        assert folder.entries() == []  # disarmed: no log
        server.robot.balance()
        run(2.0)
        assert [e.writing for e in folder.entries()] == [True]
        server.robot.stop()
        run(0.5)
        entries = folder.entries()
        assert [e.writing for e in entries] == [False]
        modes = read_log(folder.path_of(1)).table("BALANCE_STATE").columns["mode"]  # type: ignore[arg-type]
        assert int(modes[0]) == int(m.BalanceMode.STARTUP)
        assert int(modes[-1]) != int(m.BalanceMode.IDLE)
        assert len(modes) == pytest.approx(2.0 * params.loop_rate_hz, abs=2)
    finally:
        folder.close()
        client.link.close()
        link.close()
