"""The paper's figures as lockstep scenarios.

``fig11``..``fig14`` are the paper's simulations: ideal actuators, no sensor noise,
Table IV gains. ``fig15``..``fig18`` are its experiments, on the DC motors of design
notes section 3 with sensor noise. ``sysid`` is beyond the paper: balancing on the DC
motors with sensor noise while the SYSID mode's chirp (the ``SID_`` parameters) excites
one reference, for identification; it lasts the chirp and :data:`SYSID_TAIL_S` after.
``square`` and ``figure8`` are paths in the plane: the mission follower
(:mod:`sim_robot.mission_runner`, the real-time robot's MISSION mode) drives a 2 m square
and a figure of eight of two 1 m circles (:data:`FIGURE8_POINTS` points each) at
0.5 m/s on the DC motors with sensor noise.

Time line of every scenario: the robot boots on its stand at ``theta0`` with the balance
command given (``start="balance"``), is held for KF_HOLD s (the start-up hold: the filter
converges, the gyro bias is averaged), then released. **The scenario's t = 0 is that
release, when the motors engage**: the scenario's command (pitch reference, position
reference) is given then, a push comes ``push_at_s`` later, ``duration_s`` counts from it,
and the metrics measure settling from it. The telemetry's ``time_usec`` still counts
from boot (the hold is in the log).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass, field, fields, replace
from types import MappingProxyType
from typing import Any, Literal

from protocol.log.table import Telemetry
from protocol.messages import Message, MissionItemReached
from protocol.params import from_values, to_values
from protocol.robot.mission import NAV_WAYPOINT
from protocol.services import MissionItem
from protocol.services.mission_items import (
    LOCAL_SCALE,
    MAV_FRAME_LOCAL_NED,
    MAV_MISSION_TYPE_MISSION,
    item_int_message,
)
from sim_robot.errors import SettingError, UnknownScenarioError
from sim_robot.layout import concat_telemetry
from sim_robot.lockstep import Robot
from sim_robot.mission_runner import MissionRunner, pose_of
from sim_robot.missions import RobotMissions
from sim_robot.modes import describe_sysid
from sim_robot.params import RobotParams

Actuators = Literal["ideal", "realistic"]

#: How long a ``sysid`` run goes on after its chirp (s), unless a duration is given.
SYSID_TAIL_S = 1.0
#: Waypoints on each circle of ``figure8``.
FIGURE8_POINTS = 12


def square_path(side_m: float) -> tuple[tuple[float, float], ...]:
    """A square of ``side_m`` ahead and to the right, back to the start (north, east)."""
    return ((side_m, 0.0), (side_m, side_m), (0.0, side_m), (0.0, 0.0))


def figure8_path(
    radius_m: float, points: int = FIGURE8_POINTS
) -> tuple[tuple[float, float], ...]:
    """Two circles of ``radius_m`` that touch at the start, where the robot faces north
    along both: the first round to the right (east), the second to the left, each of
    ``points`` waypoints (north, east), ending at the start."""
    out: list[tuple[float, float]] = []
    for side in (1.0, -1.0):
        for k in range(1, points + 1):
            phi = 2.0 * math.pi * k / points
            out.append((radius_m * math.sin(phi), side * radius_m * (1.0 - math.cos(phi))))
    out[points - 1] = (0.0, 0.0)
    out[-1] = (0.0, 0.0)
    return tuple(out)



@dataclass(frozen=True)
class ScenarioSettings:
    """What a scenario does. Angles in degrees, positions in metres, times in seconds
    from the release (the end of the start-up hold)."""

    actuators: Actuators
    noise: bool
    duration_s: float
    theta0_deg: float = 0.0
    x_ref: float | None = None
    """Position reference given at release (None: hold where released)."""
    shaped: bool = False
    """Reach x_ref along the speed/acceleration-limited profile (else a step)."""
    pitch_ref_deg: float | None = None
    """Pitch reference with the position loop off (the paper's theta_ref mode)."""
    push_force_n: float = 0.0
    push_duration_s: float = 0.0
    push_at_s: float = 0.0
    overrides: Mapping[str, float] = field(default_factory=lambda: MappingProxyType({}))
    """Parameter overrides of the scenario itself (MAVLink names)."""
    sysid: bool = False
    """Start the SYSID chirp (the SID_ parameters) at release; the duration follows it."""
    path: tuple[tuple[float, float], ...] = ()
    """Waypoints (north, east m from the start, facing north) the mission follower
    drives through in order from the release, at DRV_SPEED (or the scenario's own)."""


@dataclass(frozen=True)
class Scenario:
    """A named scenario: the paper's figure it reproduces and its settings."""

    name: str
    description: str
    settings: ScenarioSettings


SCENARIOS: Mapping[str, Scenario] = MappingProxyType(
    {
        s.name: s
        for s in (
            Scenario(
                "fig11",
                "equilibrium from a small tilt, theta0 = 5 deg (ideal actuators, no noise)",
                ScenarioSettings("ideal", False, 10.0, theta0_deg=5.0),
            ),
            Scenario(
                "fig12",
                "equilibrium from a large tilt, theta0 = 25 deg (ideal actuators, no noise)",
                ScenarioSettings("ideal", False, 25.0, theta0_deg=25.0),
            ),
            Scenario(
                "fig13",
                "pitch reference theta_ref = 5 deg, position loop off (ideal actuators, no noise)",
                ScenarioSettings("ideal", False, 5.0, pitch_ref_deg=5.0),
            ),
            Scenario(
                "fig14",
                "move to x_ref = 2 m, a step (ideal actuators, no noise)",
                ScenarioSettings("ideal", False, 40.0, x_ref=2.0),
            ),
            Scenario(
                "fig15",
                "equilibrium for 60 s (DC motors, sensor noise)",
                ScenarioSettings("realistic", True, 60.0),
            ),
            Scenario(
                "fig16",
                "a sharp push (250 N for 10 ms at the top of the body), position loop off"
                " (DC motors, sensor noise)",
                ScenarioSettings(
                    "realistic",
                    True,
                    8.0,
                    pitch_ref_deg=0.0,
                    push_force_n=250.0,
                    push_duration_s=0.01,
                    push_at_s=2.0,
                    # A push at the centre of mass mostly rolls the robot away; at the top of
                    # the 0.6 m body it tilts it.
                    overrides=MappingProxyType({"SIM_PUSH_H": 0.6}),
                ),
            ),
            Scenario(
                "fig17",
                "move forward to x_ref = 0.8 m, shaped reference (DC motors, sensor noise)",
                ScenarioSettings("realistic", True, 15.0, x_ref=0.8, shaped=True),
            ),
            Scenario(
                "fig18",
                "move back to x_ref = -0.4 m, shaped reference (DC motors, sensor noise)",
                ScenarioSettings("realistic", True, 15.0, x_ref=-0.4, shaped=True),
            ),
            Scenario(
                "sysid",
                "balancing with the SYSID chirp on a reference (SID_ parameters: 2 deg of"
                " pitch, 0.2 .. 8 Hz over 40 s; DC motors, sensor noise)",
                ScenarioSettings("realistic", True, 45.0, sysid=True),
            ),
            Scenario(
                "square",
                "a 2 m square through the mission follower at 0.5 m/s (DC motors, sensor"
                " noise)",
                ScenarioSettings(
                    "realistic",
                    True,
                    45.0,
                    path=square_path(2.0),
                    overrides=MappingProxyType({"DRV_SPEED": 0.5}),
                ),
            ),
            Scenario(
                "figure8",
                "a figure of eight of two 1 m circles through the mission follower at"
                " 0.5 m/s (DC motors, sensor noise)",
                ScenarioSettings(
                    "realistic",
                    True,
                    90.0,
                    path=figure8_path(1.0),
                    overrides=MappingProxyType({"DRV_SPEED": 0.5}),
                ),
            ),
        )
    }
)
"""The scenarios by name (read-only)."""


@dataclass(frozen=True)
class ScenarioRun:
    """A finished scenario run."""

    scenario: Scenario
    settings: ScenarioSettings
    """The settings in force (the scenario's, with the caller's overrides)."""
    params: RobotParams
    telemetry: Telemetry
    events: list[tuple[int, int, str]]
    """(time_usec since boot, MAV_SEVERITY, text)."""
    seed: int
    release_time_s: float
    """When the motors engaged (s since boot): the scenario's t = 0."""
    mission: tuple[tuple[int, Message], ...] = ()
    """A path's mission as the real-time robot's on-board log holds it, (time_usec since
    boot, message): its items (MISSION_ITEM_INT) when it starts, MISSION_CURRENT at each
    change of the current item, MISSION_ITEM_REACHED."""


def overrides_in_force(settings: ScenarioSettings, params: RobotParams) -> dict[str, float]:
    """The parameters of a run that differ from its scenario's own (MAVLink name -> value),
    actuators and noise aside (the settings' description names those)."""
    own = to_values(scenario_params(settings, {}))
    return {
        name: value
        for name, value in to_values(params).items()
        if value != own[name] and name not in ("MOT_MODEL", "SIM_NOISE")
    }


def describe_settings(
    settings: ScenarioSettings, params: RobotParams, seed: int, swept: Collection[str] = ()
) -> str:
    """What a run did, in one line of ``; ``-separated groups: the command and start, the
    actuators, noise, duration and seed, the parameters set beyond the scenario's own.
    Settings named in ``swept`` (``theta0``, ``x_ref``) are said to vary instead."""
    what: list[str] = []
    kind = "shaped" if settings.shaped else "a step"
    if settings.sysid:
        what.append(describe_sysid(params).removeprefix("sysid: "))
    elif settings.path:
        what.append(f"a path of {len(settings.path)} waypoints at {params.drv_speed_m_s:g} m/s")
    elif "x_ref" in swept:
        what.append(f"x_ref swept ({kind})")
    elif settings.pitch_ref_deg is not None:
        what.append(f"theta_ref = {settings.pitch_ref_deg:g} deg, position loop off")
    elif settings.x_ref is not None:
        what.append(f"x_ref = {settings.x_ref:g} m ({kind})")
    else:
        what.append("hold position")
    if "theta0" in swept:
        what.append("theta0 swept")
    elif settings.theta0_deg != 0.0:
        what.append(f"from theta0 = {settings.theta0_deg:g} deg")
    if settings.push_duration_s > 0.0:
        what.append(
            f"push {settings.push_force_n:g} N for {settings.push_duration_s * 1e3:g} ms"
            f" at {settings.push_at_s:g} s"
        )
    how = ["DC motors" if params.mot_model else "ideal actuators"]
    how.append(f"sensor noise, seed {seed}" if params.sim_noise else "no noise")
    how.append(f"{settings.duration_s:g} s")
    groups = [", ".join(what), ", ".join(how)]
    extra = overrides_in_force(settings, params)
    if extra:
        groups.append(", ".join(f"{name}={value:g}" for name, value in extra.items()))
    return "; ".join(groups)


def settings_dict(settings: ScenarioSettings) -> dict[str, Any]:
    """The settings as JSON values (the scenario's own parameter overrides as a dict)."""
    out = {f.name: getattr(settings, f.name) for f in fields(settings)}
    out["overrides"] = dict(settings.overrides)
    out["path"] = [list(p) for p in settings.path]
    return out


def get_scenario(name: str) -> Scenario:
    """The scenario called ``name``, or UnknownScenarioError listing the valid names."""
    try:
        return SCENARIOS[name]
    except KeyError:
        raise UnknownScenarioError(
            f"unknown scenario {name!r}; valid names: {', '.join(SCENARIOS)}"
        ) from None


def override_settings(
    base: ScenarioSettings,
    theta0_deg: float | None,
    x_ref: float | None,
    pitch_ref_deg: float | None,
    duration: float | None,
    actuators: str | None,
) -> ScenarioSettings:
    """``base`` with the caller's changes (None keeps a setting), validated (SettingError).
    A position reference replaces a pitch reference and the other way round."""
    if x_ref is not None and pitch_ref_deg is not None:
        raise SettingError("give either a position reference or a pitch reference, not both")
    s = base
    if actuators is not None:
        if actuators not in ("ideal", "realistic"):
            raise SettingError(f"actuators must be 'ideal' or 'realistic', not {actuators!r}")
        s = replace(s, actuators=actuators)  # type: ignore[arg-type]
    if theta0_deg is not None:
        if not (math.isfinite(theta0_deg) and abs(theta0_deg) < 89.0):
            raise SettingError(f"theta0 {theta0_deg!r} deg must be finite and within -89 .. 89")
        s = replace(s, theta0_deg=theta0_deg)
    if x_ref is not None:
        if not math.isfinite(x_ref):
            raise SettingError(f"x_ref {x_ref!r} m is not a finite number")
        s = replace(s, x_ref=x_ref, pitch_ref_deg=None)
    if pitch_ref_deg is not None:
        if not math.isfinite(pitch_ref_deg):
            raise SettingError(f"pitch_ref {pitch_ref_deg!r} deg is not a finite number")
        s = replace(s, pitch_ref_deg=pitch_ref_deg, x_ref=None)
    if duration is not None:
        if not (math.isfinite(duration) and 0.0 < duration <= 3600.0):
            raise SettingError(f"duration {duration!r} s must be within 0 .. 3600")
        s = replace(s, duration_s=duration)
    return s


def scenario_params(settings: ScenarioSettings, overrides: Mapping[str, float]) -> RobotParams:
    """The parameters of a scenario run: defaults, the scenario's own overrides, its
    actuators and noise, then the caller's overrides (which win). Raises ParamError."""
    values: dict[str, float] = dict(settings.overrides)
    values["MOT_MODEL"] = 1.0 if settings.actuators == "realistic" else 0.0
    values["SIM_NOISE"] = 1.0 if settings.noise else 0.0
    values.update({k.upper(): v for k, v in overrides.items()})
    return from_values(RobotParams, values)


def chirp_duration(settings: ScenarioSettings, params: RobotParams) -> ScenarioSettings:
    """A ``sysid`` run's settings with the duration its chirp (``params``' SID_ values)
    takes and :data:`SYSID_TAIL_S` after; other settings as they are."""
    if not settings.sysid:
        return settings
    chirp_s = params.sid_t_fade_in_s + params.sid_t_rec_s + params.sid_t_fade_out_s
    return replace(settings, duration_s=chirp_s + SYSID_TAIL_S)


def run_plan(settings: ScenarioSettings, params: RobotParams) -> tuple[int, int, int]:
    """A run's tick counts: (hold, total, push). ``hold`` ticks from boot cover the
    start-up hold (the release happens in its last tick; the scenario's command follows
    at the next one); ``total`` ticks of the scenario follow; the push, if any, comes
    ``push`` ticks into them (-1: none)."""
    rate = params.loop_rate_hz
    hold = max(1, round(params.kf_hold_s * rate))
    total = round(settings.duration_s * rate)
    push = round(settings.push_at_s * rate) if settings.push_duration_s > 0.0 else -1
    return hold, total, push


#: How much simulated time a run goes between its progress reports (s).
PROGRESS_BLOCK_S = 20.0


def run_scenario(
    name: str,
    *,
    overrides: Mapping[str, float] | None = None,
    theta0_deg: float | None = None,
    x_ref: float | None = None,
    pitch_ref_deg: float | None = None,
    duration: float | None = None,
    actuators: str | None = None,
    seed: int = 0,
    progress: Callable[[int, int], None] | None = None,
) -> ScenarioRun:
    """Run scenario ``name`` in lockstep, as fast as the machine allows.

    Keyword arguments override the scenario's settings: ``overrides`` (MAVLink parameter
    name -> value, validated: ParamError with the range), ``theta0_deg``, ``x_ref`` (m),
    ``pitch_ref_deg`` (position loop off), ``duration`` (s after the release),
    ``actuators`` ("ideal" or "realistic"), ``seed`` (noise). ``progress(done, total)``
    is told the ticks run after each block of :data:`PROGRESS_BLOCK_S` simulated seconds
    (the run is the same, bit for bit, in blocks or not).

    Raises UnknownScenarioError (listing the valid names), SettingError, ParamError.
    """
    scenario = get_scenario(name)
    settings = override_settings(
        scenario.settings, theta0_deg, x_ref, pitch_ref_deg, duration, actuators
    )
    params = scenario_params(settings, overrides or {})
    if duration is None:
        settings = chirp_duration(settings, params)
    return run_settings(scenario, settings, params, seed, progress)


def run_settings(
    scenario: Scenario,
    settings: ScenarioSettings,
    params: RobotParams,
    seed: int,
    progress: Callable[[int, int], None] | None = None,
) -> ScenarioRun:
    """Run ``scenario`` with ``settings`` and ``params`` as they are (:func:`run_scenario`
    after its checks; a sweep's cell). Raises SettingError."""
    name = scenario.name
    robot = Robot(params, seed, theta0_rad=math.radians(settings.theta0_deg), start="balance")

    parts: list[Telemetry] = []
    hold_ticks, total, push_tick = run_plan(settings, params)
    parts.append(robot.run(hold_ticks))
    release = robot.release_time_s
    if release is None:
        raise SettingError(f"{name}: the robot did not engage after the start-up hold")
    if settings.sysid:
        _expect(robot.sysid(), name)
    elif settings.pitch_ref_deg is not None:
        _expect(robot.pitch(settings.pitch_ref_deg), name)
    elif settings.x_ref is not None:
        _expect(robot.goto(settings.x_ref, step=not settings.shaped), name)
    block = total if progress is None else max(1, round(PROGRESS_BLOCK_S * params.loop_rate_hz))
    said: list[tuple[int, int, str]] = []
    mission: list[tuple[int, Message]] = []
    if settings.path:
        followed, said, mission = _follow(robot, params, settings.path, total, name)
        parts.append(followed)
        if progress is not None:
            progress(total, total)
        total = 0
    done = 0

    def run_to(tick: int) -> None:
        nonlocal done
        while done < tick:
            n = min(block, tick - done)
            parts.append(robot.run(n))
            done += n
            if progress is not None:
                progress(done, total)

    if 0 <= push_tick < total:
        run_to(push_tick)
        _expect(robot.push(settings.push_force_n, settings.push_duration_s), name)
    run_to(total)
    telemetry = concat_telemetry(parts)
    return ScenarioRun(
        scenario=scenario,
        settings=settings,
        params=params,
        telemetry=telemetry,
        events=sorted(robot.pop_timed_events() + said, key=lambda ev: ev[0]),
        seed=seed,
        release_time_s=release,
        mission=tuple(mission),
    )


def _follow(
    robot: Robot,
    params: RobotParams,
    path: tuple[tuple[float, float], ...],
    ticks: int,
    name: str,
) -> tuple[Telemetry, list[tuple[int, int, str]], list[tuple[int, Message]]]:
    """``ticks`` ticks of ``robot`` running ``path`` as its mission, with the follower the
    real-time robot's MISSION mode runs, ticked after every control tick; with what the
    follower said (time_usec, MAV_SEVERITY, text), as STATUSTEXT would carry it, and the
    mission's messages (:attr:`ScenarioRun.mission`)."""
    pose = [0.0, 0.0]
    sent: list[tuple[int, Message]] = []

    def send(msg: Message, peer: object) -> None:
        if isinstance(msg, MissionItemReached):
            sent.append((robot.time_usec, msg))

    missions = RobotMissions(send, lambda: params, lambda: (pose[0], pose[1]))
    items = [
        MissionItem(
            NAV_WAYPOINT,
            MAV_FRAME_LOCAL_NED,
            x=round(n * LOCAL_SCALE),
            y=round(e * LOCAL_SCALE),
        )
        for n, e in path
    ]
    missions.store(MAV_MISSION_TYPE_MISSION, items)
    said: list[tuple[int, int, str]] = []
    runner = MissionRunner(
        robot, missions, say=lambda severity, text: said.append((robot.time_usec, severity, text))
    )
    _expect(runner.start(), name)
    server = missions.server
    sent.extend(
        (robot.time_usec, item_int_message(item, seq, MAV_MISSION_TYPE_MISSION, 0, 0))
        for seq, item in enumerate(server.mission)
    )
    sent.append((robot.time_usec, server.current_message()))
    current = server.current
    parts: list[Telemetry] = []
    for _ in range(ticks):
        tel = robot.run(1)
        state = tel["BALANCE_STATE"]
        now = pose_of(state, 0)
        pose[0], pose[1] = now.north_m, now.east_m
        runner.tick(now, int(state["time_usec"][0]) * 1e-6)
        runner.stamp(state)
        if server.current != current:
            current = server.current
            sent.append((robot.time_usec, server.current_message()))
        parts.append(tel)
    return concat_telemetry(parts), said, sent


def _expect(reply: tuple[bool, str], name: str) -> None:
    ok, why = reply
    if not ok:
        raise SettingError(f"{name}: command refused: {why}")
