"""Missions and fences as the robot takes them: which items, in which frames, placed where.

The robot has no GPS. Positions are metres north and east of its start point, the
origin of LOCAL_POSITION_NED (x north, y east, as it faces north at the start). An item
placed in latitude and longitude (MAVSDK and QGroundControl plan so) is taken about the
start point's latitude and longitude, the ``MIS_ORIGIN_LAT``/``MIS_ORIGIN_LON``
parameters, which the robot reports in HOME_POSITION and GPS_GLOBAL_ORIGIN: a flat earth
about it (:class:`Origin`), good to a millimetre within a few hundred metres. The origin
is the one the robot reports, in MAVLink's 1e-7 degrees, so the planner and the robot
place a point alike; a parameter holds it as float32 (within about 0.5 m of the value
asked for, which only moves the frame, not the points in it).

A mission (mission_type 0; items numbered from 0 as PX4 numbers them, no home item):

- NAV_WAYPOINT (16), in MAV_FRAME_LOCAL_NED or a global frame (GLOBAL, GLOBAL_INT,
  GLOBAL_RELATIVE_ALT, GLOBAL_RELATIVE_ALT_INT): param1 hold (s), param2 acceptance
  radius (m, 0: ``MIS_ACCEPT``); z, param3 and param4 (yaw) are not used;
- DO_CHANGE_SPEED (178): param2 the speed of the legs that follow (m/s, at most
  ``DRV_SPEED_MAX``; -1 no change, -2 back to ``DRV_SPEED``);
- NAV_RETURN_TO_LAUNCH (20): back to the start point.

A fence (mission_type 1): NAV_FENCE_CIRCLE_INCLUSION (5003; param1 radius, m, about x,
y) and NAV_FENCE_POLYGON_VERTEX_INCLUSION (5001; param1 the polygon's vertex count, its
vertices consecutive), in the same frames. The robot keeps inside every zone at once
(their intersection: a circle about the start and a polygon bound it together; PX4
takes their union). A waypoint outside the fence is refused at upload with its item
number, and so is one within FENCE_MARGIN of the fence's boundary: the robot stops
that far inside the fence, so it would never reach the point (the mission would end
short of it). A fence that the robot stands outside of is refused, with where it is.

A point more than 10 km from the start is refused (:data:`MAX_RANGE_M`). Anything else
is refused with which item, and the MISSION_ACK's type says of what kind
(MAV_MISSION_UNSUPPORTED: the command; MAV_MISSION_UNSUPPORTED_FRAME; MAV_MISSION_
INVALID_PARAM1/2 or PARAM5_X: a value; MAV_MISSION_DENIED: outside the fence).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

from protocol.messages import dialect
from protocol.services.mission_items import (
    GLOBAL_FRAMES,
    GLOBAL_SCALE,
    LOCAL_FRAMES,
    MissionItem,
    command_name,
    frame_name,
)
from protocol.services.mission_server import MissionRefused

_gen = dialect

NAV_WAYPOINT: Final = _gen.MAV_CMD_NAV_WAYPOINT
DO_CHANGE_SPEED: Final = _gen.MAV_CMD_DO_CHANGE_SPEED
NAV_RETURN_TO_LAUNCH: Final = _gen.MAV_CMD_NAV_RETURN_TO_LAUNCH
FENCE_CIRCLE: Final = _gen.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
FENCE_VERTEX: Final = _gen.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
#: What the robot takes in each list.
MISSION_COMMANDS: Final = (NAV_WAYPOINT, DO_CHANGE_SPEED, NAV_RETURN_TO_LAUNCH)
FENCE_COMMANDS: Final = (FENCE_CIRCLE, FENCE_VERTEX)
#: The frames a position may be given in.
POSITION_FRAMES: Final = LOCAL_FRAMES | GLOBAL_FRAMES
#: WGS-84's equatorial radius (m): the flat earth's scale about the origin.
EARTH_RADIUS_M: Final = 6378137.0
#: The farthest a point may be from the start (m): the flat earth holds to a millimetre
#: within a few hundred metres, and a point farther is a planning slip (an item at
#: latitude and longitude 0 while the start is elsewhere).
MAX_RANGE_M: Final = 10_000.0
#: How the STATUSTEXT of a fence event begins (the robot stopped at the fence's edge,
#: or found outside the fence), as a log's reader finds them.
FENCE_TEXT: Final = "fence: "
#: DO_CHANGE_SPEED param2: -1 keeps the speed, -2 goes back to the default.
SPEED_UNCHANGED: Final = -1.0
SPEED_DEFAULT: Final = -2.0


@dataclass(frozen=True)
class Origin:
    """The start point in MAVLink's units: latitude and longitude in 1e-7 deg, altitude m."""

    lat_e7: int = 0
    lon_e7: int = 0
    alt_m: float = 0.0

    @classmethod
    def from_degrees(cls, lat_deg: float, lon_deg: float, alt_m: float = 0.0) -> Origin:
        return cls(round(lat_deg * GLOBAL_SCALE), round(lon_deg * GLOBAL_SCALE), alt_m)

    def _scale(self) -> tuple[float, float]:
        """Metres per 1e-7 deg north and east."""
        per = math.radians(1.0 / GLOBAL_SCALE) * EARTH_RADIUS_M
        return per, per * math.cos(math.radians(self.lat_e7 / GLOBAL_SCALE))

    def to_local(self, lat_e7: int, lon_e7: int) -> tuple[float, float]:
        """(north, east) m of a point given in 1e-7 deg."""
        north, east = self._scale()
        dlon = (lon_e7 - self.lon_e7 + 1_800_000_000) % 3_600_000_000 - 1_800_000_000
        return (lat_e7 - self.lat_e7) * north, dlon * east

    def to_global(self, north_m: float, east_m: float) -> tuple[int, int]:
        """(latitude, longitude) in 1e-7 deg of a point north and east of the origin."""
        north, east = self._scale()
        lon = self.lon_e7 + round(east_m / east)
        lon = (lon + 1_800_000_000) % 3_600_000_000 - 1_800_000_000
        return self.lat_e7 + round(north_m / north), lon


def origin_of(lat_deg: float, lon_deg: float, alt_m: float) -> Origin:
    """The origin the parameters MIS_ORIGIN_LAT/LON/ALT give."""
    return Origin.from_degrees(lat_deg, lon_deg, alt_m)


@dataclass(frozen=True)
class Waypoint:
    """One point to go to: item ``seq``, metres north and east of the start, the leg's
    speed (m/s; None: DRV_SPEED), acceptance radius (m; None: MIS_ACCEPT), hold (s).
    ``home`` marks a return to launch (north and east are then 0)."""

    seq: int
    north_m: float
    east_m: float
    speed_m_s: float | None = None
    accept_m: float | None = None
    hold_s: float = 0.0
    home: bool = False


@dataclass(frozen=True)
class Circle:
    seq: int
    north_m: float
    east_m: float
    radius_m: float

    def contains(self, north_m: float, east_m: float) -> bool:
        return math.hypot(north_m - self.north_m, east_m - self.east_m) <= self.radius_m

    def clearance(self, north_m: float, east_m: float) -> float:
        """How far (m) the point is inside the circle (negative outside)."""
        return self.radius_m - math.hypot(north_m - self.north_m, east_m - self.east_m)

    def describe(self) -> str:
        return f"circle of {self.radius_m:g} m about N {self.north_m:g} E {self.east_m:g}"


@dataclass(frozen=True)
class Polygon:
    seq: int
    vertices: tuple[tuple[float, float], ...]

    def contains(self, north_m: float, east_m: float) -> bool:
        """Whether the point is inside (ray casting; the edge counts as inside)."""
        inside = False
        pts = self.vertices
        for k, (n1, e1) in enumerate(pts):
            n2, e2 = pts[k - 1]
            if _on_segment(north_m, east_m, n1, e1, n2, e2):
                return True
            if (e1 > east_m) != (e2 > east_m):
                n_cross = n1 + (east_m - e1) * (n2 - n1) / (e2 - e1)
                if north_m < n_cross:
                    inside = not inside
        return inside

    def clearance(self, north_m: float, east_m: float) -> float:
        """How far (m) the point is inside the polygon: its distance to the nearest side,
        negative outside (the robot keeps FENCE_MARGIN from every side)."""
        pts = self.vertices
        d = min(_to_segment(north_m, east_m, *pts[k - 1], *pts[k]) for k in range(len(pts)))
        return d if self.contains(north_m, east_m) else -d

    def describe(self) -> str:
        last = self.seq + len(self.vertices) - 1
        return f"polygon of {len(self.vertices)} vertices (items {self.seq}..{last})"


def _to_segment(n: float, e: float, n1: float, e1: float, n2: float, e2: float) -> float:
    """The distance (m) from (n, e) to the segment from (n1, e1) to (n2, e2)."""
    dn, de = n2 - n1, e2 - e1
    length2 = dn * dn + de * de
    t = 0.0 if length2 == 0.0 else min(max(((n - n1) * dn + (e - e1) * de) / length2, 0.0), 1.0)
    return math.hypot(n - (n1 + t * dn), e - (e1 + t * de))


def _on_segment(n: float, e: float, n1: float, e1: float, n2: float, e2: float) -> bool:
    cross = (n2 - n1) * (e - e1) - (e2 - e1) * (n - n1)
    if abs(cross) > 1e-9 * max(1.0, math.hypot(n2 - n1, e2 - e1)):
        return False
    return min(n1, n2) - 1e-9 <= n <= max(n1, n2) + 1e-9 and min(e1, e2) - 1e-9 <= e <= max(
        e1, e2
    ) + 1e-9


@dataclass(frozen=True)
class Fence:
    """The zones the robot keeps inside (all of them); none: no fence."""

    circles: tuple[Circle, ...] = ()
    polygons: tuple[Polygon, ...] = ()

    @property
    def zones(self) -> tuple[Circle | Polygon, ...]:
        return (*self.circles, *self.polygons)

    def __bool__(self) -> bool:
        return bool(self.circles or self.polygons)

    def outside(self, north_m: float, east_m: float) -> Circle | Polygon | None:
        """The first zone the point is outside of; None if inside them all."""
        for zone in self.zones:
            if not zone.contains(north_m, east_m):
                return zone
        return None

    def within(self, north_m: float, east_m: float, margin_m: float) -> Circle | Polygon | None:
        """The first zone the point is less than ``margin_m`` inside of (or outside);
        None if it keeps the margin from every zone's boundary."""
        for zone in self.zones:
            if zone.clearance(north_m, east_m) < margin_m:
                return zone
        return None

    def describe(self) -> str:
        if not self:
            return "no fence"
        return " and ".join(zone.describe() for zone in self.zones)


def _refuse(result: int, text: str) -> MissionRefused:
    return MissionRefused(result, text)


def _where(seq: int, item: MissionItem, origin: Origin) -> tuple[float, float]:
    """(north, east) m of a positional item, or refused for its frame or its values."""
    if item.frame not in POSITION_FRAMES:
        raise _refuse(
            _gen.MAV_MISSION_UNSUPPORTED_FRAME,
            f"item {seq}: {command_name(item.command).removeprefix('MAV_CMD_')} in"
            f" {frame_name(item.frame)}: the robot takes MAV_FRAME_LOCAL_NED or a global frame",
        )
    local = item.position_m()
    if local is None:
        if not -900_000_000 <= item.x <= 900_000_000:
            raise _refuse(
                _gen.MAV_MISSION_INVALID_PARAM5_X,
                f"item {seq}: latitude {item.x / GLOBAL_SCALE:g} deg is beyond +-90",
            )
        local = origin.to_local(item.x, item.y)
    far = math.hypot(*local)
    if far > MAX_RANGE_M:
        raise _refuse(
            _gen.MAV_MISSION_INVALID_PARAM5_X,
            f"item {seq}: {far / 1000:.1f} km from the start point, beyond"
            f" {MAX_RANGE_M / 1000:g} km (is MIS_ORIGIN_LAT/LON where the robot stands?)",
        )
    return local


def _unsupported(seq: int, item: MissionItem, allowed: Sequence[int], what: str) -> MissionRefused:
    names = ", ".join(command_name(c).removeprefix("MAV_CMD_") for c in allowed)
    return _refuse(
        _gen.MAV_MISSION_UNSUPPORTED,
        f"item {seq}: {command_name(item.command).removeprefix('MAV_CMD_')}"
        f" ({item.command}) is not supported in a {what}; supported: {names}",
    )


def plan_of(
    items: Sequence[MissionItem],
    origin: Origin,
    *,
    speed_max_m_s: float = math.inf,
    fence: Fence | None = None,
    margin_m: float = 0.0,
) -> list[Waypoint]:
    """The waypoints of a mission, each leg's speed set by the DO_CHANGE_SPEED before it.

    Raises :class:`~protocol.services.MissionRefused` for the first item the robot does
    not take: an unsupported command or frame, a speed above ``speed_max_m_s``, a point
    outside ``fence`` or within ``margin_m`` (FENCE_MARGIN, m) of its boundary.
    """
    speed: float | None = None
    out: list[Waypoint] = []
    for seq, item in enumerate(items):
        if item.command == NAV_WAYPOINT:
            north, east = _where(seq, item, origin)
            hold, accept = item.param1, item.param2
            if not math.isfinite(hold) or hold < 0:
                hold = 0.0
            accept_m = accept if math.isfinite(accept) and accept > 0 else None
            zone = fence.outside(north, east) if fence else None
            if zone is not None:
                raise _refuse(
                    _gen.MAV_MISSION_DENIED,
                    f"item {seq}: N {north:.2f} E {east:.2f} m is outside the fence"
                    f" ({zone.describe()})",
                )
            zone = fence.within(north, east, margin_m) if fence else None
            if zone is not None:
                inside = zone.clearance(north, east)
                raise _refuse(
                    _gen.MAV_MISSION_DENIED,
                    f"item {seq}: N {north:.2f} E {east:.2f} m is {inside:.2f} m inside the"
                    f" fence ({zone.describe()}), within FENCE_MARGIN {margin_m:g} m: the"
                    " robot stops that far inside and would not reach it",
                )
            out.append(Waypoint(seq, north, east, speed, accept_m, hold))
        elif item.command == DO_CHANGE_SPEED:
            value = item.param2
            if value == SPEED_UNCHANGED:
                continue
            if value == SPEED_DEFAULT:
                speed = None
                continue
            if not (math.isfinite(value) and 0 < value <= speed_max_m_s):
                raise _refuse(
                    _gen.MAV_MISSION_INVALID_PARAM2,
                    f"item {seq}: speed {value:g} m/s: want more than 0 and at most"
                    f" DRV_SPEED_MAX {speed_max_m_s:g} m/s (or -1, -2)",
                )
            speed = value
        elif item.command == NAV_RETURN_TO_LAUNCH:
            out.append(Waypoint(seq, 0.0, 0.0, speed, None, 0.0, home=True))
        else:
            raise _unsupported(seq, item, MISSION_COMMANDS, "mission")
    return out


def fence_of(items: Sequence[MissionItem], origin: Origin) -> Fence:
    """The zones of a fence list. Raises MissionRefused for the first item the robot
    does not take (an unsupported command or frame, a radius that is not positive, a
    polygon whose vertices do not agree on their count or are fewer than 3)."""
    circles: list[Circle] = []
    polygons: list[Polygon] = []
    seq = 0
    while seq < len(items):
        item = items[seq]
        if item.command == FENCE_CIRCLE:
            north, east = _where(seq, item, origin)
            if not (math.isfinite(item.param1) and item.param1 > 0):
                raise _refuse(
                    _gen.MAV_MISSION_INVALID_PARAM1,
                    f"item {seq}: circle radius {item.param1:g} m: want more than 0",
                )
            circles.append(Circle(seq, north, east, item.param1))
            seq += 1
        elif item.command == FENCE_VERTEX:
            count = item.param1
            if not (math.isfinite(count) and count >= 3 and count == int(count)):
                raise _refuse(
                    _gen.MAV_MISSION_INVALID_PARAM1,
                    f"item {seq}: polygon of {count:g} vertices: want a whole number of 3 or more",
                )
            n = int(count)
            vertices: list[tuple[float, float]] = []
            for k in range(seq, seq + n):
                if k >= len(items) or items[k].command != FENCE_VERTEX or items[k].param1 != count:
                    raise _refuse(
                        _gen.MAV_MISSION_INVALID_PARAM1,
                        f"item {k}: vertex {k - seq + 1} of the {n}-vertex polygon of item"
                        f" {seq} is missing",
                    )
                vertices.append(_where(k, items[k], origin))
            polygons.append(Polygon(seq, tuple(vertices)))
            seq += n
        else:
            raise _unsupported(seq, item, FENCE_COMMANDS, "fence")
    return Fence(tuple(circles), tuple(polygons))


def check_fence_at(fence: Fence, north_m: float, east_m: float) -> None:
    """Refuse (MAV_MISSION_DENIED) a fence the robot at (north, east) stands outside of."""
    zone = fence.outside(north_m, east_m)
    if zone is not None:
        raise _refuse(
            _gen.MAV_MISSION_DENIED,
            f"fence refused: the robot is at N {north_m:.2f} E {east_m:.2f} m, outside its"
            f" {zone.describe()}",
        )
