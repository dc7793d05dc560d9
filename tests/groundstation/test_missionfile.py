"""Mission files: each format written and read back to the same items (a round trip),
QGroundControl's and MAVProxy's own layouts read (golden texts as those tools write
them), and every bad line refused with its number."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from groundstation.errors import UsageError
from groundstation.missionfile import (
    read_mission_file,
    read_points,
    render_mission_file,
    write_mission_file,
)
from protocol.messages import dialect
from protocol.robot.mission import Origin, fence_of
from protocol.services import MissionItem
from protocol.services.mission_items import (
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_LOCAL_NED,
    MAV_FRAME_MISSION,
)

WP = dialect.MAV_CMD_NAV_WAYPOINT
SPEED = dialect.MAV_CMD_DO_CHANGE_SPEED
RTL = dialect.MAV_CMD_NAV_RETURN_TO_LAUNCH
ORIGIN = Origin.from_degrees(47.3977418, 8.5455939, 488.0)


def mixed() -> list[MissionItem]:
    return [
        MissionItem(SPEED, MAV_FRAME_MISSION, param1=1, param2=0.45, param3=-1),
        MissionItem(WP, MAV_FRAME_LOCAL_NED, x=15000, y=-2500, param2=0.05),
        MissionItem(WP, MAV_FRAME_GLOBAL_RELATIVE_ALT, x=473978321, y=85456123, param4=math.nan),
        MissionItem(WP, MAV_FRAME_LOCAL_NED, x=-1, y=1, z=0.5, param1=2.5),
        MissionItem(RTL, MAV_FRAME_MISSION),
    ]


@pytest.mark.parametrize("name", ["m.waypoints", "m.txt", "m.plan"])
def test_items_round_trip_through_wpl_and_plan(tmp_path: Path, name: str) -> None:
    path = tmp_path / name
    write_mission_file(path, mixed(), [], ORIGIN)
    back = read_mission_file(path)
    assert back.mission == mixed()
    assert back.home == pytest.approx((47.3977418, 8.5455939, 488.0))
    # And written again from what was read: the same text.
    assert render_mission_file(path, back.mission, [], ORIGIN) == path.read_text()


def test_wpl_numbers_home_as_item_0_and_the_robot_s_items_from_1(tmp_path: Path) -> None:
    path = tmp_path / "m.waypoints"
    write_mission_file(path, mixed()[:2], [], ORIGIN)
    lines = path.read_text().splitlines()
    assert lines[0] == "QGC WPL 110"
    assert lines[1].split("\t") == [
        "0", "1", "0", "16", "0", "0", "0", "0", "47.3977418", "8.5455939", "488", "1",
    ]  # fmt: skip
    assert lines[2].split("\t")[:4] == ["1", "0", "2", "178"]
    assert lines[3].split("\t")[8:10] == ["1.5000", "-0.2500"]
    assert read_mission_file(path).lines == [3, 4]


def test_a_wpl_as_mavproxy_writes_it(tmp_path: Path) -> None:
    path = tmp_path / "mav.txt"
    path.write_text(
        "QGC WPL 110\n"
        "0\t1\t0\t16\t0.000000\t0.000000\t0.000000\t0.000000\t-35.363262\t149.165237\t584.090000\t1\n"
        "1\t0\t3\t16\t0.000000\t0.000000\t0.000000\t0.000000\t-35.363140\t149.165238\t0.000000\t1\n"
        "2\t0\t3\t178\t1.000000\t0.800000\t-1.000000\t0.000000\t0.000000\t0.000000\t0.000000\t1\n"
        "3\t0\t3\t20\t0.000000\t0.000000\t0.000000\t0.000000\t0.000000\t0.000000\t0.000000\t1\n"
    )
    got = read_mission_file(path)
    assert got.home == pytest.approx((-35.363262, 149.165237, 584.09))
    assert [i.command for i in got.mission] == [WP, SPEED, RTL]
    assert (got.mission[0].x, got.mission[0].y) == (-353631400, 1491652380)
    assert got.mission[1].param2 == pytest.approx(0.8)


def test_a_plan_as_qgroundcontrol_writes_it(tmp_path: Path) -> None:
    plan = {
        "fileType": "Plan",
        "geoFence": {
            "circles": [
                {
                    "circle": {"center": [47.3977418, 8.5455939], "radius": 3},
                    "inclusion": True,
                    "version": 1,
                }
            ],
            "polygons": [
                {
                    "inclusion": True,
                    "polygon": [[47.39773, 8.54555], [47.39777, 8.54555], [47.39777, 8.54563]],
                    "version": 1,
                }
            ],
            "version": 2,
        },
        "groundStation": "QGroundControl",
        "mission": {
            "cruiseSpeed": 1,
            "firmwareType": 12,
            "globalPlanAltitudeMode": 1,
            "hoverSpeed": 5,
            "items": [
                {
                    "AMSLAltAboveTerrain": None,
                    "Altitude": 0,
                    "AltitudeMode": 1,
                    "autoContinue": True,
                    "command": 16,
                    "doJumpId": 1,
                    "frame": 3,
                    "params": [0, 0, 0, None, 47.3977501, 8.5456012, 0],
                    "type": "SimpleItem",
                },
                {
                    "autoContinue": True,
                    "command": 178,
                    "doJumpId": 2,
                    "frame": 2,
                    "params": [1, 0.6, -1, 0, 0, 0, 0],
                    "type": "SimpleItem",
                },
            ],
            "plannedHomePosition": [47.3977418, 8.5455939, 488],
            "vehicleType": 10,
            "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }
    path = tmp_path / "qgc.plan"
    path.write_text(json.dumps(plan, indent=4))
    got = read_mission_file(path)
    assert got.mission[0] == MissionItem(
        WP, MAV_FRAME_GLOBAL_RELATIVE_ALT, x=473977501, y=85456012, param4=math.nan
    )
    assert got.mission[1] == MissionItem(SPEED, 2, param1=1, param2=0.6, param3=-1)
    assert got.fence is not None and len(got.fence) == 4
    zones = fence_of(got.fence, ORIGIN)
    assert zones.circles[0].radius_m == 3 and zones.circles[0].north_m == pytest.approx(0)
    assert len(zones.polygons[0].vertices) == 3
    # Written again and read back: the same fence, in the same place.
    again = tmp_path / "again.plan"
    write_mission_file(again, got.mission, got.fence, ORIGIN)
    assert read_mission_file(again).fence == got.fence


def test_a_local_fence_is_written_in_latitude_and_longitude_about_the_start(
    tmp_path: Path,
) -> None:
    circle = dialect.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
    fence = [MissionItem(circle, MAV_FRAME_LOCAL_NED, x=20000, param1=3)]
    path = tmp_path / "f.plan"
    write_mission_file(path, [], fence, ORIGIN)
    back = read_mission_file(path).fence
    assert back is not None and back[0].frame == MAV_FRAME_GLOBAL
    (zone,) = fence_of(back, ORIGIN).circles
    where = (zone.north_m, zone.east_m, zone.radius_m)
    assert where == pytest.approx((2.0, 0.0, 3.0), abs=0.01)


def test_csv_points_and_speeds_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "square.csv"
    path.write_text("# a 2 m square\nnorth,east,speed\n2,0,0.5\n2,2\n0,2,0.3\n0,0\n")
    got = read_mission_file(path)
    assert [i.command for i in got.mission] == [SPEED, WP, WP, SPEED, WP, WP]
    assert got.mission[2].position_m() == (2.0, 2.0)
    assert got.lines == [3, 3, 4, 5, 5, 6]
    out = tmp_path / "out.csv"
    write_mission_file(out, got.mission, [], ORIGIN)
    assert out.read_text() == "north,east,speed\n2,0,0.5\n2,2,0.5\n0,2,0.3\n0,0,0.3\n"
    assert read_mission_file(out).mission == got.mission
    # A mission in latitude and longitude is written as metres from the start (1e-7 deg
    # is 1.1 cm of latitude: the point is where its degrees put it, within 6 mm).
    lat, lon = ORIGIN.to_global(3.0, -1.5)
    world = [MissionItem(WP, MAV_FRAME_GLOBAL, x=lat, y=lon), MissionItem(RTL, MAV_FRAME_MISSION)]
    rows = render_mission_file(out, world, [], ORIGIN).splitlines()
    assert rows[0] == "north,east,speed" and rows[2] == "0,0"
    assert [float(v) for v in rows[1].split(",")] == pytest.approx([3.0, -1.5], abs=0.006)


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("1,0\n2,x\n", ":2: '2,x': 'x' is not a number"),
        ("1,0\n\n# c\n1,2,3,4\n", ":4: '1,2,3,4': expected N,E,speed"),
        ("1,0,-1\n", ":1: '1,0,-1': speed -1 m/s: want more than 0"),
        ("1,nan\n", ":1: '1,nan': every value must be a finite number"),
        ("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t0\t0\t0\t1\n1\t0\t1\t16\t0\t0\n", ":3: "),
        ("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t0\t0\t0\t1\n2\t0\t1\t16\t0\t0\t0\t0\t0\t0\t0\t1\n",
         ":3: '2\\t0\\t1\\t16"),
        ("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t0\t0\t0\t1\n1\t0\t1\t16\t0\t0\t0\t0\tx\t0\t0\t1\n",
         "'x' is not a number"),
        ('{\n  "fileType": "Plan",\n  "mission": {,\n}', ":3: not JSON"),
        ('{"fileType": "Plan", "mission": {"items": [{"type": "ComplexItem"}]}}',
         "mission item 0: a 'ComplexItem'"),
        ('{"fileType": "Other"}', "not a QGroundControl plan"),
    ],
)  # fmt: skip
def test_a_bad_line_is_refused_with_its_number(tmp_path: Path, text: str, needle: str) -> None:
    path = tmp_path / "bad.txt"
    path.write_text(text)
    with pytest.raises(UsageError) as refused:
        read_mission_file(path)
    assert needle in str(refused.value)
    assert str(refused.value).startswith(str(path))


def test_polygon_points_take_no_speed(tmp_path: Path) -> None:
    path = tmp_path / "poly.csv"
    path.write_text("0,0\n3,0\n3,3,0.5\n")
    with pytest.raises(UsageError, match=r":3: '3,3,0.5': expected N,E "):
        read_points(path, speeds=False)
    path.write_text("0,0\n3,0\n3,3\n")
    assert [(n, e) for _line, n, e, _s in read_points(path, speeds=False)] == [
        (0, 0),
        (3, 0),
        (3, 3),
    ]


def test_missing_file_is_a_usage_error(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="no such file"):
        read_mission_file(tmp_path / "none.plan")
