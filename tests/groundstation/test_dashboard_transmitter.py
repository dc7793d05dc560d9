"""The remote's transmitter over a real UDP socket: what a robot's endpoint receives is
MANUAL_CONTROL carrying the remote's sticks, streamed, centred by the dead-man never
before HOLD_S after the last key, and centred several times when it closes.

The dead-man's lower bound is exact (the transmitter's own log of what it sent, in its
own clock); the upper bounds are loose on purpose: they catch a dead-man that never
fires, not a slow machine.
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest

from groundstation.dashboard.remote import DEFAULT_STEP, HOLD_S, STEPS, Key, Remote, Sticks
from groundstation.dashboard.transmitter import CLOSE_REPEATS, Transmitter
from protocol import messages as m
from protocol.endpoint import Endpoint
from protocol.links import open_link


class RobotEnd:
    """A robot's endpoint on loopback: it keeps every MANUAL_CONTROL it receives."""

    def __init__(self) -> None:
        self.endpoint = Endpoint(open_link("udpin:127.0.0.1:0"), m.ROBOT_SYSID, m.ROBOT_COMPID)
        self.port = int(self.endpoint.link.url.rpartition(":")[2])
        self.received: list[tuple[float, m.Message]] = []

    def collect(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            for _, msg in self.endpoint.poll(0.01):
                if isinstance(msg, m.ManualControl):
                    self.received.append((time.monotonic(), msg))

    def close(self) -> None:
        self.endpoint.link.close()


@pytest.fixture
def robot() -> Iterator[RobotEnd]:
    r = RobotEnd()
    yield r
    r.close()


def ground_sender(port: int) -> Endpoint:
    return Endpoint(open_link(f"udpout:127.0.0.1:{port}"), m.GCS_SYSID, m.GCS_COMPID)


def test_sticks_go_out_as_manual_control_and_the_dead_man_centres_them(robot: RobotEnd) -> None:
    ground = ground_sender(robot.port)
    tx = Transmitter(Remote(0.3, 45.0), ground.send)
    try:
        robot.collect(0.3)
        assert robot.received, "no stream while the sticks are centred"
        assert all((msg.x, msg.r) == (0, 0) for _, msg in robot.received)
        robot.received.clear()
        for _ in range(10):  # a held key, repeating
            tx.press(Key.FORWARD)
            robot.collect(1 / 30)
        tx.press(Key.LEFT)
        last_key = tx.last_key
        assert last_key is not None
        robot.collect(HOLD_S + 1.0)
    finally:
        tx.close()
        robot.collect(0.2)
        ground.link.close()
    half = round(STEPS[DEFAULT_STEP] * 1000)
    values = [(msg.target, msg.x, msg.r) for _, msg in robot.received]
    assert (1, half, 0) in values and (1, half, half) in values  # forward, then the arc
    # What was sent, in the transmitter's clock: moving sticks only before the dead-man.
    sent = list(tx.log)
    moving = [t for t, s in sent if not s.centred]
    centred_after = [t for t, s in sent if s.centred and t >= last_key]
    assert moving and max(moving) < last_key + HOLD_S
    assert centred_after and min(centred_after) >= last_key + HOLD_S
    assert min(centred_after) < last_key + HOLD_S + 0.5  # it did fire, and soon
    # Closing: the last CLOSE_REPEATS frames are centred, and nothing moves after them.
    assert values[-CLOSE_REPEATS:] == [(1, 0, 0)] * CLOSE_REPEATS
    assert all(s == Sticks() for _, s in sent[-CLOSE_REPEATS:])


def test_stop_now_centres_at_once_and_a_closed_link_is_reported(robot: RobotEnd) -> None:
    ground = ground_sender(robot.port)
    tx = Transmitter(Remote(0.3, 45.0), ground.send)
    try:
        tx.press(Key.BACK)
        robot.collect(0.1)
        tx.stop_now()
        stopped = time.monotonic()
        robot.collect(0.2)
        # The first centred frame after the stop follows it at once, not at the dead-man.
        after = [t for t, msg in robot.received if t >= stopped and (msg.x, msg.r) == (0, 0)]
        assert after and after[0] - stopped < HOLD_S
        assert tx.view().motion == "holding still"
        ground.link.close()  # the link goes: the next send fails, and the view says so
        end = time.monotonic() + 5.0
        while tx.view().error is None and time.monotonic() < end:
            time.sleep(0.05)
        assert tx.view().error is not None
    finally:
        tx.close()
