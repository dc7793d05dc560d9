"""Seeded lockstep runs against a fence: a mission, the sticks, a drive or a goto towards
a circle about the start, judged on the plant's truth.

A trial (:func:`fence_trial`) boots the robot on the DC motors with sensor noise, gives
it a fence of ``radius_m`` about the start through the mission protocol's storage (as
an upload would), and then, from its seed: a bearing, a speed up to DRV_SPEED_MAX and
one of

- ``mission``: one waypoint on that bearing inside the fence but within FENCE_MARGIN of
  it (stored before the fence: an upload refuses it against a fence held; the edge
  stops the robot short of it), followed by the mission follower;
- ``sticks``: a turn to the bearing, then MANUAL_CONTROL at full forward stick
  (DRV_SPEED the speed) with up to 0.4 of the yaw stick, every tick, for the whole run;
- ``drive``: a turn to the bearing, then a drive at the speed without end, forwards or
  (half the time) backwards;
- ``goto``: a turn to the bearing, then a goto twice the radius ahead.

The follower is ticked after every control tick in every kind, as the real-time robot
does, so FENCE_ACTION 2 returns the robot to the start. What counts is the truth's
farthest distance from the fence's centre (:attr:`FenceTrial.past_fence_m`, negative
inside it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Final, Literal

import numpy as np

from protocol.params import from_values
from protocol.robot.mission import FENCE_CIRCLE, NAV_WAYPOINT
from protocol.services import MissionItem
from protocol.services.mission_items import (
    LOCAL_SCALE,
    MAV_FRAME_LOCAL_NED,
    MAV_MISSION_TYPE_FENCE,
    MAV_MISSION_TYPE_MISSION,
)
from sim_robot.errors import SettingError
from sim_robot.lockstep import Robot
from sim_robot.mission_runner import MissionRunner, pose_of
from sim_robot.missions import RobotMissions
from sim_robot.params import RobotParams

Kind = Literal["mission", "sticks", "drive", "goto"]
KINDS: Final[tuple[Kind, ...]] = ("mission", "sticks", "drive", "goto")
#: The fastest a trial asks for (m/s): DRV_SPEED_MAX's default.
TOP_SPEED_M_S: Final = 0.8
#: The slowest (m/s).
LOW_SPEED_M_S: Final = 0.2
#: How long a trial runs on after the time its motion takes to reach the fence (s).
TAIL_S: Final = 8.0


@dataclass(frozen=True)
class FenceTrial:
    """One trial's settings and outcome (metres, m/s, degrees)."""

    seed: int
    kind: Kind
    speed_m_s: float
    bearing_deg: float
    action: int
    radius_m: float
    max_radius_m: float
    """The truth's farthest distance from the start (the fence's centre)."""
    final_radius_m: float
    fence_events: int
    fell: bool

    @property
    def past_fence_m(self) -> float:
        """How far the truth went beyond the fence (negative: it stayed that far inside)."""
        return self.max_radius_m - self.radius_m


def trial_params(
    speed_m_s: float, action: int, overrides: dict[str, float] | None = None
) -> RobotParams:
    """The DC motors with sensor noise, DRV_SPEED the trial's speed, FENCE_ACTION."""
    values = {
        "MOT_MODEL": 1.0,
        "SIM_NOISE": 1.0,
        "DRV_SPEED": speed_m_s,
        "FENCE_ACTION": float(action),
    }
    values.update(overrides or {})
    return from_values(RobotParams, values)


def _item(command: int, north_m: float, east_m: float, param1: float = 0.0) -> MissionItem:
    return MissionItem(
        command,
        MAV_FRAME_LOCAL_NED,
        x=round(north_m * LOCAL_SCALE),
        y=round(east_m * LOCAL_SCALE),
        param1=param1,
    )


def fence_trial(
    seed: int,
    *,
    radius_m: float = 3.0,
    kind: Kind | None = None,
    action: int = 1,
    overrides: dict[str, float] | None = None,
    tail_s: float = TAIL_S,
) -> FenceTrial:
    """Run one trial (the module docstring); ``kind`` None: from the seed. It lasts the
    time its motion takes to reach the fence and ``tail_s`` after."""
    rng = np.random.default_rng(seed)
    chosen: Kind = KINDS[int(rng.integers(len(KINDS)))] if kind is None else kind
    speed = float(rng.uniform(LOW_SPEED_M_S, TOP_SPEED_M_S))
    bearing = float(rng.uniform(-180.0, 180.0))
    backwards = bool(rng.integers(2))
    yaw_stick = float(rng.uniform(-0.4, 0.4))
    params = trial_params(speed, action, overrides)
    robot = Robot(params, seed, start="balance")
    rate = params.loop_rate_hz
    robot.advance(max(1, round(params.kf_hold_s * rate)) + 1)
    if robot.release_time_s is None:
        raise SettingError("fence trial: the robot did not engage after the start-up hold")
    pose = [0.0, 0.0]
    missions = RobotMissions(
        lambda msg, peer: None,
        lambda: params,
        lambda: (pose[0], pose[1]),
        keep_fence=robot.set_fence,
    )
    heading = math.radians(bearing)  # yaw, left positive: the bearing's own sign
    if chosen == "mission":
        # Inside the fence but beyond the edge the margin makes: an upload refuses such a
        # point against the fence held, so the mission goes up before the fence, which
        # is not checked against the mission stored.
        far = radius_m - 0.5 * min(params.fence_margin_m, radius_m)
        missions.store(
            MAV_MISSION_TYPE_MISSION,
            [_item(NAV_WAYPOINT, far * math.cos(heading), -far * math.sin(heading))],
        )
    missions.store(MAV_MISSION_TYPE_FENCE, [_item(FENCE_CIRCLE, 0.0, 0.0, radius_m)])
    runner = MissionRunner(robot, missions)
    if chosen == "mission":
        _expect(runner.start(), chosen)
    else:
        _expect(robot.turn(bearing), chosen)
        robot.advance(round((abs(bearing) / params.trn_rate_deg_s + 1.5) * rate))
    if chosen == "drive":
        _expect(robot.drive(-speed if backwards else speed), chosen)
    elif chosen == "goto":
        _expect(robot.goto(2.0 * radius_m, speed), chosen)
    ticks = round((radius_m / speed + abs(bearing) / params.trn_rate_deg_s + tail_s) * rate)
    worst = 0.0
    final = 0.0
    for _ in range(ticks):
        if chosen == "sticks":
            robot.manual(1.0, yaw_stick)
        tel = robot.run(1)
        truth = tel["BALANCE_TRUTH"]
        final = math.hypot(float(truth["north"][0]), float(truth["east"][0]))
        worst = max(worst, final)
        state = tel["BALANCE_STATE"]
        now = pose_of(state, 0)
        pose[0], pose[1] = now.north_m, now.east_m
        runner.tick(now, int(state["time_usec"][0]) * 1e-6)
    events, _ = robot.fence_events()
    return FenceTrial(
        seed=seed,
        kind=chosen,
        speed_m_s=speed,
        bearing_deg=bearing,
        action=action,
        radius_m=radius_m,
        max_radius_m=worst,
        final_radius_m=final,
        fence_events=events,
        fell=robot.mode.name == "FALLEN",
    )


def _expect(reply: tuple[bool, str], what: str) -> None:
    ok, why = reply
    if not ok:
        raise SettingError(f"fence trial ({what}): command refused: {why}")


def describe_trials(trials: list[FenceTrial]) -> dict[str, Any]:
    """The figures of many trials: the worst distance past the fence (negative: the
    closest any came to it from inside), per kind and in all, and the falls."""
    out: dict[str, Any] = {"runs": len(trials)}
    for kind in (*KINDS, None):
        some = [t for t in trials if kind is None or t.kind == kind]
        if not some:
            continue
        worst = max(some, key=lambda t: t.past_fence_m)
        out[kind or "all"] = {
            "runs": len(some),
            "worst_past_fence_m": round(worst.past_fence_m, 4),
            "worst_seed": worst.seed,
            "falls": sum(t.fell for t in some),
            "without_event": sum(t.fence_events == 0 for t in some),
        }
    return out
