"""The real-time robot's MISSION and RTL modes, made of the motions it already has.

One follower for the real-time robot and the lockstep scenarios (``square``,
``figure8``): both call :meth:`MissionRunner.tick` after every control tick.

A leg is the robot's own ``turn`` towards the next waypoint, then its own ``drive`` by
the distance to it (with the leg's speed, DRV_SPEED by default, and the speed-aware
cascade of every drive), measured on the plane position the robot reports
(LOCAL_POSITION_NED: north, east from the start, dead reckoned from the encoders and
yaw). While it drives, the straight-line tracker (:mod:`sim_robot.path_tracker`) steers
the yaw reference every tick so that the robot holds the line from the leg's start (the
waypoint before, or where the robot stood) to its end, not only the direction to the
point. The waypoint is reached once the drive has ended within its acceptance radius
(NAV_WAYPOINT param2, or MIS_ACCEPT); short of it, the robot turns and drives again (up
to :data:`AIM_TRIES` times). Then MISSION_ITEM_REACHED, the hold the item asks for, and
the next item becomes current. RTL is one leg back to the start point.

No equation of the plant or of the controller is touched: the runner sits in the shell
and gives the robot the commands a ground station could give (and ``steer``, the drive's
yaw rate). The robot's own mode is the motion under way (BALANCE while turning on the
spot, DRIVE while driving); what it reports, in HEARTBEAT and in BALANCE_STATE.mode
alike (:meth:`MissionRunner.stamp`), is MISSION or RTL while one runs, so a ground
station, the log and its analysis see one mode.

The follower is made for the speed-aware position loop (POS_MODE 2, the default): with
the other forms each stop overshoots by about the acceptance radius and legs are aimed
again, so a start says so in a STATUSTEXT warning (:meth:`MissionRunner._warn_loop_form`).

The runner pauses (the current item kept, the robot braked to a hold) when asked, when
another command or the sticks take over, when the robot refuses a leg (the
ground-station failsafe), when it leaves its motor modes (a fall) and when the fence
stops it (:mod:`sim_robot.fence`); a start resumes at the current item. A start after
the mission is complete begins it again at item 0. With FENCE_ACTION 2 a fence event
starts RTL instead, whatever the robot was doing (a drive, the sticks, a mission).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Mapping, MutableMapping
from dataclasses import dataclass
from typing import Any, Final

from numpy.typing import NDArray

from protocol import messages as m
from protocol.robot.mission import Waypoint
from sim_robot.layout import YAW_HOLD
from sim_robot.lockstep import Robot
from sim_robot.missions import RobotMissions
from sim_robot.path_tracker import line_errors, steer_rate

#: How often a leg is aimed again when its drive ends outside the acceptance radius.
AIM_TRIES: Final = 3
#: A turn is done when the yaw reference has stopped and the yaw is within this (rad).
TURN_DONE_RAD: Final = math.radians(2.0)
#: A drive is done when the robot holds balance again and moves slower than this (m/s).
STILL_M_S: Final = 0.03
#: A turn is not begun for less than this (rad): the drive follows the heading it has.
TURN_MIN_RAD: Final = math.radians(1.0)
#: What a phase may take beyond its own duration before the mission pauses (s).
SLACK_S: Final = 15.0

MISSION_STATE_NO_MISSION: Final = m.dialect.MISSION_STATE_NO_MISSION
MISSION_STATE_NOT_STARTED: Final = m.dialect.MISSION_STATE_NOT_STARTED
MISSION_STATE_ACTIVE: Final = m.dialect.MISSION_STATE_ACTIVE
MISSION_STATE_PAUSED: Final = m.dialect.MISSION_STATE_PAUSED
MISSION_STATE_COMPLETE: Final = m.dialect.MISSION_STATE_COMPLETE
#: MISSION_CURRENT.mission_mode: in mission mode, or suspended.
MISSION_MODE_ACTIVE: Final = 1
MISSION_MODE_SUSPENDED: Final = 2


class Phase(enum.Enum):
    IDLE = "idle"
    TURN = "turn"
    DRIVE = "drive"
    HOLD = "hold"
    PAUSED = "paused"
    COMPLETE = "complete"


@dataclass(frozen=True)
class Pose:
    """Where the robot is: north, east (m from the start), yaw (rad, left positive, 0
    facing north), track speed (m/s)."""

    north_m: float
    east_m: float
    yaw_rad: float
    speed_m_s: float


def pose_of(state: Mapping[str, Any], i: int = -1) -> Pose:
    """The pose in BALANCE_STATE's columns ``state`` at row ``i``: the dead-reckoned
    north and east, the encoders' yaw and speed."""
    return Pose(
        float(state["north"][i]),
        float(state["east"][i]),
        float(state["yaw"][i]),
        float(state["velocity"][i]),
    )


def heading_to(pose: Pose, north_m: float, east_m: float) -> float:
    """The yaw (left positive, 0 north) that faces (north, east) from ``pose``."""
    return math.atan2(-(east_m - pose.east_m), north_m - pose.north_m)


class MissionRunner:
    """Runs the stored mission on ``robot``; :meth:`tick` once per control period after
    the robot ran, with the pose then and the robot's time (s)."""

    def __init__(
        self,
        robot: Robot,
        missions: RobotMissions,
        *,
        say: Callable[[int, str], None] = lambda severity, text: None,
    ):
        self.robot = robot
        self.missions = missions
        self._say = say
        self.phase = Phase.IDLE
        #: MISSION or RTL while one runs (or is paused), else None.
        self.mode: m.BalanceMode | None = None
        self._leg: Waypoint | None = None
        #: Where the current leg's line starts (north, east m), and the last point reached.
        self._from = (0.0, 0.0)
        self._last: tuple[float, float] | None = None
        self._tries = 0
        self._until = 0.0
        self._now = 0.0
        self._pose = Pose(0.0, 0.0, 0.0, 0.0)
        self._fence_seen = robot.fence_events()

    # -- what the robot reports --------------------------------------------------------------

    @property
    def running(self) -> bool:
        return self.phase in (Phase.TURN, Phase.DRIVE, Phase.HOLD)

    def reported_mode(self) -> m.BalanceMode | None:
        """The mode HEARTBEAT carries instead of the motion's, while one runs."""
        return self.mode if self.running else None

    def stamp(self, state: MutableMapping[str, NDArray[Any]]) -> None:
        """BALANCE_STATE's columns ``state`` (one tick's, from the robot's run) with the
        mode HEARTBEAT carries: MISSION or RTL while one runs, else as the robot ran."""
        mode = self.reported_mode()
        if mode is not None:
            state["mode"][:] = int(mode)

    def status(self) -> tuple[int, int]:
        """MISSION_CURRENT's (mission_state, mission_mode)."""
        if not self.missions.server.mission:
            return MISSION_STATE_NO_MISSION, 0
        if self.mode == m.BalanceMode.MISSION and self.running:
            return MISSION_STATE_ACTIVE, MISSION_MODE_ACTIVE
        if self.mode == m.BalanceMode.MISSION and self.phase == Phase.PAUSED:
            return MISSION_STATE_PAUSED, MISSION_MODE_SUSPENDED
        if self.phase == Phase.COMPLETE:
            return MISSION_STATE_COMPLETE, 0
        return MISSION_STATE_NOT_STARTED, 0

    # -- commands ----------------------------------------------------------------------------

    def _can_run(self, what: str) -> str:
        mode = self.robot.mode
        if mode not in (m.BalanceMode.BALANCE, m.BalanceMode.DRIVE, m.BalanceMode.GOTO):
            return f"{what}: the robot is in {mode.name}: balance first"
        return ""

    def start(self, first: int | None = None) -> tuple[bool, str]:
        """Run the mission from item ``first`` (None: the current one, where a pause left
        it; item 0 after the mission was complete)."""
        why = self._can_run("mission start")
        if why:
            return False, why
        server = self.missions.server
        if not self.missions.plan:
            return False, "mission start: no mission stored (upload one first)"
        if first is not None:
            if not 0 <= first < len(server.mission):
                return False, (
                    f"mission start: item {first} is beyond the mission's {len(server.mission)}"
                )
            server.set_current(first)
        elif self.phase == Phase.COMPLETE or self.mode == m.BalanceMode.RTL:
            server.set_current(0)
        if first is not None or server.current == 0:
            self._last = None  # the first leg's line starts where the robot stands
        self.mode = m.BalanceMode.MISSION
        self._warn_loop_form()
        self._next_leg()
        return True, ""

    def rtl(self) -> tuple[bool, str]:
        """Go back to the start point (the mission's current item is kept)."""
        why = self._can_run("return to launch")
        if why:
            return False, why
        self.mode = m.BalanceMode.RTL
        self._warn_loop_form()
        self._last = None
        self._begin(Waypoint(-1, 0.0, 0.0, home=True))
        return True, ""

    def _warn_loop_form(self) -> None:
        """Say so when the position loop is not the speed-aware cascade: the plain
        cascade (POS_MODE 1) and the additive form (0) overshoot the end of each drive by
        about the default acceptance radius (5-6 cm at 0.5 m/s), so most legs end outside
        it and are aimed again (a turn round and a drive back, up to :data:`AIM_TRIES`
        times): the path is followed, several times slower (a figure of eight at 0.5 m/s
        takes 290 s instead of 60). A mission still runs; POS_MODE 2, or a larger
        acceptance radius, is what it is made for."""
        form = self.robot.params.pos_mode
        if form != 2:
            self._say(
                m.Severity.WARNING,
                f"{self._what()}: POS_MODE {form} overshoots each stop; legs outside"
                f" {self.robot.params.mis_accept_m:g} m are re-aimed, slowly (POS_MODE 2"
                " or a larger MIS_ACCEPT)",
            )

    def pause(self, why: str = "") -> tuple[bool, str]:
        """Stop where the robot is and hold; the current item stays for a start."""
        if not self.running:
            return True, ""
        self.phase = Phase.PAUSED
        self.robot.balance()  # brakes to a hold where it is
        if why:
            self._say(m.Severity.WARNING, f"{self._what()} paused: {why}")
        return True, ""

    def taken_over(self) -> None:
        """Another command or the sticks took the robot: the mission pauses."""
        if self.running:
            self.phase = Phase.PAUSED
            self._say(m.Severity.WARNING, f"{self._what()} paused: another command took over")

    def set_current(self, seq: int) -> None:
        """A ground station chose item ``seq``: a running mission goes there now."""
        if self.running and self.mode == m.BalanceMode.MISSION:
            self._next_leg()

    def forget(self) -> None:
        """The mission changed (uploaded or cleared): a run of it ends."""
        if self.mode == m.BalanceMode.MISSION:
            if self.running:
                self.robot.balance()
            self.phase = Phase.IDLE
            self.mode = None

    # -- running -----------------------------------------------------------------------------

    def _what(self) -> str:
        return "return to launch" if self.mode == m.BalanceMode.RTL else "mission"

    def _next_leg(self) -> None:
        server = self.missions.server
        legs = [w for w in self.missions.plan if w.seq >= server.current]
        if not legs:
            self.phase = Phase.COMPLETE
            self.mode = None
            self._say(m.Severity.INFO, "mission complete")
            return
        if legs[0].seq != server.current:
            server.set_current(legs[0].seq)
        self._begin(legs[0])

    def _begin(self, leg: Waypoint) -> None:
        self._leg = leg
        pose = self._pose
        self._from = self._last if self._last is not None else (pose.north_m, pose.east_m)
        self._tries = 0
        self._aim()

    def _accept(self) -> float:
        leg = self._leg
        assert leg is not None
        if leg.accept_m is not None:
            return leg.accept_m
        return self.robot.params.mis_accept_m

    def _aim(self) -> None:
        """Turn towards the leg's point (or, facing it already, drive)."""
        leg = self._leg
        assert leg is not None
        self._tries += 1
        pose = self._pose
        if math.hypot(leg.north_m - pose.north_m, leg.east_m - pose.east_m) <= self._accept():
            self._arrived()  # there already (a drive by 0 m would drive on without end)
            return
        delta = math.remainder(heading_to(pose, leg.north_m, leg.east_m) - pose.yaw_rad, math.tau)
        if abs(delta) < TURN_MIN_RAD:
            self._drive()
            return
        ok, why = self.robot.turn(math.degrees(delta))
        if not ok:
            self._refused(why)
            return
        rate = math.radians(self.robot.params.trn_rate_deg_s)
        self.phase = Phase.TURN
        self._until = self._now + abs(delta) / rate + SLACK_S

    def _drive(self) -> None:
        leg = self._leg
        assert leg is not None
        pose = self._pose
        distance = math.hypot(leg.north_m - pose.north_m, leg.east_m - pose.east_m)
        speed = leg.speed_m_s or self.robot.params.drv_speed_m_s
        speed = min(speed, self.robot.params.drv_speed_max_m_s)
        if distance <= 0.0:
            self._arrived()
            return
        ok, why = self.robot.drive(speed, distance)
        if not ok:
            self._refused(why)
            return
        self.phase = Phase.DRIVE
        accel = self.robot.params.drv_accel_m_s2
        self._until = self._now + distance / speed + speed / accel + SLACK_S

    def _refused(self, why: str) -> None:
        self.phase = Phase.PAUSED
        self._say(m.Severity.WARNING, f"{self._what()} paused: {why}")

    def tick(self, pose: Pose, now_s: float) -> None:
        """One control period: the robot's pose after it ran, at robot time ``now_s``."""
        self._pose = pose
        self._now = now_s
        if self._fence():
            return
        if not self.running:
            return
        mode = self.robot.mode
        if mode not in (m.BalanceMode.BALANCE, m.BalanceMode.DRIVE):
            if mode in (m.BalanceMode.FALLEN, m.BalanceMode.IDLE, m.BalanceMode.STARTUP):
                self.phase = Phase.PAUSED
                self._say(m.Severity.WARNING, f"{self._what()} paused: the robot is {mode.name}")
            else:
                self.taken_over()
            return
        if now_s > self._until and self.phase != Phase.HOLD:
            self.pause(f"{self.phase.value} not done in time")
            return
        if self.phase == Phase.TURN:
            state = self.robot.state()
            if int(state["yaw_kind"]) == YAW_HOLD and (
                abs(math.remainder(pose.yaw_rad - state["yaw_ref"], math.tau)) < TURN_DONE_RAD
            ):
                self._drive()
        elif self.phase == Phase.DRIVE:
            if mode == m.BalanceMode.DRIVE:
                self._steer()
            elif self.robot.yaw_rate_reference() != 0.0:
                self.robot.steer(0.0)  # the drive ended: hold the heading it has
            if mode == m.BalanceMode.BALANCE and abs(pose.speed_m_s) < STILL_M_S:
                self._arrived()
        elif self.phase == Phase.HOLD and now_s >= self._until:
            self._next_leg()

    def _fence(self) -> bool:
        """The fence stopped the robot (:mod:`sim_robot.fence`; the robot holds balance
        where it stopped): a return to the start if FENCE_ACTION asks for one, else a
        run under way pauses. True when the fence did so this tick."""
        events, returns = self.robot.fence_events()
        seen_events, seen_returns = self._fence_seen
        if events == seen_events:
            return False
        self._fence_seen = (events, returns)
        if returns > seen_returns and not (self.mode == m.BalanceMode.RTL and self.running):
            ok, why = self.rtl()
            if ok:
                self._say(m.Severity.WARNING, "return to launch: the fence's action")
            else:
                self._say(m.Severity.WARNING, f"return to launch refused: {why}")
        elif self.running:
            self.pause("the fence")
        return True

    def _steer(self) -> None:
        """The line tracker's tick: the yaw rate back onto the leg's line."""
        leg = self._leg
        assert leg is not None
        pose = self._pose
        errors = line_errors(self._from, (leg.north_m, leg.east_m), pose.north_m, pose.east_m)
        limit = math.radians(self.robot.params.trn_rate_deg_s)
        self.robot.steer(steer_rate(errors, self.robot.yaw_reference(), limit))

    def _arrived(self) -> None:
        leg = self._leg
        assert leg is not None
        pose = self._pose
        miss = math.hypot(leg.north_m - pose.north_m, leg.east_m - pose.east_m)
        if miss > self._accept() and 0 < self._tries < AIM_TRIES:
            self._aim()
            return
        if self.mode == m.BalanceMode.RTL:
            self.phase = Phase.IDLE
            self.mode = None
            self._say(m.Severity.INFO, f"back at the start (within {miss:.2f} m)")
            return
        if miss > self._accept():
            self._say(
                m.Severity.WARNING,
                f"item {leg.seq}: ended {miss:.2f} m from it, beyond {self._accept():g} m",
            )
        self._last = (leg.north_m, leg.east_m)
        server = self.missions.server
        server.reached(leg.seq)
        server.set_current(leg.seq + 1)
        self.phase = Phase.HOLD
        self._until = self._now + leg.hold_s
