"""The real-time robot's mission and fence, reached over loopback UDP by the ground
station's Connection: what it stores, what it refuses (with which item, and the
MISSION_ACK's kind), and the origin it reports. Checked against the lists sent, the
contract's flat earth (:mod:`protocol.robot.mission`) and the robot's own plan."""

from __future__ import annotations

import math
import queue
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from analysis.legs import mission_legs
from analysis.load import load_log
from protocol import messages as m
from protocol.client import Connection
from protocol.errors import MissionError
from protocol.robot.mission import Origin
from protocol.services import MissionItem
from protocol.services.mission_items import (
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_FRAME_LOCAL_NED,
    MAV_FRAME_MISSION,
    MAV_MISSION_TYPE_FENCE,
)
from sim_robot.onboard_log import open_onboard_log
from sim_robot.params import RobotParams
from sim_robot.realtime import RobotServer, running_robot

WP = m.dialect.MAV_CMD_NAV_WAYPOINT
SPEED = m.dialect.MAV_CMD_DO_CHANGE_SPEED
RTL = m.dialect.MAV_CMD_NAV_RETURN_TO_LAUNCH
CIRCLE = m.dialect.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION


@pytest.fixture(scope="module")
def robot() -> Iterator[tuple[RobotServer, Connection]]:
    with running_robot() as (server, url), Connection(url) as conn:
        conn.wait_heartbeat()
        yield server, conn


def local(north: float, east: float) -> MissionItem:
    return MissionItem(WP, MAV_FRAME_LOCAL_NED, x=round(north * 1e4), y=round(east * 1e4))


def square() -> list[MissionItem]:
    return [
        MissionItem(SPEED, MAV_FRAME_MISSION, param1=1, param2=0.4),
        local(1, 0),
        local(1, 1),
        local(0, 1),
        MissionItem(RTL, MAV_FRAME_MISSION),
    ]


def requested(conn: Connection, cls: type[m.Message], msg_id: int) -> m.Message:
    sub = conn.subscribe(cls)
    try:
        assert conn.command(m.Cmd.REQUEST_MESSAGE, msg_id).accepted
        while True:
            got = sub.get(5.0).msg
            if got.get_srcSystem() == m.ROBOT_SYSID:
                return got
    except queue.Empty:
        raise AssertionError(f"no {cls.msgname}") from None
    finally:
        conn.unsubscribe(sub)


def test_a_mission_is_stored_read_back_and_planned(robot: tuple[RobotServer, Connection]) -> None:
    server, conn = robot
    conn.mission_clear(255)
    conn.mission_upload(square())
    items, current = conn.mission_download()
    assert items == square() and current == 0
    plan = server.missions.plan
    assert [(w.seq, w.north_m, w.east_m, w.speed_m_s) for w in plan] == [
        (1, 1.0, 0.0, pytest.approx(0.4)),
        (2, 1.0, 1.0, pytest.approx(0.4)),
        (3, 0.0, 1.0, pytest.approx(0.4)),
        (4, 0.0, 0.0, pytest.approx(0.4)),
    ]
    assert plan[-1].home


def test_unsupported_items_are_refused_with_which(robot: tuple[RobotServer, Connection]) -> None:
    _server, conn = robot
    conn.mission_clear(255)
    conn.mission_upload(square())
    loiter = MissionItem(m.dialect.MAV_CMD_NAV_LOITER_UNLIM, MAV_FRAME_LOCAL_NED)
    with pytest.raises(MissionError) as refused:
        conn.mission_upload([local(1, 0), loiter])
    assert refused.value.result == m.dialect.MAV_MISSION_UNSUPPORTED
    assert "item 1: NAV_LOITER_UNLIM (17) is not supported in a mission" in str(refused.value)
    body = MissionItem(WP, m.dialect.MAV_FRAME_BODY_FRD)
    with pytest.raises(MissionError) as frame:
        conn.mission_upload([body])
    assert frame.value.result == m.dialect.MAV_MISSION_UNSUPPORTED_FRAME
    assert "item 0: NAV_WAYPOINT in MAV_FRAME_BODY_FRD" in str(frame.value)
    too_fast = MissionItem(SPEED, MAV_FRAME_MISSION, param1=1, param2=50)
    with pytest.raises(MissionError, match="item 0: speed 50 m/s") as fast:
        conn.mission_upload([too_fast, local(1, 0)])
    assert fast.value.result == m.dialect.MAV_MISSION_INVALID_PARAM2
    # The mission stored before each refusal is still there.
    assert conn.mission_download()[0] == square()


def test_the_fence_bounds_what_is_uploaded(robot: tuple[RobotServer, Connection]) -> None:
    server, conn = robot
    conn.mission_clear(255)
    conn.mission_upload([MissionItem(CIRCLE, MAV_FRAME_LOCAL_NED, param1=3.0)], 1)
    assert server.missions.fence.describe() == "circle of 3 m about N 0 E 0"
    with pytest.raises(MissionError) as outside:
        conn.mission_upload([local(1, 0), local(2, 2.5)])
    assert outside.value.result == m.dialect.MAV_MISSION_DENIED
    assert "item 1: N 2.00 E 2.50 m is outside the fence (circle of 3 m" in str(outside.value)
    # A fence the robot stands outside of is refused, with where it is.
    far = MissionItem(CIRCLE, MAV_FRAME_LOCAL_NED, x=100000, param1=2.0)
    with pytest.raises(MissionError, match=r"the robot is at N 0\.00 E 0\.00 m, outside"):
        conn.mission_upload([far], 1)
    assert conn.mission_download(1)[0] == [MissionItem(CIRCLE, MAV_FRAME_LOCAL_NED, param1=3.0)]
    conn.mission_clear(1)
    assert server.missions.fence.describe() == "no fence"


def test_latitude_and_longitude_are_placed_about_the_origin_it_reports(
    robot: tuple[RobotServer, Connection],
) -> None:
    server, conn = robot
    conn.mission_clear(255)
    try:
        conn.param_set("MIS_ORIGIN_LAT", 47.3977418)
        conn.param_set("MIS_ORIGIN_LON", 8.5455939)
        home = requested(conn, m.HomePosition, m.HomePosition.id)
        origin = requested(conn, m.GpsGlobalOrigin, m.GpsGlobalOrigin.id)
        # The parameter holds float32; the origin reported is that value in 1e-7 deg.
        assert abs(home.latitude - 473977418) < 30 and abs(home.longitude - 85455939) < 30
        assert (origin.latitude, origin.longitude) == (home.latitude, home.longitude)
        # 10 m north, 5 m east, placed as a planner places it about that origin.
        o = Origin(home.latitude, home.longitude)
        lat, lon = o.to_global(10.0, 5.0)
        item = MissionItem(WP, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, x=lat, y=lon, param4=math.nan)
        conn.mission_upload([item])
        (wp,) = server.missions.plan
        assert wp.north_m == pytest.approx(10.0, abs=0.01)
        assert wp.east_m == pytest.approx(5.0, abs=0.01)
        assert conn.mission_download()[0] == [item]
    finally:
        conn.param_set("MIS_ORIGIN_LAT", 0.0)
        conn.param_set("MIS_ORIGIN_LON", 0.0)


def test_the_flat_earth_is_a_metre_per_metre() -> None:
    """Against the closed form: a degree of latitude is R pi / 180 m; of longitude, that
    times cos(latitude)."""
    o = Origin.from_degrees(60.0, 10.0)
    per_deg = 6378137.0 * math.pi / 180
    assert o.to_local(o.lat_e7 + 10_000_000, o.lon_e7) == pytest.approx((per_deg, 0.0))
    assert o.to_local(o.lat_e7, o.lon_e7 + 10_000_000) == pytest.approx((0.0, per_deg / 2))
    assert o.to_local(*o.to_global(123.4, -56.7)) == pytest.approx((123.4, -56.7), abs=0.01)
    # Across the antimeridian.
    east = Origin.from_degrees(0.0, 179.99999)
    assert east.to_local(*east.to_global(0.0, 5.0)) == pytest.approx((0.0, 5.0), abs=0.01)


def test_a_mission_runs_from_start_to_end_and_back(tmp_path: Path) -> None:
    """A seeded closed-loop run with asserted bounds: each waypoint reached within its
    acceptance radius (MISSION_ITEM_REACHED in order), MISSION in HEARTBEAT while it
    runs, in HEARTBEAT and BALANCE_STATE alike, a pause that holds and a start that
    resumes at the current item, the start point at the end (the robot's own
    LOCAL_POSITION_NED). Its on-board log holds the mission's items, current item and
    reached items, so that its legs are read back from it (:mod:`analysis.legs`)."""
    log_path = tmp_path / "onboard.mcap"
    log = open_onboard_log(log_path, RobotParams(), {"mode": "realtime"})
    with (
        log,
        running_robot(start="balance", log=log) as (server, url),
        Connection(url) as conn,
    ):
        conn.wait_heartbeat()
        # Not balancing yet (the start-up hold): refused, with why.
        early = conn.command(m.Cmd.MISSION_START, 0)
        assert not early.accepted and "balance first" in early.reason
        deadline = time.monotonic() + 30
        while server.robot.mode != m.BalanceMode.BALANCE:
            assert time.monotonic() < deadline, "never balanced"
            time.sleep(0.1)
        refused = conn.command(m.Cmd.MISSION_START, 0)
        assert not refused.accepted and "no mission stored" in refused.reason
        accept = MissionItem(WP, MAV_FRAME_LOCAL_NED, x=6000, param2=0.08)
        mission = [
            MissionItem(SPEED, MAV_FRAME_MISSION, param1=1, param2=0.4),
            accept,
            local(0.6, 0.6),
            MissionItem(RTL, MAV_FRAME_MISSION),
        ]
        fence = [MissionItem(CIRCLE, MAV_FRAME_LOCAL_NED, param1=3.0)]
        conn.mission_upload(fence, MAV_MISSION_TYPE_FENCE)
        conn.mission_upload(mission)
        reached = conn.subscribe(
            m.MissionItemReached, m.Heartbeat, m.LocalPositionNed, m.BalanceState
        )
        assert conn.command(m.Cmd.MISSION_START, 0).accepted
        seen: list[int] = []
        modes_seen: set[int] = set()
        state_modes: set[int] = set()
        paused = False
        position = None
        while len(seen) < 3:
            got = reached.get(60.0).msg
            if isinstance(got, m.Heartbeat):
                modes_seen.add(got.custom_mode & 0xFF)
            elif isinstance(got, m.BalanceState):
                state_modes.add(int(got.mode))
            elif isinstance(got, m.LocalPositionNed):
                position = (got.x, got.y)
            else:
                seen.append(int(got.seq))
                if int(got.seq) == 1 and not paused:
                    # Paused after the first point: it holds, then resumes at item 2.
                    assert conn.command(m.Cmd.DO_PAUSE_CONTINUE, 0).accepted
                    paused = True
                    assert server.runner.phase.value == "paused"
                    assert conn.mission_current is not None
                    assert conn.command(m.Cmd.DO_PAUSE_CONTINUE, 1).accepted
        assert seen == [1, 2, 3]
        assert int(m.BalanceMode.MISSION) in modes_seen
        # BALANCE_STATE says what HEARTBEAT says: the mission, never the motions it is
        # made of (a drive, and a turn in BALANCE), while it runs (RTL, item 3, is
        # MISSION's own last item here; a hold after the pause is BALANCE).
        assert int(m.BalanceMode.MISSION) in state_modes
        assert int(m.BalanceMode.DRIVE) not in state_modes
        assert int(m.BalanceMode.DRIVE) not in modes_seen
        assert position is not None
        # The last item returns to the start: within the default acceptance radius.
        north, east = server.position()
        assert math.hypot(north, east) <= server.robot.params.mis_accept_m + 0.01
        deadline = time.monotonic() + 5
        while server.runner.phase.value != "complete":
            assert time.monotonic() < deadline, server.runner.phase
            time.sleep(0.05)
        assert server.runner.status()[0] == m.dialect.MISSION_STATE_COMPLETE
    onboard = load_log(log_path)
    lists = onboard.tables["MISSION_ITEM_INT"].columns
    kinds = set(zip(lists["mission_type"].tolist(), lists["command"].tolist(), strict=True))
    assert (1, CIRCLE) in kinds and (0, WP) in kinds  # the fence it kept, the mission it ran
    legs = mission_legs(onboard)
    assert [leg.seq for leg in legs.legs] == [1, 2, 3], legs.note
    ends = [(leg.to_north_m, leg.to_east_m) for leg in legs.legs]
    assert ends == [(0.6, 0.0), (pytest.approx(0.6), pytest.approx(0.6)), (0.0, 0.0)]
    accepts = (0.08, server.robot.params.mis_accept_m, server.robot.params.mis_accept_m)
    for leg, accept in zip(legs.legs, accepts, strict=True):
        assert leg.miss_m <= accept + 0.01 and leg.cross_track_max_m < 0.1


def test_a_point_far_from_the_start_is_a_planning_slip() -> None:
    """An item at latitude and longitude 0 (a home line written by a tool that knew no
    home) while the start is elsewhere: refused, with the distance and the parameters."""
    from protocol.robot.mission import plan_of
    from protocol.services import MissionRefused

    far = MissionItem(WP, m.dialect.MAV_FRAME_GLOBAL, x=0, y=0)
    with pytest.raises(MissionRefused, match=r"item 0: 5\d{3}\.\d km from the start point"):
        plan_of([far], Origin.from_degrees(47.3977418, 8.5455939))
    assert plan_of([far], Origin())[0].north_m == 0.0
