"""The robot's mission and fence: served over the mission protocol, checked as the
contract says (:mod:`protocol.robot.mission`), and kept.

An upload is checked against the parameters in force (the origin, ``DRV_SPEED_MAX``),
the fence stored and where the robot is: a mission with a point outside the fence or
within FENCE_MARGIN of it (where the robot stops short), or a fence the robot stands
outside of, is refused with the item or the robot's position,
and the lists stored before stay; so is a fence of more zones than the robot holds. The
waypoints in the plane (:attr:`RobotMissions.plan`) are what the mission follower reads;
the fence's zones (:attr:`RobotMissions.fence`) go to the robot's tick (``keep_fence``),
which keeps them (:mod:`sim_robot.fence`).
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable

from protocol import messages as m
from protocol.robot.mission import (
    Fence,
    Origin,
    Waypoint,
    check_fence_at,
    fence_of,
    origin_of,
    plan_of,
)
from protocol.services import MissionItem, MissionRefused, MissionServer, Send, StatustextIds
from protocol.services.mission_items import MAV_MISSION_TYPE_FENCE, MAV_MISSION_TYPE_MISSION
from sim_robot.errors import SettingError
from sim_robot.fence import check_capacity
from sim_robot.params import RobotParams

MAV_MISSION_NO_SPACE = m.dialect.MAV_MISSION_NO_SPACE


def origin_from(params: RobotParams) -> Origin:
    """The start point the robot reports, from MIS_ORIGIN_LAT/LON/ALT."""
    return origin_of(params.mis_origin_lat_deg, params.mis_origin_lon_deg, params.mis_origin_alt_m)


class RobotMissions:
    """The mission service of a robot whose parameters are ``params()`` and which
    stands at ``position()`` (north, east m of its start)."""

    def __init__(
        self,
        send: Send,
        params: Callable[[], RobotParams],
        position: Callable[[], tuple[float, float]],
        *,
        text_ids: StatustextIds | None = None,
        on_change: Callable[[int], None] | None = None,
        on_current: Callable[[int], None] | None = None,
        status: Callable[[], tuple[int, int]] | None = None,
        keep_fence: Callable[[Fence], None] | None = None,
    ):
        self._params = params
        self._position = position
        self._notify = on_change
        self._keep_fence = keep_fence
        self.server = MissionServer(
            send,
            validate=self._validate,
            on_change=self._changed,
            on_current=on_current,
            status=status,
            system_id=m.ROBOT_SYSID,
            component_id=m.ROBOT_COMPID,
            text_ids=text_ids,
        )
        self.plan: list[Waypoint] = []
        self.fence = Fence()

    @property
    def origin(self) -> Origin:
        return origin_from(self._params())

    def _validate(self, mission_type: int, items: list[MissionItem]) -> None:
        params = self._params()
        if mission_type == MAV_MISSION_TYPE_MISSION:
            plan_of(
                items,
                self.origin,
                speed_max_m_s=params.drv_speed_max_m_s,
                fence=self.fence,
                margin_m=params.fence_margin_m,
            )
        elif mission_type == MAV_MISSION_TYPE_FENCE:
            fence = fence_of(items, self.origin)
            try:
                check_capacity(fence)
            except SettingError as exc:
                raise MissionRefused(MAV_MISSION_NO_SPACE, str(exc)) from None
            check_fence_at(fence, *self._position())

    def _changed(self, mission_type: int) -> None:
        self.reload()
        if self._notify is not None:
            self._notify(mission_type)

    def store(self, mission_type: int, items: list[MissionItem]) -> None:
        """Keep ``items`` as the robot's own list of ``mission_type``, checked as an upload
        is (MissionRefused): how a lockstep run gives its robot a mission."""
        self._validate(mission_type, items)
        self.server.lists[mission_type] = list(items)
        if mission_type == MAV_MISSION_TYPE_MISSION:
            self.server.set_current(0)
        self._changed(mission_type)

    def reload(self) -> None:
        """Place the stored lists again (after an upload, or a change of the origin)."""
        origin = self.origin
        # Both were taken when uploaded; a new origin places them again, still whole.
        with contextlib.suppress(MissionRefused):
            self.fence = fence_of(self.server.fence, origin)
        if self._keep_fence is not None:
            self._keep_fence(self.fence)
        with contextlib.suppress(MissionRefused):
            self.plan = plan_of(self.server.mission, origin)
