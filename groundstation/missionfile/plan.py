"""QGroundControl's ``.plan``: JSON with the mission, the geoFence and rally points.

Read: ``mission.items`` of type SimpleItem (command, frame, params with null for an
unused one, autoContinue; x and y are params 5 and 6, degrees in a global frame, metres
in a local one), ``mission.plannedHomePosition`` as the file's home, ``geoFence``'s
circles and polygons (latitude and longitude) as fence items, a circle centred on home
(version 2, ``homeCentered``) as a circle about the start. A ComplexItem (a survey, a
corridor scan) is refused: QGroundControl makes waypoints of it only when it uploads.
Written: the same layout, as QGroundControl 4 writes it for a ground rover, the fence's
zones placed in latitude and longitude about the robot's start point.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Final

from groundstation.errors import UsageError
from groundstation.missionfile.common import MissionFile, read_text, xy_int, xy_value
from protocol.messages import dialect
from protocol.robot.mission import FENCE_CIRCLE, FENCE_VERTEX, Origin
from protocol.services import MissionItem
from protocol.services.mission_items import (
    GLOBAL_SCALE,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_LOCAL_NED,
)

FENCE_CIRCLE_EXCLUSION: Final = dialect.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
FENCE_VERTEX_EXCLUSION: Final = dialect.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION


def is_plan(text: str) -> bool:
    return text.lstrip("\ufeff \t\r\n").startswith("{")


def _bad(path: Path, where: str, why: str) -> UsageError:
    return UsageError(f"{path}: {where}: {why}")


def _num(value: Any) -> float:
    if value is None:
        return math.nan
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{value!r} is not a number")
    return float(value)


def _latlon(path: Path, where: str, pair: Any) -> tuple[int, int]:
    if not (isinstance(pair, list) and len(pair) >= 2):
        raise _bad(path, where, f"{pair!r} is not [latitude, longitude]")
    try:
        lat, lon = _num(pair[0]), _num(pair[1])
        return xy_int(lat, MAV_FRAME_GLOBAL), xy_int(lon, MAV_FRAME_GLOBAL)
    except ValueError as exc:
        raise _bad(path, where, str(exc)) from None


def _home_centred(raw: Any) -> bool:
    """Whether a geoFence circle is centred on home: QGroundControl writes such a circle
    (MAV_CMD_NAV_FENCE_HOME_CIRCLE_INCLUSION) as version 2 with ``"homeCentered": true``,
    always an inclusion; a version and key that disagree are refused (ValueError)."""
    version = raw.get("version", 1)
    home = raw.get("homeCentered", False)
    if home is not True and home is not False:
        raise ValueError(f"homeCentered {home!r} is not true or false")
    if version == 2 and not home:
        raise ValueError("a version 2 circle without \"homeCentered\": true")
    if home and version != 2:
        raise ValueError(f"a home-centred circle of version {version!r}, not 2")
    if home and raw.get("inclusion", True) is not True:
        raise ValueError("a home-centred circle is an inclusion fence")
    return home


def read_plan(path: Path, text: str | None = None) -> MissionFile:
    """The mission and fence of a .plan; UsageError naming what is wrong and where (the
    line of a JSON syntax error, the mission item or fence zone otherwise)."""
    text = read_text(path) if text is None else text
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise UsageError(f"{path}:{exc.lineno}: not JSON: {exc.msg} (column {exc.colno})") from None
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan":
        raise UsageError(f"{path}: not a QGroundControl plan (no \"fileType\": \"Plan\")")
    mission = doc.get("mission", {})
    if not isinstance(mission, dict) or not isinstance(mission.get("items", []), list):
        raise UsageError(f"{path}: \"mission\" has no list of \"items\"")
    out = MissionFile([], fence=[])
    home = mission.get("plannedHomePosition")
    if isinstance(home, list) and len(home) >= 2:
        try:
            out.home = (_num(home[0]), _num(home[1]), _num(home[2]) if len(home) > 2 else 0.0)
        except ValueError:
            out.home = None
    for index, raw in enumerate(mission.get("items", [])):
        where = f"mission item {index}"
        if not isinstance(raw, dict):
            raise _bad(path, where, "not an object")
        if raw.get("type") != "SimpleItem":
            raise _bad(
                path,
                where,
                f"a {raw.get('type')!r} (survey, corridor scan, ...) is not taken: only"
                " SimpleItems (waypoints, speed changes, return to launch)",
            )
        params = raw.get("params")
        if not (isinstance(params, list) and len(params) == 7):
            raise _bad(path, where, "\"params\" is not a list of 7")
        try:
            command = int(raw["command"])
            frame = int(raw.get("frame", MAV_FRAME_GLOBAL_RELATIVE_ALT))
            p = [_num(v) for v in params]
            item = MissionItem(
                command=command,
                frame=frame,
                x=xy_int(p[4], frame),
                y=xy_int(p[5], frame),
                z=0.0 if math.isnan(p[6]) else p[6],
                param1=p[0],
                param2=p[1],
                param3=p[2],
                param4=p[3],
                autocontinue=int(bool(raw.get("autoContinue", True))),
            )
        except (KeyError, TypeError, ValueError, OverflowError) as exc:
            raise _bad(path, where, f"{exc}") from None
        out.mission.append(item)
        out.lines.append(None)
    fence = doc.get("geoFence", {}) or {}
    if not isinstance(fence, dict):
        raise UsageError(f"{path}: \"geoFence\" is not an object")
    assert out.fence is not None
    for index, raw in enumerate(fence.get("circles", []) or []):
        where = f"geoFence circle {index}"
        try:
            circle = raw["circle"]
            home = _home_centred(raw)
            radius = _num(circle["radius"])
            if home:
                # Centred on the vehicle's home, which for this robot is its start: its
                # saved centre is ignored, as QGroundControl ignores it.
                out.fence.append(
                    MissionItem(FENCE_CIRCLE, MAV_FRAME_LOCAL_NED, x=0, y=0, param1=radius)
                )
                continue
            x, y = _latlon(path, where, circle["center"])
        except (KeyError, TypeError, ValueError) as exc:
            raise _bad(path, where, f"{exc}") from None
        command = FENCE_CIRCLE if raw.get("inclusion", True) else FENCE_CIRCLE_EXCLUSION
        out.fence.append(MissionItem(command, MAV_FRAME_GLOBAL, x=x, y=y, param1=radius))
    for index, raw in enumerate(fence.get("polygons", []) or []):
        where = f"geoFence polygon {index}"
        try:
            vertices = [_latlon(path, where, v) for v in raw["polygon"]]
        except (KeyError, TypeError) as exc:
            raise _bad(path, where, f"{exc}") from None
        command = FENCE_VERTEX if raw.get("inclusion", True) else FENCE_VERTEX_EXCLUSION
        out.fence += [
            MissionItem(command, MAV_FRAME_GLOBAL, x=x, y=y, param1=len(vertices))
            for x, y in vertices
        ]
    return out


def _json_num(value: float) -> float | None:
    return None if math.isnan(value) else value


def render_plan(
    mission: list[MissionItem],
    fence: list[MissionItem],
    origin: Origin,
    *,
    cruise_speed_m_s: float = 0.3,
) -> str:
    """The text of a .plan holding ``mission`` and ``fence`` (zones placed about ``origin``)."""
    items = []
    for seq, item in enumerate(mission):
        items.append(
            {
                "autoContinue": bool(item.autocontinue),
                "command": item.command,
                "doJumpId": seq + 1,
                "frame": item.frame,
                "params": [
                    *(_json_num(p) for p in item.params),
                    xy_value(item.x, item.frame),
                    xy_value(item.y, item.frame),
                    _json_num(item.z),
                ],
                "type": "SimpleItem",
            }
        )
    circles, polygons = [], []
    k = 0
    while k < len(fence):
        item = fence[k]
        lat, lon = _global(item, origin)
        if item.command in (FENCE_CIRCLE, FENCE_CIRCLE_EXCLUSION):
            circles.append(
                {
                    "circle": {"center": [lat, lon], "radius": item.param1},
                    "inclusion": item.command == FENCE_CIRCLE,
                    "version": 1,
                }
            )
            k += 1
        elif item.command in (FENCE_VERTEX, FENCE_VERTEX_EXCLUSION):
            n = max(1, int(item.param1)) if math.isfinite(item.param1) else 1
            zone = fence[k : k + n]
            polygons.append(
                {
                    "inclusion": item.command == FENCE_VERTEX,
                    "polygon": [list(_global(v, origin)) for v in zone],
                    "version": 1,
                }
            )
            k += len(zone)
        else:
            k += 1
    doc = {
        "fileType": "Plan",
        "geoFence": {"circles": circles, "polygons": polygons, "version": 2},
        "groundStation": "balancebot",
        "mission": {
            "cruiseSpeed": cruise_speed_m_s,
            "firmwareType": dialect.MAV_AUTOPILOT_GENERIC,
            "globalPlanAltitudeMode": 1,
            "hoverSpeed": cruise_speed_m_s,
            "items": items,
            "plannedHomePosition": [
                round(origin.lat_e7 / GLOBAL_SCALE, 7),
                round(origin.lon_e7 / GLOBAL_SCALE, 7),
                origin.alt_m,
            ],
            "vehicleType": dialect.MAV_TYPE_GROUND_ROVER,
            "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }
    return json.dumps(doc, indent=4) + "\n"


def _global(item: MissionItem, origin: Origin) -> tuple[float, float]:
    """A zone's point in degrees (one in a local frame placed about ``origin``)."""
    local = item.position_m()
    if local is not None:
        lat, lon = origin.to_global(*local)
    else:
        lat, lon = item.x, item.y
    return round(lat / GLOBAL_SCALE, 7), round(lon / GLOBAL_SCALE, 7)
