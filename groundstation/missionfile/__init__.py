"""Mission files, read and written: QGroundControl's ``.plan``, the ``QGC WPL 110``
waypoint file MAVProxy and QGroundControl read, and ``N,E[,speed]`` CSV.

:func:`read_mission_file` tells the format by the content (JSON, the WPL header, else
CSV); :func:`write_mission_file` by the name (``.plan``, ``.csv``, anything else WPL).
A bad line or item is refused (UsageError, exit status 2) with the file, its line number
(the item or zone in a .plan) and what is wrong.
"""

from __future__ import annotations

from pathlib import Path

from analysis.outputs import atomic_output
from groundstation.missionfile.common import MissionFile, read_text
from groundstation.missionfile.plan import is_plan, read_plan, render_plan
from groundstation.missionfile.points import read_csv, read_points, render_csv
from groundstation.missionfile.wpl import is_wpl, read_wpl, render_wpl
from protocol.robot.mission import Origin
from protocol.services import MissionItem
from protocol.services.mission_items import GLOBAL_SCALE

__all__ = [
    "MissionFile",
    "read_mission_file",
    "read_points",
    "render_mission_file",
    "write_mission_file",
]


def read_mission_file(path: Path) -> MissionFile:
    """The mission (and a .plan's fence) in ``path``, whatever its format."""
    text = read_text(path)
    if is_plan(text):
        return read_plan(path, text)
    if is_wpl(text):
        return read_wpl(path, text)
    return read_csv(path, text)


def render_mission_file(
    path: Path,
    mission: list[MissionItem],
    fence: list[MissionItem],
    origin: Origin,
    *,
    cruise_speed_m_s: float = 0.3,
) -> str:
    """The text of the file ``path`` names, for ``mission`` (and ``fence``, in a .plan)."""
    suffix = path.suffix.lower()
    if suffix == ".plan":
        return render_plan(mission, fence, origin, cruise_speed_m_s=cruise_speed_m_s)
    if suffix == ".csv":
        return render_csv(mission, origin)
    home = (origin.lat_e7 / GLOBAL_SCALE, origin.lon_e7 / GLOBAL_SCALE, origin.alt_m)
    return render_wpl(mission, home)


def write_mission_file(
    path: Path,
    mission: list[MissionItem],
    fence: list[MissionItem],
    origin: Origin,
    *,
    cruise_speed_m_s: float = 0.3,
) -> None:
    """Write the file, whole or not at all (an OSError naming ``path`` if it cannot be)."""
    text = render_mission_file(path, mission, fence, origin, cruise_speed_m_s=cruise_speed_m_s)
    with atomic_output(path) as tmp:
        tmp.write_text(text)
