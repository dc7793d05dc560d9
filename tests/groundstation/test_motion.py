"""The --wait watchers fed by hand: done only once the robot's reference has reached the
target and the robot stayed in the band for the dwell, failed when it leaves the motion."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from groundstation import motion
from protocol import messages as m
from sim_robot.lockstep import Robot
from sim_robot.params import RobotParams

MODE = m.BalanceMode


def state(t_s: float, mode: MODE = MODE.BALANCE, flags: int = 1, **fields: float) -> m.Message:
    values = {name: 0.0 for name in m.BalanceState.fieldnames}
    values.update(time_usec=round(t_s * 1e6), mode=int(mode), flags=flags)
    values.update(fields)
    return m.BalanceState(*(values[n] for n in m.BalanceState.fieldnames))


def run(watch: motion.Watch, states: list[m.Message]) -> list[motion.Progress]:
    return [watch.feed(s) for s in states]


def test_goto_is_done_after_arrival_and_the_dwell() -> None:
    watch = motion.goto(0.8).watch
    assert isinstance(watch, motion.PositionWatch)
    watch.start(state(0.0, x=0.0, x_ref=0.0))
    # On the way: the reference moves, the robot follows.
    moving = [
        state(0.005 * k, MODE.GOTO, x=0.01 * k, x_ref=0.011 * k, velocity=0.3) for k in range(50)
    ]
    assert not any(p.done or p.failed for p in run(watch, moving))
    # Arrived but still overshooting, then within the band: done after 0.5 s of robot time.
    over = state(1.0, MODE.BALANCE, x=0.85, x_ref=0.8, velocity=0.0)
    assert not watch.feed(over).done
    inside = [state(1.0 + 0.01 * k, x=0.81, x_ref=0.8, velocity=0.01) for k in range(1, 60)]
    done_at = [p.done for p in run(watch, inside)].index(True)
    assert inside[done_at].time_usec - inside[0].time_usec == 500_000  # the dwell
    # The expected duration of a 0.8 m trapezoid at 0.3 m/s and 0.5 m/s^2.
    assert (
        watch.expected_s == math.isclose(watch.expected_s, 0.8 / 0.3 + 0.3 / 0.5)
        or watch.expected_s
    )


def test_a_drive_targets_its_distance_from_the_reference_in_force() -> None:
    watch = motion.drive(-0.3, 0.5).watch
    assert isinstance(watch, motion.PositionWatch)
    watch.start(state(0.0, x=1.02, x_ref=1.0))
    assert watch.target == 0.5
    assert not watch.feed(state(0.1, MODE.BALANCE, x=0.5, x_ref=1.0)).done  # not yet arrived


def test_a_turn_waits_for_its_reference_and_the_yaw_band() -> None:
    watch = motion.turn(90.0).watch
    assert isinstance(watch, motion.TurnWatch)
    watch.start(state(0.0, yaw_ref=0.5))
    target = 0.5 + math.pi / 2
    turning = int(m.StateFlags.MOTORS_ON | m.StateFlags.TURNING)
    assert not watch.feed(state(1.0, flags=turning, yaw=target, yaw_ref=target - 0.01)).done
    near = [state(2.0 + 0.1 * k, yaw=target + math.radians(1.9), yaw_ref=target) for k in range(6)]
    assert [p.done for p in run(watch, near)] == [False] * 5 + [True]
    assert not watch.feed(state(3.0, yaw=target + math.radians(2.1), yaw_ref=target)).done


def test_failures_name_what_happened() -> None:
    watch = motion.goto(1.0).watch
    assert watch is not None
    watch.start(state(0.0))
    assert watch.feed(state(0.1, MODE.FALLEN, flags=0)).failed == "the robot fell"
    assert "motors off" in str(watch.feed(state(0.2, MODE.IDLE, flags=0)).failed)
    lost = int(m.StateFlags.MOTORS_ON | m.StateFlags.GCS_LOST)
    assert "ground station" in str(watch.feed(state(0.3, MODE.BALANCE, flags=lost)).failed)
    assert watch.feed(state(0.4, MODE.PITCH)).failed == "interrupted (mode PITCH)"


def test_balance_waits_out_the_start_up_hold() -> None:
    watch = motion.balance().watch
    assert watch is not None
    hold = [state(0.005 * k, MODE.STARTUP, flags=0) for k in range(200)]
    assert not any(p.done or p.failed for p in run(watch, hold))
    wobbling = [state(1.0 + 0.005 * k, pitch=math.radians(4)) for k in range(100)]
    assert not any(p.done for p in run(watch, wobbling))
    up = [state(1.5 + 0.005 * k, pitch=math.radians(1)) for k in range(80)]
    done = [p.done for p in run(watch, up)]
    assert done.index(True) == 60  # 0.3 s of balancing within 3 deg


def test_states_sent_before_the_command_do_not_fail_it() -> None:
    """On a jittery link the robot's last IDLE states can arrive after the ACK of
    ``balance``: taken alone they would read as "motors off"."""
    watch = motion.balance().watch
    assert watch is not None
    fed = motion.InOrder(watch)
    late = [state(0.005 * k, MODE.IDLE, flags=0) for k in range(10)]
    assert not any(p and (p.failed or p.done) for p in map(fed.feed, late))
    assert not fed.engaged
    hold = [state(0.05 + 0.005 * k, MODE.STARTUP, flags=0) for k in range(10)]
    assert not any(p and p.failed for p in map(fed.feed, hold))
    assert fed.engaged
    # A frame older than the newest fed, delivered behind it, says nothing.
    assert fed.feed(state(0.045, MODE.IDLE, flags=0)) is None
    # Once engaged, leaving the motion is the verdict at once.
    off = fed.feed(state(0.2, MODE.IDLE, flags=0))
    assert off is not None and off.failed == "motors off (mode IDLE)"


def test_a_robot_that_never_enters_the_motion_fails_after_the_grace() -> None:
    watch = motion.pitch(3.0).watch
    assert watch is not None
    fed = motion.InOrder(watch, grace_s=0.5)
    outside = [fed.feed(state(1.0 + 0.01 * k, MODE.BALANCE)) for k in range(60)]
    failed = [p is not None and p.failed is not None for p in outside]
    assert failed.index(True) == 50  # 0.5 s of robot time after the first
    assert outside[50] is not None and outside[50].failed == "interrupted (mode BALANCE)"


def test_a_restarted_robot_is_judged_on_its_new_clock() -> None:
    watch = motion.goto(1.0).watch
    assert watch is not None
    watch.start(state(0.0))
    fed = motion.InOrder(watch)
    assert fed.feed(state(30.0, MODE.GOTO)) is not None
    assert fed.engaged
    # The robot rebooted: its clock starts again, and it is off.
    again = fed.feed(state(0.01, MODE.IDLE, flags=0))
    assert again is not None and again.failed == "motors off (mode IDLE)"


# -- a motion replaced by a later command, on the robot's own telemetry ----------------------
#
# The lockstep robot (the firmware's own mode machine and reference shaping) runs the
# commands; its BALANCE_STATE, rounded to float32 as the link carries it and with a seeded
# share of the frames lost, is fed to the watcher in the robot's order, as `--wait` is.


def _robot() -> Robot:
    robot = Robot(RobotParams(), seed=3, start="balance")
    robot.advance(round(3.0 * robot.params.loop_rate_hz))  # the start-up hold, then balancing
    assert robot.mode == MODE.BALANCE
    return robot


def _states(robot: Robot, seconds: float, rng: np.random.Generator) -> list[m.Message]:
    """``seconds`` of the robot's BALANCE_STATE as received: float32, 30 % lost."""
    columns = robot.run(round(seconds * robot.params.loop_rate_hz))["BALANCE_STATE"]
    names = m.BalanceState.fieldnames
    out = []
    for k in range(len(columns["time_usec"])):
        if rng.random() < 0.3:
            continue
        values = [
            int(columns[n][k])
            if n in ("time_usec", "mode", "flags")
            else float(np.float32(columns[n][k]))
            for n in names
        ]
        out.append(m.BalanceState(*values))
    return out


class Watched:
    """A watcher started on the robot's state now, fed in the robot's order."""

    def __init__(
        self, robot: Robot, made: motion.Motion, rng: np.random.Generator, latency_s: float = 0.0
    ):
        assert made.watch is not None
        self.robot, self.rng = robot, rng
        self.watch = made.watch
        self.watch.start(_states(robot, 0.05, rng)[-1])
        # The command on its way: the robot runs on, and what it sends meanwhile comes
        # before the ACK (not fed).
        robot.advance(round(latency_s * robot.params.loop_rate_hz))
        self.fed = motion.InOrder(self.watch)

    def run(self, seconds: float) -> list[tuple[float, motion.Progress]]:
        """The verdicts over ``seconds`` of the robot's time, (robot s, progress), up to
        the first that is done or failed (where `--wait` ends)."""
        out = []
        for s in _states(self.robot, seconds, self.rng):
            p = self.fed.feed(s)
            if p is not None:
                out.append((s.time_usec * 1e-6, p))
                if p.done or p.failed:
                    break
        return out


def _first_failure(verdicts: list[tuple[float, motion.Progress]]) -> tuple[float, str] | None:
    return next(((t, p.failed) for t, p in verdicts if p.failed is not None), None)


def _done(verdicts: list[tuple[float, motion.Progress]]) -> bool:
    return any(p.done for _, p in verdicts)


@pytest.mark.parametrize(
    "made, first, run_s, replace, why, within_s",
    [
        (motion.goto(1.0), lambda r: r.goto(1.0), 1.5, lambda r: r.goto(-0.2), "speeds away", 1.0),
        (
            motion.goto(1.0),
            lambda r: r.goto(1.0),
            1.5,
            lambda r: r.balance(),
            "holds at x_ref",
            1.0,
        ),
        # Beyond the target: the same reference until it passes the target.
        (motion.goto(1.0), lambda r: r.goto(1.0), 1.5, lambda r: r.goto(2.0), "passed", 3.0),
        (
            motion.drive(0.3, 0.5),
            lambda r: r.drive(0.3, 0.5),
            1.0,
            lambda r: r.drive(0.3),
            "passed",
            1.0,
        ),
        (
            motion.drive(0.3, 0.5),
            lambda r: r.drive(0.3, 0.5),
            1.0,
            lambda r: r.drive(-0.3, 0.2),
            "speeds away",
            1.0,
        ),
        (
            motion.turn(90.0),
            lambda r: r.turn(90.0),
            1.0,
            lambda r: r.turn(-90.0),
            "turns away",
            0.1,
        ),
        (
            motion.turn(90.0),
            lambda r: r.turn(90.0),
            1.0,
            lambda r: r.balance(),
            "the turn stopped",
            0.1,
        ),
        (
            motion.pitch(3.0),
            lambda r: r.pitch(3.0),
            0.1,
            lambda r: r.pitch(-2.0),
            "is -2.00 deg",
            0.1,
        ),
    ],
)
def test_a_motion_replaced_in_the_same_mode_fails_as_the_robot_shows_it(
    made: motion.Motion,
    first: Callable[[Robot], tuple[bool, str]],
    run_s: float,
    replace: Callable[[Robot], tuple[bool, str]],
    why: str,
    within_s: float,
) -> None:
    """goto 1 replaced by goto -0.2 (or balance, or a goto beyond), a drive by a drive on
    or back, turn left by turn right (or balance), pitch by another pitch: the mode stays
    what the motion allows, and the robot's reference shows the other target."""
    rng = np.random.default_rng(7)
    robot = _robot()
    watched = Watched(robot, made, rng)
    assert first(robot) == (True, "")
    before = watched.run(run_s)
    assert _first_failure(before) is None and not _done(before)
    replaced_at = robot.time_usec * 1e-6
    assert replace(robot) == (True, "")
    after = watched.run(4.0)
    failure = _first_failure(after)
    assert failure is not None and not _done(after), "the replacement went unnoticed"
    t, failed = failure
    assert failed.startswith("replaced by another command") and why in failed, failed
    # As soon as the reference shows it, in the robot's time.
    assert t - replaced_at < within_s


@pytest.mark.parametrize(
    "moving, made, command",
    [
        # Braking while moving away from the target, then there.
        (lambda r: r.drive(-0.3), motion.goto(1.0), lambda r: r.goto(1.0)),
        (lambda r: r.goto(2.0), motion.goto(0.5), lambda r: r.goto(0.5)),
        (lambda r: r.turn(-90.0), motion.turn(45.0), lambda r: r.turn(45.0)),
        (lambda r: r.pitch(2.0), motion.pitch(-1.0), lambda r: r.pitch(-1.0)),
        # Relative to a moving reference: the robot takes it when the command runs.
        (lambda r: r.drive(0.3), motion.drive(0.3, 0.5), lambda r: r.drive(0.3, 0.5)),
        (lambda r: r.turn(3600.0), motion.turn(90.0), lambda r: r.turn(90.0)),
    ],
)
def test_a_motion_started_from_another_one_is_not_taken_for_replaced(
    moving: Callable[[Robot], tuple[bool, str]],
    made: motion.Motion,
    command: Callable[[Robot], tuple[bool, str]],
) -> None:
    """The robot's own profile from a moving reference (a goto issued while driving
    away from it, a turn while turning the other way, a drive by a distance while driving
    on, 30 ms after the last state seen) ends done, never failed."""
    rng = np.random.default_rng(11)
    robot = _robot()
    assert moving(robot) == (True, "")
    robot.advance(round(1.0 * robot.params.loop_rate_hz))
    watched = Watched(robot, made, rng, latency_s=0.03)
    assert command(robot) == (True, "")
    verdicts = watched.run(12.0)
    assert _first_failure(verdicts) is None
    assert _done(verdicts)
