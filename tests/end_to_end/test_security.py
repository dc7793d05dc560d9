"""Strangers end to end: `sim serve --key` against plain pymavlink senders, across
restarts; key files others can read; listening on loopback unless told otherwise.

The strangers are pymavlink's own ``mavlink_connection`` (the tool an attacker has at
hand), unsigned, signed with another key, and replaying frames captured from a sender
with the key, before and after the robot restarts. The check is the robot's own state,
read by a ground station that has the key: the yaw reference (a turn by 10 deg moves it),
the motors, a parameter.
"""

from __future__ import annotations

import math
import os
import shutil
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from protocol import messages as m
from protocol.client import Connection
from protocol.signing import load_key, write_key

Fixture = Callable[..., Any]
DEG = math.pi / 180.0


def mavutil() -> Any:
    """pymavlink's mavutil with the balancebot dialect, MAVLink 2 (signing needs it)."""
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil as mu

    m.register_with_mavutil()
    return mu


@pytest.fixture
def stranger() -> Iterator[Callable[..., Any]]:
    """``stranger(url, key=None)``: a pymavlink connection, signed with ``key`` if given."""
    opened: list[Any] = []

    def make(url: str, key: bytes | None = None) -> Any:
        conn = mavutil().mavlink_connection(
            url, dialect="balancebot", source_system=255, source_component=190
        )
        if key is not None:
            conn.setup_signing(key, sign_outgoing=True)
        opened.append(conn)
        return conn

    yield make
    for conn in opened:
        conn.close()


def turn(conn: Any) -> bytes:
    """Send a 10 deg turn at 360 deg/s; the frame as it went out."""
    msg = conn.mav.command_long_encode(1, 1, m.Cmd.TURN, 0, 10.0, 360.0, 0, 0, 0, 0, 0)
    conn.mav.send(msg)
    return bytes(msg.get_msgbuf())


def attacks(conn: Any) -> None:
    """Everything that would change the robot: a turn, motors off, a parameter, a stick."""
    turn(conn)
    conn.mav.command_long_send(1, 1, m.Cmd.STOP, 0, 0, 0, 0, 0, 0, 0, 0)
    conn.mav.command_long_send(1, 1, m.Cmd.COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0)
    conn.mav.param_set_send(1, 1, b"DRV_SPEED", 0.75, m.MAV_PARAM_TYPE_REAL32)
    for _ in range(10):
        conn.mav.manual_control_send(1, 1000, 0, 0, 500, 0)
        time.sleep(0.02)


def acks(conn: Any, seconds: float) -> list[Any]:
    end = time.monotonic() + seconds
    got = []
    while time.monotonic() < end:
        msg = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.1)
        if msg is not None:
            got.append(msg)
    return got


class Owner:
    """The ground station with the key: reads the robot's state."""

    def __init__(self, url: str, key: bytes):
        self.conn = Connection(url, key=key)
        self.conn.wait_heartbeat(30)

    def state(self) -> Any:
        sub = self.conn.subscribe(m.BalanceState)
        try:
            return sub.get(5.0).msg
        finally:
            self.conn.unsubscribe(sub)

    def balance(self) -> None:
        assert self.conn.command(m.Cmd.BALANCE).accepted
        end = time.monotonic() + 20
        while self.state().mode != m.BalanceMode.BALANCE:
            assert time.monotonic() < end, "never balanced"

    def unchanged(self, yaw_ref_deg: float) -> None:
        """Still balancing in place with that yaw reference and DRV_SPEED at 0.3."""
        time.sleep(0.5)  # a turn at 360 deg/s takes 28 ms, a stick 0.1 s to move it
        s = self.state()
        assert s.mode == m.BalanceMode.BALANCE
        assert s.yaw_ref == pytest.approx(yaw_ref_deg * DEG, abs=1e-3)
        assert abs(s.velocity) < 0.05
        assert self.conn.param_get("DRV_SPEED") == pytest.approx(0.3)

    def close(self) -> None:
        self.conn.close()


def test_only_signed_commands_change_the_robot_across_restarts(
    robot: Fixture, stranger: Fixture, tmp_path: Path
) -> None:
    key_file, other_file = tmp_path / "robot.key", tmp_path / "other.key"
    write_key(key_file)
    write_key(other_file)
    key, other = load_key(key_file), load_key(other_file)
    r = robot("--key", str(key_file))
    owner = Owner(r.url, key)
    try:
        owner.balance()
        for sender in (stranger(r.url), stranger(r.url, other)):  # unsigned, wrong key
            attacks(sender)
            assert acks(sender, 0.5) == []
            owner.unchanged(0.0)

        keyed = stranger(r.url, key)  # pymavlink with the key: it works
        captured = turn(keyed)
        (ack,) = acks(keyed, 1.0)
        assert ack.command == m.Cmd.TURN and ack.result == m.Result.ACCEPTED
        owner.unchanged(10.0)

        replayer = stranger(r.url)  # the captured frame again, from it and from elsewhere
        keyed.write(captured)
        replayer.write(captured)
        owner.unchanged(10.0)
    finally:
        owner.close()

    # The robot restarts: the frame captured a moment ago is refused; the keyed sender,
    # and a restarted ground station, go on.
    r.stop()
    r = robot("--key", str(key_file))
    owner = Owner(r.url, key)
    try:
        owner.balance()
        replayer = stranger(r.url)
        replayer.write(captured)
        owner.unchanged(0.0)
        keyed = stranger(r.url, key)
        turn(keyed)
        assert [a.result for a in acks(keyed, 1.0)] == [m.Result.ACCEPTED]
        owner.unchanged(10.0)
    finally:
        owner.close()


def test_a_key_file_others_can_read_is_refused(robot: Fixture, gs: Fixture, tmp_path: Path) -> None:
    key_file = tmp_path / "robot.key"
    write_key(key_file)
    r = robot("--key", str(key_file))
    shared = tmp_path / "shared.key"
    shutil.copy(key_file, shared)
    shared.chmod(0o644)
    ran = gs(r.url, "balance", key=shared)
    assert ran.code == 2
    line = ran.one_error()
    assert "permissions 0644 are too open" in line and f"chmod 600 {shared}" in line
    with pytest.raises(AssertionError, match="too open"):
        robot("--key", str(shared))  # sim serve refuses it too, before it serves
    gs(r.url, "balance", key=key_file).ok()


@pytest.mark.parametrize(
    ("listen", "where"),
    [
        ("udpin::0", "udpin:127.0.0.1:"),
        ("tcpin::0", "tcpin:127.0.0.1:"),
        ("udpin:0.0.0.0:0", "udpin:0.0.0.0:"),
    ],
)
def test_servers_listen_on_loopback_unless_told_otherwise(
    robot: Fixture, listen: str, where: str
) -> None:
    assert robot(listen=listen).where.startswith(where)
