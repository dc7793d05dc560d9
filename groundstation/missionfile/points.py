"""The simplest mission file: one point a line, ``N,E[,speed]``.

North and east are metres from the robot's start (as LOCAL_POSITION_NED has them), the
optional speed m/s for the leg to that point (until another is given). ``#`` starts a
comment; a first line that is not numbers is a header (``north,east,speed``). Each point
is a NAV_WAYPOINT in MAV_FRAME_LOCAL_NED, preceded by a DO_CHANGE_SPEED where the speed
changes. Written from a mission, a point in latitude and longitude is placed about the
robot's start point, and a return to launch is the point 0,0.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Final

from groundstation.missionfile.common import (
    MissionFile,
    metres,
    number,
    param_text,
    problem,
    read_text,
)
from protocol.messages import dialect
from protocol.robot.mission import Origin
from protocol.services import MissionItem
from protocol.services.mission_items import (
    LOCAL_SCALE,
    MAV_FRAME_LOCAL_NED,
    MAV_FRAME_MISSION,
)

WAYPOINT: Final = dialect.MAV_CMD_NAV_WAYPOINT
CHANGE_SPEED: Final = dialect.MAV_CMD_DO_CHANGE_SPEED
RETURN: Final = dialect.MAV_CMD_NAV_RETURN_TO_LAUNCH
#: DO_CHANGE_SPEED param1: ground speed.
GROUND_SPEED: Final = 1
HEADER: Final = "north,east,speed"


def read_points(
    path: Path, text: str | None = None, *, speeds: bool = True
) -> list[tuple[int, float, float, float | None]]:
    """The points of the file: (line, north m, east m, speed m/s or None), in file order.

    UsageError naming the line of the first bad one: not 2 (or 3) numbers, a number
    that is not finite, a speed that is not more than 0 (or a speed at all, without
    ``speeds``).
    """
    text = read_text(path) if text is None else text
    out: list[tuple[int, float, float, float | None]] = []
    seen_content = False
    for line, raw in enumerate(text.lstrip("\ufeff").splitlines(), start=1):
        body = raw.split("#", 1)[0].strip()
        if not body:
            continue
        fields = [f.strip() for f in body.split(",")]
        first = not seen_content
        seen_content = True
        if first and fields and not _numeric(fields[0]):
            continue  # a header
        want = "N,E,speed" if speeds else "N,E"
        if len(fields) not in ((2, 3) if speeds else (2,)):
            raise problem(path, line, raw, f"expected {want} (metres north, east of the start)")
        try:
            values = [number(f) for f in fields]
        except ValueError as exc:
            raise problem(path, line, raw, f"{str(exc)!r} is not a number") from None
        if not all(math.isfinite(v) for v in values):
            raise problem(path, line, raw, "every value must be a finite number")
        speed = values[2] if len(values) == 3 else None
        if speed is not None and speed <= 0:
            raise problem(path, line, raw, f"speed {fields[2]} m/s: want more than 0")
        if max(abs(values[0]), abs(values[1])) * LOCAL_SCALE >= 2**31:
            raise problem(path, line, raw, "a point more than 214 km from the start")
        out.append((line, values[0], values[1], speed))
    return out


def _numeric(text: str) -> bool:
    try:
        number(text)
    except ValueError:
        return False
    return True


def local_waypoint(north_m: float, east_m: float) -> MissionItem:
    return MissionItem(
        WAYPOINT, MAV_FRAME_LOCAL_NED, x=round(north_m * LOCAL_SCALE), y=round(east_m * LOCAL_SCALE)
    )


def speed_item(speed_m_s: float) -> MissionItem:
    return MissionItem(
        CHANGE_SPEED, MAV_FRAME_MISSION, param1=GROUND_SPEED, param2=speed_m_s, param3=-1
    )


def read_csv(path: Path, text: str | None = None) -> MissionFile:
    """The mission of an ``N,E[,speed]`` file."""
    out = MissionFile([])
    speed: float | None = None
    for line, north, east, leg_speed in read_points(path, text):
        if leg_speed is not None and leg_speed != speed:
            out.mission.append(speed_item(leg_speed))
            out.lines.append(line)
            speed = leg_speed
        out.mission.append(local_waypoint(north, east))
        out.lines.append(line)
    return out


def render_csv(items: list[MissionItem], origin: Origin) -> str:
    """The ``N,E[,speed]`` text of a mission (commands other than waypoints, speed
    changes and returns to launch are left out: the format has no place for them)."""
    lines = [HEADER]
    speed: float | None = None
    for item in items:
        if item.command == CHANGE_SPEED:
            if item.param2 > 0:
                speed = item.param2
            elif item.param2 == -2:
                speed = None
            continue
        if item.command == RETURN:
            north, east = 0.0, 0.0
        elif item.command == WAYPOINT:
            local, world = item.position_m(), item.position_deg()
            if local is not None:
                north, east = local
            elif world is not None:
                north, east = origin.to_local(item.x, item.y)
            else:
                continue
        else:
            continue
        row = f"{metres(north)},{metres(east)}"
        lines.append(row + (f",{param_text(speed)}" if speed is not None else ""))
    return "\n".join(lines) + "\n"
