"""The plane in Rerun: the mission's path and points, the fence, the robot's track, in
the 3D world beside the robot and in a 2D view from above.

Frames (north, east in metres from the start, as LOCAL_POSITION_NED has them):

- 3D, the world of :mod:`~groundstation.rerun.robot3d`: x north, y west (the robot starts
  facing +x with +y to its left), z up; the plane's lines lie just above the floor;
- 2D, from above: x east, y south (Rerun's 2D y points down), so that north is up.

What is drawn, and when:

- the mission (MISSION_ITEM_INT, mission_type 0) and the fence (mission_type 1) as the
  robot holds them: the items of a list are gathered by ``seq`` (a ``seq`` 0 begins a
  new list), placed in the plane by the robot's own contract (:func:`plan_of`,
  :func:`fence_of`, about the origin in the parameters known: MIS_ORIGIN_*), and drawn
  statically (a list sent again replaces the one shown): the path from the start
  through the points in order, each point labelled with its item number; the fence's
  circles and polygons. The robot's on-board log writes its lists when a mission run
  starts; live, they come whenever a ground station on the session downloads them (the
  dashboard does when it starts);
- the track (BALANCE_STATE's ``north``, ``east``): a point each time the robot has moved
  a centimetre (:class:`~groundstation.track.TrackThinner`, as the dashboard's trail),
  on the robot's time; the views show its whole history up to the time cursor;
- the robot from above (2D): a transform per BALANCE_STATE row (its position and
  heading) under which a static marker is drawn; a transform is always shown as of
  the time cursor, whatever a view's time range.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any, Final

import numpy as np
import rerun as rr

from groundstation.rerun import entities as e
from groundstation.rerun.robot3d import quaternions
from groundstation.track import TrackThinner
from protocol.log.table import Table
from protocol.robot.mission import Fence, Origin, Waypoint, fence_of, origin_of, plan_of
from protocol.services import MissionItem, MissionRefused
from protocol.services.mission_items import MAV_MISSION_TYPE_FENCE, MAV_MISSION_TYPE_MISSION

#: The fields of MISSION_ITEM_INT the plane reads.
ITEM_FIELDS: Final = (
    "seq", "frame", "command", "x", "y", "z", "param1", "param2", "param3", "param4",
    "mission_type",
)  # fmt: skip
#: How high the plane's lines are drawn above the floor (m), so that they are not hidden
#: in its grid.
LIFT_M: Final = 0.01
#: A robot clock that goes back by more than this has restarted (ns).
RESTART_NS: Final = 1_000_000_000
#: Sides of the polygon a fence circle is drawn as.
CIRCLE_SIDES: Final = 72
#: The marker of the robot from above (m): an arrow along its heading, about as long
#: as the robot is wide.
MARKER_M: Final = 0.3


def to_world(north: np.ndarray, east: np.ndarray, z: float = LIFT_M) -> np.ndarray:
    """3D world points (shape (n, 3)) of plane points (m, shape (n,))."""
    n = np.asarray(north, dtype=np.float64)
    return np.stack([n, -np.asarray(east, dtype=np.float64), np.full(n.shape, z)], axis=1)


def to_above(north: np.ndarray, east: np.ndarray) -> np.ndarray:
    """2D points of the view from above (shape (n, 2)) of plane points (m, shape (n,))."""
    return np.stack([np.asarray(east, dtype=np.float64), -np.asarray(north, dtype=np.float64)], 1)


def path_of(waypoints: list[Waypoint]) -> tuple[np.ndarray, np.ndarray]:
    """North and east (m) of the path: the start, then each point in order."""
    north = np.array([0.0, *(w.north_m for w in waypoints)])
    east = np.array([0.0, *(w.east_m for w in waypoints)])
    return north, east


def fence_rings(fence: Fence) -> list[tuple[np.ndarray, np.ndarray]]:
    """Each zone of ``fence`` as a closed ring of (north, east) m."""
    rings = []
    phi = np.linspace(0.0, 2.0 * math.pi, CIRCLE_SIDES + 1)
    for c in fence.circles:
        rings.append((c.north_m + c.radius_m * np.cos(phi), c.east_m + c.radius_m * np.sin(phi)))
    for p in fence.polygons:
        vertices = [*p.vertices, p.vertices[0]]
        rings.append((np.array([v[0] for v in vertices]), np.array([v[1] for v in vertices])))
    return rings


def extent(parts: list[tuple[np.ndarray, np.ndarray]]) -> tuple[float, float, float, float] | None:
    """(north min, north max, east min, east max) of the (north, east) point sets, or None
    where none has a finite point."""
    empty = np.zeros(0)
    north = np.concatenate([empty, *(np.asarray(n, dtype=np.float64).ravel() for n, _ in parts)])
    east = np.concatenate([empty, *(np.asarray(e_, dtype=np.float64).ravel() for _, e_ in parts)])
    ok = np.isfinite(north) & np.isfinite(east)
    if not ok.any():
        return None
    n, ea = north[ok], east[ok]
    return float(n.min()), float(n.max()), float(ea.min()), float(ea.max())


def log_extent(
    tables: Mapping[str, Table], params: Mapping[str, float]
) -> tuple[float, float, float, float] | None:
    """Where a log's plane lies: its track, and the path and fence it holds."""
    parts: list[tuple[np.ndarray, np.ndarray]] = []
    state = tables.get("BALANCE_STATE")
    if state is not None and "north" in state.columns and "east" in state.columns:
        parts.append((state.columns["north"], state.columns["east"]))
    items = tables.get("MISSION_ITEM_INT")
    if items is not None and len(items):
        mapper = PlaneMapper()
        mapper.items(items, params)
        parts.extend(mapper.drawn)
    return extent(parts)


def _static(entity: str, columns: Any, rows: int) -> tuple[str, list[Any], Any, int]:
    return entity, [], columns, rows


class PlaneMapper:
    """The plane's share of :class:`~groundstation.rerun.mapping.EntityMapper` (see the
    module docstring); returns (entity, indexes, columns, rows) for its batches."""

    def __init__(self) -> None:
        self._lists: dict[int, dict[int, MissionItem]] = {
            MAV_MISSION_TYPE_MISSION: {},
            MAV_MISSION_TYPE_FENCE: {},
        }
        self._drawn: dict[int, list[MissionItem] | None] = dict.fromkeys(self._lists)
        self._thinner = TrackThinner()
        self._last_ns: int | None = None
        #: The (north, east) point sets of the path and fence last drawn, by list kind.
        self._shapes: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}

    @property
    def drawn(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """The path's and the fence's points as last drawn, (north, east) m each."""
        return [part for parts in self._shapes.values() for part in parts]

    def static(self) -> list[tuple[str, Any]]:
        """The robot's marker from above (under its per-row transform)."""
        return [
            (
                f"{e.PLANE_ROBOT}/marker",
                rr.Arrows2D(
                    origins=[[0.0, MARKER_M / 2]],
                    vectors=[[0.0, -MARKER_M]],
                    colors=[e.TRACK_COLOR],
                    radii=[0.012],
                ),
            )
        ]

    # -- the lists ----------------------------------------------------------------------

    def items(self, t: Table, params: Mapping[str, float]) -> list[tuple[str, list[Any], Any, int]]:
        """Take in MISSION_ITEM_INT rows; the static batches of the lists they changed."""
        f = t.columns
        touched: set[int] = set()
        for k in range(len(t)):
            kind = int(f["mission_type"][k])
            if kind not in self._lists:
                continue
            seq = int(f["seq"][k])
            if seq == 0:
                self._lists[kind] = {}
            self._lists[kind][seq] = MissionItem(
                int(f["command"][k]),
                int(f["frame"][k]),
                x=int(f["x"][k]),
                y=int(f["y"][k]),
                z=float(f["z"][k]),
                param1=float(f["param1"][k]),
                param2=float(f["param2"][k]),
                param3=float(f["param3"][k]),
                param4=float(f["param4"][k]),
            )
            touched.add(kind)
        origin = origin_of(
            params.get("MIS_ORIGIN_LAT", 0.0),
            params.get("MIS_ORIGIN_LON", 0.0),
            params.get("MIS_ORIGIN_ALT", 0.0),
        )
        out: list[tuple[str, list[Any], Any, int]] = []
        for kind in sorted(touched):
            got = self._lists[kind]
            items = [got[k] for k in range(len(got)) if k in got]
            if len(items) != len(got) or items == self._drawn[kind]:
                continue  # a list still arriving, or the one drawn already
            self._drawn[kind] = items
            out += self._mission(items, origin) if kind == 0 else self._fence(items, origin)
        return out

    def _mission(
        self, items: list[MissionItem], origin: Origin
    ) -> list[tuple[str, list[Any], Any, int]]:
        try:
            waypoints = plan_of(items, origin)
        except MissionRefused:
            return []  # the robot took it about another origin: not placed here
        north, east = path_of(waypoints)
        self._shapes[MAV_MISSION_TYPE_MISSION] = [(north, east)]
        shown = [w for w in waypoints if not w.home]
        labels = [str(w.seq) for w in shown]
        pn = np.array([w.north_m for w in shown])
        pe = np.array([w.east_m for w in shown])
        color = [e.PATH_COLOR]
        return [
            _static(
                e.WORLD_PATH,
                rr.LineStrips3D.columns(
                    strips=[to_world(north, east)], colors=color, radii=[0.008]
                ).partition([1]),
                1,
            ),
            _static(
                e.PLANE_PATH,
                rr.LineStrips2D.columns(
                    strips=[to_above(north, east)], colors=color, radii=[0.015]
                ).partition([1]),
                1,
            ),
            _static(
                e.WORLD_POINTS,
                rr.Points3D.columns(
                    positions=to_world(pn, pe), labels=labels, radii=[0.03] * len(labels)
                ).partition([len(labels)]),
                1,
            ),
            _static(
                e.PLANE_POINTS,
                rr.Points2D.columns(
                    positions=to_above(pn, pe), labels=labels, radii=[0.05] * len(labels)
                ).partition([len(labels)]),
                1,
            ),
        ]

    def _fence(
        self, items: list[MissionItem], origin: Origin
    ) -> list[tuple[str, list[Any], Any, int]]:
        try:
            rings = fence_rings(fence_of(items, origin))
        except MissionRefused:
            return []
        self._shapes[MAV_MISSION_TYPE_FENCE] = rings
        color = [e.FENCE_COLOR] * len(rings)
        return [
            _static(
                e.WORLD_FENCE,
                rr.LineStrips3D.columns(
                    strips=[to_world(n, ea) for n, ea in rings],
                    colors=color,
                    radii=[0.01] * len(rings),
                ).partition([len(rings)]),
                1,
            ),
            _static(
                e.PLANE_FENCE,
                rr.LineStrips2D.columns(
                    strips=[to_above(n, ea) for n, ea in rings],
                    colors=color,
                    radii=[0.02] * len(rings),
                ).partition([len(rings)]),
                1,
            ),
        ]

    # -- the robot ----------------------------------------------------------------------

    def poses(
        self, t: Table, idx: list[Any], times: Callable[[Table], list[Any]]
    ) -> list[tuple[str, list[Any], Any, int]]:
        """BALANCE_STATE rows (with ``north``, ``east``, ``yaw``; ``idx`` their index
        columns, ``times`` makes those of some of them): the track's new points, on their
        own rows' times, and the robot from above at every row."""
        f = t.columns
        robot_ns = t.robot_ns
        if robot_ns is not None and len(robot_ns):
            if self._last_ns is not None and robot_ns[0] < self._last_ns - RESTART_NS:
                self._thinner.reset()  # the robot restarted: a new start, a new plane
            self._last_ns = int(robot_ns[-1])
        north = np.asarray(f["north"], dtype=np.float64)
        east = np.asarray(f["east"], dtype=np.float64)
        yaw = np.nan_to_num(np.asarray(f["yaw"], dtype=np.float64))
        n = len(t)
        out: list[tuple[str, list[Any], Any, int]] = [
            (
                e.PLANE_ROBOT,
                idx,
                rr.Transform3D.columns(
                    translation=np.concatenate([to_above(north, east), np.zeros((n, 1))], 1),
                    quaternion=quaternions((0.0, 0.0, 1.0), -yaw),
                ),
                n,
            )
        ]
        kept = self._thinner.keep(north, east)
        if len(kept):
            at = times(t.take(kept))
            k = len(kept)
            out.append(
                (
                    e.WORLD_TRACK,
                    at,
                    rr.Points3D.columns(
                        positions=to_world(north[kept], east[kept], LIFT_M / 2),
                        colors=[e.TRACK_COLOR] * k,
                        radii=[0.01] * k,
                    ),
                    k,
                )
            )
            out.append(
                (
                    e.PLANE_TRACK,
                    at,
                    rr.Points2D.columns(
                        positions=to_above(north[kept], east[kept]),
                        colors=[e.TRACK_COLOR] * k,
                        radii=[0.012] * k,
                    ),
                    k,
                )
            )
        return out
