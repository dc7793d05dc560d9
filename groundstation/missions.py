"""Missions and fences between files and the robot: what ``groundstation mission`` and
``groundstation fence`` do, as functions of a :class:`~groundstation.session.Session`.

Items travel as the robot numbers them (PX4's: the first is 0, no home item). A
refusal that names an item ("item 3: ...") is told with the file line it came from, so
that a person finds it in the file. A .plan's geoFence goes up before its mission (the
mission's points are checked against the fence the robot holds): if the fence is taken
and the mission refused, the robot keeps the new fence and its previous mission.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Final

from groundstation.errors import Refused, UsageError
from groundstation.missionfile import (
    MissionFile,
    read_mission_file,
    read_points,
    write_mission_file,
)
from groundstation.plan_ids import PlanIds
from groundstation.session import Session
from protocol import messages as m
from protocol.robot.mission import (
    FENCE_CIRCLE,
    FENCE_VERTEX,
    Fence,
    Waypoint,
    fence_of,
    plan_of,
)
from protocol.services import MissionItem, MissionRefused
from protocol.services.mission_items import (
    LOCAL_SCALE,
    MAV_FRAME_LOCAL_NED,
    MAV_MISSION_TYPE_FENCE,
    MAV_MISSION_TYPE_MISSION,
)

_ITEM: Final = re.compile(r"\bitem (\d+):")
#: MISSION_CURRENT.mission_state, as a person reads it.
STATES: Final = {
    m.dialect.MISSION_STATE_UNKNOWN: "unknown",
    m.dialect.MISSION_STATE_NO_MISSION: "no mission",
    m.dialect.MISSION_STATE_NOT_STARTED: "not started",
    m.dialect.MISSION_STATE_ACTIVE: "active",
    m.dialect.MISSION_STATE_PAUSED: "paused",
    m.dialect.MISSION_STATE_COMPLETE: "complete",
}


@dataclass(frozen=True)
class Uploaded:
    """What an upload sent: the mission's item count, the fence's (None: left alone)."""

    mission: int
    fence: int | None


def _with_line(exc: Refused, path: Path, lines: list[int | None]) -> Refused:
    text = str(exc)
    found = _ITEM.search(text)
    if found is None:
        return exc
    seq = int(found.group(1))
    line = lines[seq] if 0 <= seq < len(lines) else None
    if line is None:
        return exc
    return Refused(f"{text} ({path} line {line})")


def upload(session: Session, path: Path, content: MissionFile | None = None) -> Uploaded:
    """Upload the mission in ``path`` (and a .plan's fence, first)."""
    content = content or read_mission_file(path)
    fence_count: int | None = None
    if content.fence is not None:
        if content.fence:
            session.mission_upload(content.fence, MAV_MISSION_TYPE_FENCE)
        else:
            session.mission_clear(MAV_MISSION_TYPE_FENCE)
        fence_count = len(content.fence)
    try:
        session.mission_upload(content.mission, MAV_MISSION_TYPE_MISSION)
    except Refused as exc:
        raise _with_line(exc, path, content.lines) from None
    return Uploaded(len(content.mission), fence_count)


@dataclass(frozen=True)
class Downloaded:
    mission: int
    fence: int


def download(session: Session, path: Path) -> Downloaded:
    """Write the robot's mission (and, in a .plan, its fence) to ``path``; the caller
    has checked that ``path`` can be written."""
    mission, _current = session.mission_download(MAV_MISSION_TYPE_MISSION)
    fence: list[MissionItem] = []
    if path.suffix.lower() == ".plan":
        fence, _ = session.mission_download(MAV_MISSION_TYPE_FENCE)
    origin = session.home()
    speed = session.param_get("DRV_SPEED")
    write_mission_file(path, mission, fence, origin, cruise_speed_m_s=speed)
    return Downloaded(len(mission), len(fence))


@dataclass(frozen=True)
class MissionStatus:
    """The robot's mission as MISSION_CURRENT and the lists say; ``ids`` its plan
    identities (0: no list, or a robot without them)."""

    items: int
    current: int
    state: str
    fence: str
    ids: PlanIds

    def lines(self) -> list[str]:
        if self.items == 0:
            mission = "mission: none"
        else:
            mission = f"mission: {self.items} items, current {self.current}, {self.state}"
        return [mission, f"fence: {self.fence}", f"plan ids: {self.ids.describe()}"]


def status(session: Session) -> MissionStatus:
    current = session.mission_current()
    ids = PlanIds.of_current(current)
    fence_items, _ = session.mission_download(MAV_MISSION_TYPE_FENCE)
    origin = session.home() if fence_items else None
    if origin is None:
        described = "none"
    else:
        try:
            described = fence_of(fence_items, origin).describe()
        except MissionRefused:  # the robot took it; another origin may not place it
            described = f"{len(fence_items)} items"
    state = STATES.get(int(current.mission_state), f"state {current.mission_state}")
    return MissionStatus(int(current.total), int(current.seq), state, described, ids)


def fence_items(radius_m: float | None, polygon: Path | None) -> list[MissionItem]:
    """The fence ``fence set`` sends: a circle of ``radius_m`` about the start, a
    polygon of the points in ``polygon`` (``N,E`` lines, metres from the start), or both."""
    items: list[MissionItem] = []
    if radius_m is not None:
        items.append(MissionItem(FENCE_CIRCLE, MAV_FRAME_LOCAL_NED, param1=radius_m))
    if polygon is not None:
        points = read_points(polygon, speeds=False)
        if len(points) < 3:
            raise UsageError(f"{polygon}: a polygon needs 3 points or more, found {len(points)}")
        items += [
            MissionItem(
                FENCE_VERTEX,
                MAV_FRAME_LOCAL_NED,
                x=round(north * LOCAL_SCALE),
                y=round(east * LOCAL_SCALE),
                param1=len(points),
            )
            for _line, north, east, _speed in points
        ]
    if not items:
        raise UsageError("fence set: give --radius R, --polygon FILE, or both")
    return items


@dataclass(frozen=True)
class RobotPlan:
    """The robot's mission and fence placed in the plane, as the robot places them (its
    contract's :func:`~protocol.robot.mission.plan_of` and ``fence_of``, about the start
    point it reports); ``ids`` the mission's item count and the robot's ids of the two
    lists downloaded (their MISSION_COUNTs')."""

    waypoints: tuple[Waypoint, ...]
    fence: Fence
    ids: PlanIds


def robot_plan(session: Session) -> RobotPlan:
    """Download the robot's mission and fence and place them (what the dashboard draws).
    NoAnswer if the robot does not answer; a list it holds but this origin cannot place
    is shown empty."""
    mission, _current, mission_id = session.mission_list(MAV_MISSION_TYPE_MISSION)
    fence_list, _, fence_id = session.mission_list(MAV_MISSION_TYPE_FENCE)
    origin = session.home()
    try:
        waypoints = tuple(plan_of(mission, origin))
    except MissionRefused:
        waypoints = ()
    try:
        fence = fence_of(fence_list, origin)
    except MissionRefused:
        fence = Fence()
    return RobotPlan(waypoints, fence, PlanIds(len(mission), mission_id, fence_id))
