"""`groundstation mission ...` and `groundstation fence ...` against `sim serve` over UDP
loopback: the robot's own lists (read by the test's observer through the protocol
client, a second implementation) are the check; files round-trip through the robot;
refusals are one line with the right exit status and leave the robot's lists as they
were."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from groundstation.missionfile import read_mission_file
from protocol import messages as m
from protocol.services.mission_items import MAV_MISSION_TYPE_FENCE
from tests.plan_ids import crc_of

Fixture = Callable[..., Any]


def test_upload_download_fence_and_refusals_from_the_cli(
    robot: Fixture, gs: Fixture, observe: Fixture, tmp_path: Path
) -> None:
    r = robot()
    obs = observe(r.url)
    square = tmp_path / "square.csv"
    square.write_text("north,east,speed\n2,0,0.5\n2,2\n0,2\n0,0\n")
    assert gs(r.url, "mission", "upload", str(square)).ok() == (
        f"mission: uploaded 5 items from {square}\n"
    )
    stored, _current = obs.conn.mission_download()
    assert stored == read_mission_file(square).mission

    # Read back as QGC WPL 110 (home as item 0) and as a .plan; the .plan uploaded again
    # gives the same mission (the formats' other round trips: test_missionfile).
    wpl = tmp_path / "back.waypoints"
    assert "mission: 5 items" in gs(r.url, "mission", "download", str(wpl)).ok()
    assert read_mission_file(wpl).mission == stored
    lines = wpl.read_text().splitlines()
    assert lines[0] == "QGC WPL 110" and lines[1].startswith("0\t1\t0\t16\t")

    # The robot's id of its mission (MISSION_CURRENT's, in mission status) is the CRC32
    # of its items, computed here a second time from what the observer read back.
    held = obs.conn.mission_list()
    assert held.opaque_id == crc_of(held.items) != 0
    status = gs(r.url, "mission", "status").ok().splitlines()
    assert status == [
        "mission: 5 items, current 0, not started",
        "fence: none",
        f"plan ids: mission id {held.opaque_id:#010x}, fence id 0x00000000",
    ]

    # A fence of 1 m: the square's corners are outside it, refused with the item and line.
    assert gs(r.url, "fence", "set", "--radius", "1").ok() == (
        "fence: set, a circle of 1 m about the start\n"
    )
    assert obs.conn.mission_download(MAV_MISSION_TYPE_FENCE)[0][0].param1 == 1.0
    refused = gs(r.url, "mission", "upload", str(square))
    assert refused.code == 1
    assert refused.one_error() == (
        "groundstation: error: mission upload refused (MAV_MISSION_DENIED): item 1:"
        " N 2.00 E 0.00 m is outside the fence (circle of 1 m about N 0 E 0)"
        f" ({square} line 2)"
    )
    assert obs.conn.mission_download()[0] == stored  # the previous mission stays
    polygon = tmp_path / "poly.csv"
    polygon.write_text("-1,-1\n3,-1\n3,3\n-1,3\n")
    gs(r.url, "fence", "set", "--radius", "3", "--polygon", str(polygon)).ok()
    status = gs(r.url, "mission", "status").ok().splitlines()
    assert status[1] == (
        "fence: circle of 3 m about N 0 E 0 and polygon of 4 vertices (items 1..4)"
    )
    fence_id = obs.conn.mission_list(MAV_MISSION_TYPE_FENCE).opaque_id
    assert status[2] == f"plan ids: mission id {held.opaque_id:#010x}, fence id {fence_id:#010x}"
    # The corner N 2 E 2 is 2.83 m from the start: inside the 3 m circle, but within
    # FENCE_MARGIN (0.3 m) of it, where the robot stops short: refused like a point
    # outside, with its item, line and why; the mission held stays.
    margin = gs(r.url, "mission", "upload", str(square))
    assert margin.code == 1
    assert margin.one_error() == (
        "groundstation: error: mission upload refused (MAV_MISSION_DENIED): item 2:"
        " N 2.00 E 2.00 m is 0.17 m inside the fence (circle of 3 m about N 0 E 0), within"
        " FENCE_MARGIN 0.3 m: the robot stops that far inside and would not reach it"
        f" ({square} line 3)"
    )
    assert obs.conn.mission_download()[0] == stored
    gs(r.url, "fence", "set", "--radius", "3.5", "--polygon", str(polygon)).ok()
    gs(r.url, "mission", "upload", str(square)).ok()

    # A .plan carries its geoFence down and up with it.
    plan = tmp_path / "with-fence.plan"
    gs(r.url, "mission", "download", str(plan)).ok()
    gs(r.url, "fence", "clear").ok()
    assert "and a fence of 5 items" in gs(r.url, "mission", "upload", str(plan)).ok()
    assert len(obs.conn.mission_download(MAV_MISSION_TYPE_FENCE)[0]) == 5
    assert obs.conn.mission_download()[0] == stored

    # Items the robot does not take: refused with which, exit 1, the mission intact.
    loiter = tmp_path / "loiter.waypoints"
    loiter.write_text(
        "QGC WPL 110\n"
        "0\t1\t0\t16\t0\t0\t0\t0\t0\t0\t0\t1\n"
        "1\t0\t1\t16\t0\t0\t0\t0\t1\t0\t0\t1\n"
        "2\t0\t1\t19\t5\t0\t0\t0\t1\t1\t0\t1\n"
    )
    unsupported = gs(r.url, "mission", "upload", str(loiter))
    assert unsupported.code == 1
    assert "(MAV_MISSION_UNSUPPORTED): item 1: NAV_LOITER_TIME (19) is not supported" in (
        unsupported.one_error()
    )
    assert f"({loiter} line 4)" in unsupported.one_error()
    assert obs.conn.mission_download()[0] == stored

    # A bad line: exit 2, its number, nothing sent.
    bad = tmp_path / "bad.csv"
    bad.write_text("1,0\n1,1\n2,two\n")
    wrong = gs(r.url, "mission", "upload", str(bad))
    assert wrong.code == 2
    assert wrong.one_error() == f"groundstation: error: {bad}:3: '2,two': 'two' is not a number"

    # A mission started while the robot does not balance: refused, with why.
    idle = gs(r.url, "mission", "start")
    assert idle.code == 1
    assert idle.one_error() == (
        "groundstation: error: MISSION_START denied: mission start: the robot is in IDLE:"
        " balance first"
    )

    gs(r.url, "mission", "clear").ok()
    assert obs.conn.mission_download()[0] == []


def test_no_robot_is_exit_3_and_no_fence_given_is_exit_2(gs: Fixture, tmp_path: Path) -> None:
    square = tmp_path / "square.csv"
    square.write_text("1,0\n")
    silent = gs("udpout:127.0.0.1:9", "mission", "upload", str(square))
    assert silent.code == 3
    assert "mission upload: no MISSION_REQUEST for the 1 items within 6 s" in silent.one_error()
    nothing = gs("udpout:127.0.0.1:9", "fence", "set")
    assert nothing.code == 2
    assert nothing.one_error() == (
        "groundstation: error: fence set: give --radius R, --polygon FILE, or both"
    )


def test_run_pause_resume_and_return_from_the_cli(
    robot: Fixture, gs: Fixture, observe: Fixture, tmp_path: Path
) -> None:
    """A mission run from the terminal, judged by the robot's own MISSION_CURRENT and
    LOCAL_POSITION_NED (the observer's Connection): paused, it holds at its current item;
    started again, it completes; `rtl` brings it back within MIS_ACCEPT of the start."""
    r = robot()
    obs = observe(r.url)
    legs = tmp_path / "legs.csv"
    # Three legs at 0.3 m/s: some 12 s, so that the pause, a process start later, finds
    # it running however loaded the machine.
    legs.write_text("0.6,0,0.3\n0.6,0.6\n0,0.6\n")

    def current() -> tuple[int, int]:
        msg = obs.latest(m.MissionCurrent)
        return int(msg.seq), int(msg.mission_state)

    gs(r.url, "balance", "--wait").ok()
    gs(r.url, "mission", "upload", str(legs)).ok()
    assert gs(r.url, "mission", "start").ok() == "mission: started\n"
    assert gs(r.url, "mission", "pause").ok() == "mission: paused\n"
    status = gs(r.url, "mission", "status").ok().splitlines()
    # Item 0 sets the speed; where the pause caught it, 1, 2 or 3, it stays.
    held = current()
    assert held[1] == m.dialect.MISSION_STATE_PAUSED and held[0] in (1, 2, 3)
    assert status[0] == f"mission: 4 items, current {held[0]}, paused"
    gs(r.url, "mission", "start").ok()

    deadline = time.monotonic() + 60
    while current()[1] != m.dialect.MISSION_STATE_COMPLETE:
        assert time.monotonic() < deadline, f"mission not complete: {current()}"
    at = obs.latest(m.LocalPositionNed)
    assert math.hypot(at.x - 0.0, at.y - 0.6) < 0.08
    assert gs(r.url, "rtl").ok() == "rtl: accepted\n"
    deadline = time.monotonic() + 60
    while True:
        beat = obs.latest(m.Heartbeat)
        if beat.custom_mode & 0xFF == m.BalanceMode.BALANCE:
            break
        assert time.monotonic() < deadline, "never back from RTL"
    at = obs.latest(m.LocalPositionNed)
    assert math.hypot(at.x, at.y) < 0.08
