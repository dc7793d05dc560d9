"""What the robot answers a standard ground station at connect (MAVSDK, QGroundControl):
AUTOPILOT_VERSION, HOME_POSITION, EXTENDED_SYS_STATE, PING, and the mode in HEARTBEAT,
each over a real loopback UDP link to the real-time robot on its own thread."""

from __future__ import annotations

import importlib.metadata
import time
from collections.abc import Iterator
from typing import Any

import pytest
from pymavlink import mavutil

from protocol import messages as m
from protocol.client import Connection
from protocol.robot import modes
from sim_robot.params import RobotParams
from sim_robot.realtime import RobotServer, running_robot
from sim_robot.vehicle_info import encode_version

COMMAND_INT_BIT = 8  # MAV_PROTOCOL_CAPABILITY_COMMAND_INT, from common.xml


@pytest.fixture
def robot_and_gcs() -> Iterator[tuple[RobotServer, Connection]]:
    with running_robot(RobotParams()) as (server, url), Connection(url) as gcs:
        gcs.wait_heartbeat(30)
        yield server, gcs


def _first(sub: Any, cls: type[Any], timeout: float = 5.0) -> Any:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        msg = sub.get(max(end - time.monotonic(), 0.01)).msg
        if isinstance(msg, cls):
            return msg
    raise AssertionError(f"no {cls.msgname} within {timeout} s")


def _none_within(sub: Any, seconds: float) -> list[Any]:
    time.sleep(seconds)
    return [r.msg for r in sub.drain()]


def _heartbeat_where(gcs: Connection, pred: Any, timeout: float = 20.0) -> Any:
    sub = gcs.subscribe(m.Heartbeat)
    try:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            hb = sub.get(timeout).msg
            if hb.get_srcSystem() == m.ROBOT_SYSID and pred(hb):
                return hb
        raise AssertionError("no such HEARTBEAT")
    finally:
        gcs.unsubscribe(sub)


def test_autopilot_version_by_request_message_and_capabilities_to_the_requester(
    robot_and_gcs: tuple[RobotServer, Connection],
) -> None:
    _server, gcs = robot_and_gcs
    url = gcs.link.url
    with Connection(url) as other:
        other.wait_heartbeat(10)
        theirs = other.subscribe(m.AutopilotVersion)
        sub = gcs.subscribe(m.AutopilotVersion)
        assert gcs.command(m.Cmd.REQUEST_MESSAGE, m.AutopilotVersion.id).accepted
        version = _first(sub, m.AutopilotVersion)
        assert gcs.command(m.Cmd.REQUEST_AUTOPILOT_CAPABILITIES, 1).accepted
        again = _first(sub, m.AutopilotVersion)
        # Only the requester gets it, as the ACK.
        assert _none_within(theirs, 0.3) == []
    caps = int(version.capabilities)
    assert caps & m.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert caps & m.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    assert not caps & COMMAND_INT_BIT  # COMMAND_LONG only: a client must not use COMMAND_INT
    # The installed version, byte by byte: major, minor, patch, then OFFICIAL (255).
    major, minor, patch = (int(p) for p in importlib.metadata.version("balancebot").split("."))
    sw = int(version.flight_sw_version)
    assert (sw >> 24, sw >> 16 & 0xFF, sw >> 8 & 0xFF, sw & 0xFF) == (major, minor, patch, 255)
    assert again.capabilities == version.capabilities
    # A malformed request is refused, not answered with a stray message.
    assert gcs.command(m.Cmd.REQUEST_AUTOPILOT_CAPABILITIES, 0).result == m.Result.DENIED
    assert gcs.command(m.Cmd.REQUEST_MESSAGE, 12345).result == m.Result.UNSUPPORTED


def test_version_encoding_by_bytes() -> None:
    assert encode_version("1.2.3") == 0x010203FF
    assert encode_version("0.1.0.dev4") == 0x00010000  # DEV is 0
    assert encode_version("2.300.1") == 0x02FF01FF  # clipped to a byte
    assert encode_version("not a version") == 0


def test_home_is_the_start_point_and_position_is_measured_from_it(
    robot_and_gcs: tuple[RobotServer, Connection],
) -> None:
    _server, gcs = robot_and_gcs
    sub = gcs.subscribe(m.HomePosition, m.BalanceState)
    assert gcs.command(m.Cmd.REQUEST_MESSAGE, m.HomePosition.id).accepted
    home = _first(sub, m.HomePosition)
    state = _first(sub, m.BalanceState)
    gcs.unsubscribe(sub)
    assert (home.latitude, home.longitude, home.altitude) == (0, 0, 0)  # no GPS
    assert (home.x, home.y, home.z) == (0.0, 0.0, 0.0)
    assert list(home.q) == [1.0, 0.0, 0.0, 0.0]  # facing north, level
    # Stamped in the robot's own time, as its telemetry.
    assert 0 <= state.time_usec - home.time_usec < 1_000_000

    # Driven 0.3 m forward (north), the robot is 0.3 m from home in LOCAL_POSITION_NED.
    assert gcs.command(m.Cmd.BALANCE).accepted
    _heartbeat_where(gcs, lambda hb: modes.balance_mode_of(hb.custom_mode) == m.BalanceMode.BALANCE)
    assert gcs.command(m.Cmd.GOTO, 0.3).accepted
    pos = gcs.subscribe(m.LocalPositionNed, m.BalanceState)
    try:
        end = time.monotonic() + 30
        while True:
            msg = pos.get(5).msg
            if isinstance(msg, m.LocalPositionNed) and abs(msg.x - 0.3) < 0.02:
                break
            assert time.monotonic() < end, "the robot did not reach 0.3 m"
    finally:
        gcs.unsubscribe(pos)
    sub = gcs.subscribe(m.HomePosition)
    assert gcs.command(m.Cmd.REQUEST_MESSAGE, m.HomePosition.id).accepted
    assert _first(sub, m.HomePosition).x == 0.0  # home stays where the robot started
    # MAVProxy asks with the older command; the answer is the same.
    assert gcs.command(m.Cmd.GET_HOME_POSITION).accepted
    again = _first(sub, m.HomePosition)
    assert (again.x, again.y, again.z) == (0.0, 0.0, 0.0)


def test_extended_sys_state_streams_when_asked_and_stops(
    robot_and_gcs: tuple[RobotServer, Connection],
) -> None:
    server, gcs = robot_and_gcs
    sub = gcs.subscribe(m.ExtendedSysState)
    assert _none_within(sub, 0.5) == []  # off until asked
    assert gcs.command(m.Cmd.SET_MESSAGE_INTERVAL, m.ExtendedSysState.id, 50_000).accepted
    states = [_first(sub, m.ExtendedSysState) for _ in range(10)]
    assert {(s.landed_state, s.vtol_state) for s in states} == {
        (m.MAV_LANDED_STATE_ON_GROUND, m.MAV_VTOL_STATE_UNDEFINED)
    }
    assert server.plan()[m.ExtendedSysState.id] == pytest.approx(0.05)
    assert gcs.command(m.Cmd.SET_MESSAGE_INTERVAL, m.ExtendedSysState.id, -1).accepted
    time.sleep(0.2)
    sub.drain()
    assert _none_within(sub, 0.5) == []
    # One on request, whatever the stream does.
    assert gcs.command(m.Cmd.REQUEST_MESSAGE, m.ExtendedSysState.id).accepted
    assert _first(sub, m.ExtendedSysState).landed_state == m.MAV_LANDED_STATE_ON_GROUND


def test_ping_requests_are_answered_to_their_sender_and_answers_are_not(
    robot_and_gcs: tuple[RobotServer, Connection],
) -> None:
    _server, gcs = robot_and_gcs
    sub = gcs.subscribe(m.Ping)
    gcs.send(m.Ping(123_456_789, 7, 0, 0))
    reply = _first(sub, m.Ping)
    assert (reply.time_usec, reply.seq) == (123_456_789, 7)
    assert (reply.target_system, reply.target_component) == (m.GCS_SYSID, m.GCS_COMPID)
    assert (reply.get_srcSystem(), reply.get_srcComponent()) == (m.ROBOT_SYSID, m.ROBOT_COMPID)
    # A PING addressed to someone is itself an answer: no reply, or two robots would
    # ping each other forever.
    gcs.send(m.Ping(5, 8, m.ROBOT_SYSID, m.ROBOT_COMPID))
    assert _none_within(sub, 0.5) == []


def test_heartbeat_and_do_set_mode_speak_the_px4_form(
    robot_and_gcs: tuple[RobotServer, Connection],
) -> None:
    _server, gcs = robot_and_gcs
    hb = _heartbeat_where(gcs, lambda hb: True)
    assert hb.custom_mode == modes.custom_mode(m.BalanceMode.IDLE)
    assert hb.base_mode == m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert hb.system_status == m.MAV_STATE_STANDBY

    # POSCTL before balancing is refused with the reason; HOLD (4/3) stands it up.
    flags = m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    refused = gcs.command(m.Cmd.DO_SET_MODE, flags, modes.PX4_POSCTL, 0)
    assert refused.result == m.Result.DENIED and "balance first" in refused.reason
    held = gcs.command(m.Cmd.DO_SET_MODE, flags, modes.PX4_AUTO, modes.PX4_AUTO_LOITER)
    assert held.accepted
    hb = _heartbeat_where(
        gcs, lambda hb: modes.balance_mode_of(hb.custom_mode) == m.BalanceMode.BALANCE
    )
    assert mavutil.interpret_px4_mode(hb.base_mode, hb.custom_mode) == "LOITER"
    want = m.MAV_MODE_FLAG_SAFETY_ARMED | m.MAV_MODE_FLAG_STABILIZE_ENABLED
    assert hb.base_mode & want == want
    assert hb.system_status == m.MAV_STATE_ACTIVE

    # Now POSCTL is accepted (the sticks drive it), and the sticks do.
    assert gcs.command(m.Cmd.DO_SET_MODE, flags, modes.PX4_POSCTL, 0).accepted
    for _ in range(3):
        gcs.send(m.ManualControl(m.ROBOT_SYSID, 500, 0, 500, 0, 0))
        time.sleep(0.05)
    hb = _heartbeat_where(
        gcs, lambda hb: modes.balance_mode_of(hb.custom_mode) == m.BalanceMode.MANUAL
    )
    assert mavutil.interpret_px4_mode(hb.base_mode, hb.custom_mode) == "POSCTL"
    assert hb.base_mode & m.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED

    # A mode that needs parameters is refused with what can be set; READY (4/1) stops.
    other = gcs.command(m.Cmd.DO_SET_MODE, flags, modes.PX4_STABILIZED, 0)
    assert other.result == m.Result.DENIED and "HOLD 4/3" in other.reason
    assert gcs.command(m.Cmd.DO_SET_MODE, flags, modes.PX4_AUTO, modes.PX4_AUTO_READY).accepted
    _heartbeat_where(gcs, lambda hb: modes.balance_mode_of(hb.custom_mode) in (0, 7))


def test_sys_status_has_no_fence_and_so_no_breach(
    robot_and_gcs: tuple[RobotServer, Connection],
) -> None:
    # MAVProxy announces "fence breach" when the GEOFENCE health bit is clear.
    _server, gcs = robot_and_gcs
    sub = gcs.subscribe(m.SysStatus)
    status = _first(sub, m.SysStatus)
    gcs.unsubscribe(sub)
    fence = m.dialect.MAV_SYS_STATUS_GEOFENCE
    assert not status.onboard_control_sensors_present & fence
    assert not status.onboard_control_sensors_enabled & fence
    assert status.onboard_control_sensors_health & fence
    # The sensors it has are present, enabled and healthy: 3D gyro and accelerometer.
    assert status.onboard_control_sensors_present & 0b11 == 0b11
    assert status.onboard_control_sensors_health & 0b11 == 0b11
