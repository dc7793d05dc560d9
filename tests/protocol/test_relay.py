"""A serial device shared through its owner's relay, on a real pty pair: both ground
stations command the robot stub and read its parameters, checked against the stub's own
handler counts and table; a second owner is refused."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest

from protocol.client import Connection
from protocol.errors import LinkError
from protocol.messages import Cmd, Result
from protocol.relay import SharedSerialLink

Robots = Callable[..., Any]


def test_two_ground_stations_share_one_serial_line(robot_factory: Robots) -> None:
    robot = robot_factory("pty")
    robot.register(Cmd.BALANCE, Result.ACCEPTED)
    shared = SharedSerialLink(robot.pty_path)
    # A second ground station of the same system takes its own component id, so that
    # neither takes the other's COMMAND_ACK for its own.
    with (
        Connection(shared.url, link=shared) as owner,
        Connection(shared.relay_url, component_id=191) as other,
    ):
        owner.wait_heartbeat(10)
        other.wait_heartbeat(10)
        assert owner.command(Cmd.BALANCE).accepted
        assert other.command(Cmd.BALANCE).accepted
        assert robot.handler_calls[Cmd.BALANCE] == 2
        # A whole parameter list through the relay, the owner listening all along.
        assert other.param_list(20) == pytest.approx(robot.table.values())
        assert other.param_set("TST_P03", 2.5) == 2.5
        assert robot.table.get("TST_P03") == 2.5
        assert len(shared.clients()) == 1 and shared.relayed_up > 0
        # One process holds the device: a second owner is refused, saying so.
        with pytest.raises(LinkError, match="in use"):
            SharedSerialLink(robot.pty_path)
        assert "shared on udpout:127.0.0.1:" in shared.describe()


def test_only_serial_devices_are_relayed() -> None:
    with pytest.raises(LinkError, match="not a serial device"):
        SharedSerialLink("udpin:127.0.0.1:0")
