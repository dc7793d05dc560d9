"""The dashboard's view from above against `sim serve` over UDP, run headless by
Textual's test pilot while the robot runs a mission inside a fence: what it draws is
checked against the robot's own lists and pose, read by a second ground station (the
test's observer) and placed by the robot's contract."""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from groundstation.cli.live import open_dashboard
from groundstation.dashboard.app import Dashboard
from groundstation.dashboard.topview import FENCE, ROBOT, TopView
from groundstation.session import Session
from protocol import messages as m
from protocol.robot.mission import fence_of, plan_of
from protocol.services import MissionItem
from protocol.services.mission_items import (
    MAV_FRAME_LOCAL_NED,
    MAV_FRAME_MISSION,
    MAV_MISSION_TYPE_FENCE,
    MAV_MISSION_TYPE_MISSION,
)

Fixture = Callable[..., Any]
FULL = (120, 36)
WP = m.dialect.MAV_CMD_NAV_WAYPOINT
SPEED = m.dialect.MAV_CMD_DO_CHANGE_SPEED
CIRCLE = m.dialect.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION


def local(north: float, east: float) -> MissionItem:
    return MissionItem(WP, MAV_FRAME_LOCAL_NED, x=round(north * 1e4), y=round(east * 1e4))


MISSION = [
    MissionItem(SPEED, MAV_FRAME_MISSION, param1=1, param2=0.5),
    local(0.8, 0.0),
    local(0.8, 0.8),
    local(0.0, 0.8),
    local(0.0, 0.0),
]
FENCE_ITEMS = [MissionItem(CIRCLE, MAV_FRAME_LOCAL_NED, param1=2.0)]


def screen_text(dash: Dashboard) -> str:
    return "\n".join(strip.text for strip in dash.screen._compositor.render_strips())


@contextlib.contextmanager
def monitor(url: str) -> Iterator[tuple[Session, Dashboard]]:
    """`monitor`'s dashboard on a session of its own, the robot heard (no driving, no
    signal handlers: the test's pilot runs it)."""
    with Session(url, command="test monitor") as session:
        sub = session.subscribe()
        session.wait_robot()
        yield session, open_dashboard(session, sub, drive=False, handle_signals=False)


async def until(done: Callable[[], bool], what: str, timeout: float = 90.0) -> None:
    """Wait until ``done()``; bounded: fails after ``timeout`` s, saying ``what``."""
    end = time.monotonic() + timeout
    while not done():
        assert time.monotonic() < end, f"never {what}"
        await asyncio.sleep(0.05)


def test_the_mission_the_fence_and_the_robot_from_above(
    robot: Fixture, observe: Fixture, tmp_path: Path
) -> None:
    r = robot()
    obs = observe(r.url)
    obs.session.command(m.Cmd.BALANCE)
    assert obs.wait_state(lambda s: s.mode == m.BalanceMode.BALANCE, 30.0) is not None
    obs.session.mission_upload(FENCE_ITEMS, MAV_MISSION_TYPE_FENCE)
    obs.session.mission_upload(MISSION, MAV_MISSION_TYPE_MISSION)
    home = obs.session.home()
    planned = plan_of(MISSION, home)
    with monitor(r.url) as (_session, dash):

        async def run() -> None:
            async with dash.run_test(size=FULL) as pilot:
                # The plan comes from the robot (downloaded on a thread of its own).
                await until(lambda: dash.plane.plan.items == len(MISSION), "a plan")
                assert list(dash.plane.plan.waypoints) == planned
                assert dash.plane.plan.fence == fence_of(FENCE_ITEMS, home)
                assert obs.session.command(m.Cmd.MISSION_START, 0).accepted
                # Half way round: item 3 current (the robot's MISSION_CURRENT).
                await until(lambda: (dash.plane.view().current or 0) >= 3, "at item 3")
                await asyncio.sleep(0.5)
                view = dash.plane.view()
                top = dash.query_one("#plane", TopView)
                await until(lambda: top.view is not None and top.view.pose == view.pose, "drawn")
                drawing = top.drawing
                assert drawing is not None
                f = drawing.frame
                # The robot where its own BALANCE_STATE (the one the panel shows) puts it.
                state = dash.model.state
                assert state is not None and view.pose is not None
                assert (view.pose.north_m, view.pose.east_m) == (state.north, state.east)
                row, col = f.dots(np.array([state.north]), np.array([state.east]))
                assert drawing.owner[int(np.rint(row[0])) // 4, int(np.rint(col[0])) // 2] == ROBOT
                # Its trail: the first leg and more, a point a centimetre.
                assert view.trail_north_m.max() > 0.7 and len(view.trail_north_m) > 80
                # The points numbered as the robot numbers its items, the current marked.
                for w in planned:
                    r0, c0 = f.dots(np.array([w.north_m]), np.array([w.east_m]))
                    cell = (int(np.rint(r0[0])) // 4, int(np.rint(c0[0])) // 2 + 1)
                    if cell in drawing.labels:  # (unless the robot stands on it)
                        assert drawing.labels[cell] == (str(w.seq), w.seq == view.current)
                # The fence: a circle of 2 m about the start, whole in the view.
                assert (drawing.owner == FENCE).sum() > 20
                assert f.north_top_m >= 2.0 and f.east_left_m <= -2.0
                text = screen_text(dash)
                assert "from above" in text and f"item {view.current} of 5" in text
                dash.save_screenshot("plane.svg", str(tmp_path))
                await pilot.press("q")

        asyncio.run(run())
    svg = (tmp_path / "plane.svg").read_text()
    assert "from&#160;above" in svg or "from above" in svg


def test_a_fence_or_a_mission_changed_with_the_same_count_is_drawn_again(
    robot: Fixture, observe: Fixture
) -> None:
    """The plan ids in MISSION_CURRENT tell the dashboard that a list changed though its
    count did not: a wider fence of one circle, a mission of five items with another last
    point. What it draws is the robot's lists as a second ground station reads them,
    placed by the robot's contract."""
    r = robot()
    obs = observe(r.url)
    obs.session.mission_upload(FENCE_ITEMS, MAV_MISSION_TYPE_FENCE)
    obs.session.mission_upload(MISSION, MAV_MISSION_TYPE_MISSION)
    home = obs.session.home()
    wider = [MissionItem(CIRCLE, MAV_FRAME_LOCAL_NED, param1=3.0)]
    moved = [*MISSION[:-1], local(0.4, 0.4)]
    with monitor(r.url) as (_session, dash):

        async def run() -> None:
            async with dash.run_test(size=FULL) as pilot:
                await until(lambda: dash.plane.plan.fence == fence_of(FENCE_ITEMS, home), "a fence")
                first = dash.plane.plan
                await asyncio.to_thread(obs.session.mission_upload, wider, MAV_MISSION_TYPE_FENCE)
                await until(lambda: dash.plane.plan.fence == fence_of(wider, home), "the new fence")
                assert dash.plane.plan.fence_id == obs.session.mission_list(1).opaque_id
                assert dash.plane.plan.fence_id != first.fence_id
                top = dash.query_one("#plane", TopView)

                def drawn() -> bool:
                    d = top.drawing
                    return d is not None and d.frame.north_top_m >= 3.0

                await until(drawn, "the new fence drawn")
                await asyncio.to_thread(obs.session.mission_upload, moved, MAV_MISSION_TYPE_MISSION)
                await until(
                    lambda: list(dash.plane.plan.waypoints) == plan_of(moved, home), "the new path"
                )
                assert dash.plane.plan.items == len(MISSION) == len(moved)
                assert dash.plane.plan.mission_id != first.mission_id
                await pilot.press("q")

        asyncio.run(run())


def test_from_a_robot_without_plan_ids_the_count_still_tells_a_change() -> None:
    """A robot that sends no plan ids (0 in MISSION_CURRENT and MISSION_COUNT, as one
    older than them does): the dashboard follows its item count, as before, and draws
    the mission uploaded meanwhile. The real-time robot on loopback UDP, its ids off."""
    from protocol.client import Connection
    from sim_robot.realtime import running_robot

    longer = [*MISSION, local(0.4, 0.0)]
    with running_robot() as (server, url), Connection(url) as other:
        server.missions.server.plan_id = lambda mission_type: 0  # type: ignore[method-assign]
        other.mission_upload(MISSION)
        with monitor(url) as (session, dash):
            home = session.home()

            async def run() -> None:
                async with dash.run_test(size=FULL) as pilot:
                    await until(lambda: dash.plane.plan.items == len(MISSION), "a plan")
                    assert (dash.plane.plan.mission_id, dash.plane.plan.fence_id) == (0, 0)
                    await asyncio.to_thread(other.mission_upload, longer)
                    await until(
                        lambda: list(dash.plane.plan.waypoints) == plan_of(longer, home),
                        "the longer path",
                    )
                    await pilot.press("q")

            asyncio.run(run())
