"""``groundstation check``'s probe for a reply takes the one asked about: the robot also
sends MESSAGE_INTERVAL unasked for any stream whose grant moved, and that is no answer
to GET_MESSAGE_INTERVAL of BALANCE_STATE. Against the robot-side stub on loopback UDP."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest

from groundstation.check import _ask, _probes
from protocol.client import Connection
from protocol.links import Peer
from protocol.messages import Attitude, BalanceState, Cmd, Message, MessageInterval, Result


@pytest.mark.parametrize("answers_the_one_asked", [False, True])
def test_only_the_stream_asked_about_answers(
    robot_factory: Callable[..., Any], answers_the_one_asked: bool
) -> None:
    robot = robot_factory()

    def answer(peer: Peer, msg: Message) -> tuple[Result, str]:
        # Another stream's grant, announced just before the ACK (it moved meanwhile).
        robot.endpoint.send(MessageInterval(Attitude.id, 40_000), peer)
        if answers_the_one_asked:
            robot.endpoint.send(MessageInterval(int(msg.param1), 5_000), peer)
        return Result.ACCEPTED, ""

    robot.register_handler(Cmd.GET_MESSAGE_INTERVAL, answer)
    [probe] = [p for p in _probes(None) if p.name == "MESSAGE_INTERVAL"]
    assert probe.params[0] == BalanceState.id
    with Connection(f"udpout:127.0.0.1:{robot.port}") as gcs:
        gcs.wait_heartbeat(5.0)
        replies = gcs.subscribe(MessageInterval)
        outcome, got = _ask(gcs, probe, replies, 5.0)
    assert outcome.result == Result.ACCEPTED
    assert got is answers_the_one_asked
