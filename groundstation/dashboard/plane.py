"""The robot in the plane, for the dashboard's view from above: where it is, where it
has been, the mission it runs and the fence it keeps.

:class:`PlaneTrack` is sans-I/O like :class:`~groundstation.dashboard.history.History`:
fed every message (it keeps BALANCE_STATE's pose in the plane, and MISSION_CURRENT's
item and what it says the robot holds, :class:`~groundstation.plan_ids.PlanIds`),
given the mission and the fence as the robot holds them (:class:`Plan`, placed in the
plane by the robot's own contract, :func:`protocol.robot.mission.plan_of` and
:func:`~protocol.robot.mission.fence_of`), asked for a :class:`PlaneView` when the view
is drawn. Conventions as LOCAL_POSITION_NED's: north, east in metres from the start;
yaw left positive, 0 facing north.

The trail keeps a point each time the robot has moved
:data:`~groundstation.track.TRACK_STEP_M` from the last one (so a robot that stands
still adds nothing; :class:`~groundstation.track.TrackThinner`, as Rerun's track), the
last :data:`TRAIL_POINTS` of them; a robot restart (its boot clock going back) starts it afresh.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Final

import numpy as np
import numpy.typing as npt

from groundstation.plan_ids import PlanIds
from groundstation.telemetry import RESTART_JUMP_S
from groundstation.track import TRACK_STEP_M, TrackThinner
from protocol import messages as m
from protocol.robot.mission import Fence, Waypoint

#: Points of the trail kept: 100 m of it at TRACK_STEP_M.
TRAIL_POINTS: Final = 10_000

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Plan:
    """The mission (its waypoints in the plane, in order) and the fence the robot holds."""

    waypoints: tuple[Waypoint, ...] = ()
    fence: Fence = field(default_factory=Fence)
    items: int = 0
    """The mission's item count (speed changes included): what MISSION_CURRENT.total
    says while this plan is the robot's."""
    mission_id: int = 0
    fence_id: int = 0
    """The robot's opaque ids of the two lists (their MISSION_COUNTs'; 0: none)."""

    @property
    def ids(self) -> PlanIds:
        """What MISSION_CURRENT says while this plan is the robot's."""
        return PlanIds(self.items, self.mission_id, self.fence_id)


@dataclass(frozen=True)
class Pose:
    north_m: float
    east_m: float
    yaw_rad: float


@dataclass(frozen=True)
class PlaneView:
    """What the view from above draws: the plan, the current item (None: no mission
    run reported), the pose (None: none received), the trail (oldest first, shape (n,))."""

    plan: Plan
    current: int | None
    mission_items: int | None
    """MISSION_CURRENT.total: the robot's item count now (None: not heard)."""
    robot_ids: PlanIds | None
    """What the robot's latest MISSION_CURRENT says it holds (None: not heard)."""
    pose: Pose | None
    trail_north_m: Array
    trail_east_m: Array


class PlaneTrack:
    """The robot's pose and trail, its current mission item, and the plan shown."""

    def __init__(self, step_m: float = TRACK_STEP_M, points: int = TRAIL_POINTS):
        self._thinner = TrackThinner(step_m)
        self.plan = Plan()
        self._trail: deque[tuple[float, float]] = deque(maxlen=points)
        self._pose: Pose | None = None
        self._boot_s: float | None = None
        self._current: int | None = None
        self._total: int | None = None
        self._ids: PlanIds | None = None

    def set_plan(self, plan: Plan) -> None:
        self.plan = plan

    def feed(self, msg: m.Message) -> None:
        """Take in one decoded message (the ones it does not use cost a type test)."""
        if isinstance(msg, m.BalanceState):
            t = msg.time_usec * 1e-6
            if self._boot_s is not None and t < self._boot_s - RESTART_JUMP_S:
                self._trail.clear()  # the robot restarted: a new start, a new plane
                self._thinner.reset()
            self._boot_s = t
            north, east = float(msg.north), float(msg.east)
            if not (math.isfinite(north) and math.isfinite(east)):
                return
            self._pose = Pose(north, east, float(msg.yaw))
            if len(self._thinner.keep([north], [east])):
                self._trail.append((north, east))
        elif isinstance(msg, m.MissionCurrent):
            self._current = int(msg.seq)
            self._total = int(msg.total)
            self._ids = PlanIds.of_current(msg)

    def view(self) -> PlaneView:
        if self._trail:
            trail = np.asarray(self._trail, dtype=np.float64)
            north, east = trail[:, 0].copy(), trail[:, 1].copy()
        else:
            north = east = np.zeros(0)
        return PlaneView(
            self.plan, self._current, self._total, self._ids, self._pose, north, east
        )
