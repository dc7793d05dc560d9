"""QGroundControl's ``.plan``, checked against the format QGroundControl documents
(dev guide, "Plan File Format") rather than against our own reader: what we write has
every key, type and version the document requires, and a plan as QGroundControl writes
it for a ground rover (a fixture written by hand from that document, SimpleItems only)
is read to the items and zones it means, placed about its home.

QGroundControl itself does not run here; :func:`documented_problems` is a second
reading of the format, written from the document alone, so the two readers cannot
share a mistake."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from groundstation.errors import UsageError
from groundstation.missionfile import read_mission_file, write_mission_file
from protocol.messages import dialect
from protocol.robot.mission import Origin, fence_of, plan_of
from protocol.services import MissionItem
from protocol.services.mission_items import (
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_LOCAL_NED,
    MAV_FRAME_MISSION,
)

DATA = Path(__file__).parent / "data"
WP = dialect.MAV_CMD_NAV_WAYPOINT
SPEED = dialect.MAV_CMD_DO_CHANGE_SPEED
RTL = dialect.MAV_CMD_NAV_RETURN_TO_LAUNCH
CIRCLE = dialect.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
VERTEX = dialect.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
HOME = Origin.from_degrees(47.3977418, 8.5455939, 488.0)


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _latlon(pair: Any) -> bool:
    return (
        isinstance(pair, list)
        and len(pair) == 2
        and all(_number(v) for v in pair)
        and -90 <= pair[0] <= 90
        and -180 <= pair[1] <= 180
    )


def documented_problems(doc: Any) -> list[str]:
    """What in ``doc`` (a parsed .plan) departs from QGroundControl's documented format:
    the top level (fileType "Plan", version 1, groundStation, mission, geoFence and
    rallyPoints objects), the mission object (version 2, firmwareType, vehicleType,
    globalPlanAltitudeMode, cruiseSpeed, hoverSpeed, plannedHomePosition [lat, lon,
    alt], items), each SimpleItem (type, command, frame, seven params of numbers or
    null, autoContinue, doJumpId numbered from 1), the geoFence (version 2; circles of
    version 1 with a [lat, lon] centre and a radius, or version 2 centred on home;
    polygons of [lat, lon] points, at least three) and the rally points (version 2 or 3).
    Empty when none."""
    out: list[str] = []
    if not isinstance(doc, dict):
        return ["not a JSON object"]
    if doc.get("fileType") != "Plan":
        out.append('fileType is not "Plan"')
    if doc.get("version") != 1:
        out.append(f"file version {doc.get('version')!r}, not 1")
    if not isinstance(doc.get("groundStation"), str):
        out.append("no groundStation name")
    mission = doc.get("mission")
    if not isinstance(mission, dict):
        return [*out, "no mission object"]
    if mission.get("version") != 2:
        out.append(f"mission version {mission.get('version')!r}, not 2")
    for key in ("firmwareType", "vehicleType", "globalPlanAltitudeMode"):
        if not isinstance(mission.get(key), int) or isinstance(mission.get(key), bool):
            out.append(f"mission.{key} is not an integer")
    for key in ("cruiseSpeed", "hoverSpeed"):
        if not _number(mission.get(key)):
            out.append(f"mission.{key} is not a number")
    home = mission.get("plannedHomePosition")
    if not (isinstance(home, list) and len(home) == 3 and all(_number(v) for v in home)):
        out.append("plannedHomePosition is not [latitude, longitude, altitude]")
    items = mission.get("items")
    if not isinstance(items, list):
        out.append("mission.items is not a list")
        items = []
    for k, item in enumerate(items):
        where = f"mission.items[{k}]"
        if not isinstance(item, dict) or item.get("type") != "SimpleItem":
            out.append(f"{where} is not a SimpleItem")
            continue
        for key in ("command", "frame", "doJumpId"):
            if not isinstance(item.get(key), int) or isinstance(item.get(key), bool):
                out.append(f"{where}.{key} is not an integer")
        if item.get("doJumpId") != k + 1:
            out.append(f"{where}.doJumpId {item.get('doJumpId')!r}, not {k + 1}")
        if not isinstance(item.get("autoContinue"), bool):
            out.append(f"{where}.autoContinue is not true or false")
        params = item.get("params")
        if not (
            isinstance(params, list)
            and len(params) == 7
            and all(v is None or _number(v) for v in params)
        ):
            out.append(f"{where}.params is not seven numbers or nulls")
    fence = doc.get("geoFence")
    if not isinstance(fence, dict):
        return [*out, "no geoFence object"]
    if fence.get("version") != 2:
        out.append(f"geoFence version {fence.get('version')!r}, not 2")
    for k, circle in enumerate(fence.get("circles", None) or []):
        where = f"geoFence.circles[{k}]"
        body = circle.get("circle") if isinstance(circle, dict) else None
        if not isinstance(body, dict):
            out.append(f"{where} has no circle")
            continue
        if not _latlon(body.get("center")) or not _number(body.get("radius")):
            out.append(f"{where}.circle is not a [lat, lon] centre and a radius")
        if not isinstance(circle.get("inclusion"), bool):
            out.append(f"{where}.inclusion is not true or false")
        home_centred = circle.get("homeCentered", False) is True
        if circle.get("version") != (2 if home_centred else 1):
            version = circle.get("version")
            out.append(f"{where} version {version!r} with homeCentered {home_centred}")
    if not isinstance(fence.get("circles"), list) or not isinstance(fence.get("polygons"), list):
        out.append("geoFence has no circles and polygons lists")
    for k, polygon in enumerate(fence.get("polygons", None) or []):
        where = f"geoFence.polygons[{k}]"
        points = polygon.get("polygon") if isinstance(polygon, dict) else None
        if not (isinstance(points, list) and len(points) >= 3 and all(map(_latlon, points))):
            out.append(f"{where}.polygon is not three or more [lat, lon] points")
        if not isinstance(polygon.get("inclusion"), bool):
            out.append(f"{where}.inclusion is not true or false")
        if polygon.get("version") not in (1, 2):
            out.append(f"{where} version {polygon.get('version')!r}")
    rally = doc.get("rallyPoints")
    if not (isinstance(rally, dict) and isinstance(rally.get("points"), list)):
        out.append("no rallyPoints object with a points list")
    elif rally.get("version") not in (2, 3):
        out.append(f"rallyPoints version {rally.get('version')!r}")
    return out


def square_with_fence() -> tuple[list[MissionItem], list[MissionItem]]:
    mission = [
        MissionItem(SPEED, MAV_FRAME_MISSION, param1=1, param2=0.4, param3=-1),
        MissionItem(WP, MAV_FRAME_LOCAL_NED, x=20000, y=0, param2=0.05),
        MissionItem(WP, MAV_FRAME_GLOBAL_RELATIVE_ALT, x=473977598, y=85456204, param4=math.nan),
        MissionItem(WP, MAV_FRAME_LOCAL_NED, x=0, y=20000),
        MissionItem(RTL, MAV_FRAME_MISSION),
    ]
    fence = [
        MissionItem(CIRCLE, MAV_FRAME_LOCAL_NED, param1=5),
        *(
            MissionItem(VERTEX, MAV_FRAME_LOCAL_NED, x=x, y=y, param1=4)
            for x, y in ((-10000, -10000), (30000, -10000), (30000, 30000), (-10000, 30000))
        ),
    ]
    return mission, fence


def test_what_we_write_is_a_plan_as_documented(tmp_path: Path) -> None:
    mission, fence = square_with_fence()
    path = tmp_path / "square.plan"
    write_mission_file(path, mission, fence, HOME)
    doc = json.loads(path.read_text())
    assert documented_problems(doc) == []
    # Each SimpleItem is its MISSION_ITEM: command, frame, param1..4, then x, y, z,
    # degrees in a global frame, metres in a local one (a NaN param is null).
    items = doc["mission"]["items"]
    assert [(i["command"], i["frame"]) for i in items] == [(j.command, j.frame) for j in mission]
    assert items[0]["params"][:4] == pytest.approx([1, 0.4, -1, 0])
    assert items[1]["params"][4:6] == [2.0, 0.0] and items[1]["params"][1] == pytest.approx(0.05)
    assert items[2]["params"][3] is None
    assert items[2]["params"][4:6] == [47.3977598, 8.5456204]
    assert doc["mission"]["plannedHomePosition"] == [47.3977418, 8.5455939, 488.0]
    assert doc["mission"]["vehicleType"] == dialect.MAV_TYPE_GROUND_ROVER
    # The fence's zones in latitude and longitude about the start, as QGroundControl
    # keeps them: the circle at home, the polygon's corners in their order.
    (circle,) = doc["geoFence"]["circles"]
    assert circle["circle"]["center"] == [47.3977418, 8.5455939]
    assert circle["circle"]["radius"] == 5 and circle["inclusion"] is True
    (polygon,) = doc["geoFence"]["polygons"]
    assert polygon["polygon"] == [
        [47.3977328, 8.5455806],
        [47.3977687, 8.5455806],
        [47.3977687, 8.5456337],
        [47.3977328, 8.5456337],
    ]


def test_the_documents_own_minimal_plan_is_what_the_check_takes() -> None:
    """The check against the document's examples, so that it is the document's."""
    minimal = {
        "fileType": "Plan",
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "groundStation": "QGroundControl",
        "mission": {
            "cruiseSpeed": 15,
            "firmwareType": 12,
            "globalPlanAltitudeMode": 1,
            "hoverSpeed": 5,
            "items": [
                {
                    "AMSLAltAboveTerrain": None,
                    "Altitude": 50,
                    "AltitudeMode": 0,
                    "autoContinue": True,
                    "command": 22,
                    "doJumpId": 1,
                    "frame": 3,
                    "params": [15, 0, 0, None, 47.3985099, 8.5451002, 50],
                    "type": "SimpleItem",
                }
            ],
            "plannedHomePosition": [47.3977419, 8.545594, 487.989],
            "vehicleType": 2,
            "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }
    assert documented_problems(minimal) == []
    broken = json.loads(json.dumps(minimal))
    broken["mission"]["items"][0]["params"] = [15, 0, 0]
    del broken["geoFence"]["version"]
    assert documented_problems(broken) == [
        "mission.items[0].params is not seven numbers or nulls",
        "geoFence version None, not 2",
    ]


def test_a_plan_written_by_qgroundcontrol_for_a_rover_is_read() -> None:
    path = DATA / "qgc_rover_square.plan"
    assert documented_problems(json.loads(path.read_text())) == []
    got = read_mission_file(path)
    assert got.home == pytest.approx((47.3977418, 8.5455939, 488.0))
    assert [i.command for i in got.mission] == [SPEED, WP, WP, WP, RTL]
    # The robot's own planning of it (what an upload of it stores), about its home: a
    # 2 m square at 0.4 m/s, the second corner's acceptance radius its own.
    plan = plan_of(got.mission, HOME)
    where = [(w.north_m, w.east_m) for w in plan]
    np.testing.assert_allclose(where, [(2, 0), (2, 2), (0, 2), (0, 0)], atol=0.01)
    assert [w.speed_m_s for w in plan] == pytest.approx([0.4] * 4)
    assert plan[1].accept_m == pytest.approx(0.1) and plan[0].accept_m is None
    assert plan[-1].home
    # The fence: the circle centred on home is about the start whatever its saved
    # centre; the polygon's corners in order, 1 m outside the square.
    assert got.fence is not None
    zones = fence_of(got.fence, HOME)
    (circle,) = zones.circles
    assert (circle.north_m, circle.east_m, circle.radius_m) == (0.0, 0.0, 5.0)
    (polygon,) = zones.polygons
    np.testing.assert_allclose(polygon.vertices, [(-1, -1), (3, -1), (3, 3), (-1, 3)], atol=0.01)
    assert polygon.contains(1.0, 1.0) and not polygon.contains(3.5, 1.0)


def test_a_home_circle_read_and_written_keeps_its_place(tmp_path: Path) -> None:
    got = read_mission_file(DATA / "qgc_rover_square.plan")
    assert got.fence is not None
    again = tmp_path / "again.plan"
    write_mission_file(again, got.mission, got.fence, HOME)
    doc = json.loads(again.read_text())
    assert documented_problems(doc) == []
    back = read_mission_file(again)
    assert back.mission == got.mission
    assert back.fence is not None
    assert fence_of(back.fence, HOME).circles[0].radius_m == 5.0
    assert back.fence[0].frame == MAV_FRAME_GLOBAL


@pytest.mark.parametrize(
    ("circle", "needle"),
    [
        ({"version": 2}, "version 2 circle without"),
        ({"version": 1, "homeCentered": True}, "home-centred circle of version 1"),
        ({"version": 2, "homeCentered": True, "inclusion": False}, "is an inclusion fence"),
    ],
)
def test_a_circle_whose_version_and_home_disagree_is_refused(
    tmp_path: Path, circle: dict[str, Any], needle: str
) -> None:
    doc = json.loads((DATA / "qgc_rover_square.plan").read_text())
    doc["geoFence"]["circles"][0] = {
        "circle": {"center": [47.3977418, 8.5455939], "radius": 5},
        "inclusion": True,
        **circle,
    }
    path = tmp_path / "bad.plan"
    path.write_text(json.dumps(doc))
    with pytest.raises(UsageError, match=f"geoFence circle 0: .*{needle}"):
        read_mission_file(path)
