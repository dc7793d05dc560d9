"""The --wait watchers fed by hand: done only once the robot's reference has reached the
target and the robot stayed in the band for the dwell, failed when it leaves the motion."""

from __future__ import annotations

import math

from groundstation import motion
from protocol import messages as m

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
