"""The real-time robot's MAVLink shell in-process: MAVLink conventions of what it sends,
and the byte budget of a serial line, over a real loopback UDP link."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from typing import Any

import pytest

from protocol import messages as m
from protocol.client import Connection
from protocol.endpoint import Endpoint
from protocol.links import open_link, reaching_url
from sim_robot.lockstep import Robot
from sim_robot.params import RobotParams
from sim_robot.realtime import RobotServer, running_robot


@pytest.fixture
def robot_and_gcs() -> Iterator[tuple[RobotServer, Connection]]:
    with running_robot(RobotParams(tel_att_hz=50.0)) as (server, url), Connection(url) as gcs:
        gcs.wait_heartbeat(30)
        yield server, gcs


def _next(gcs: Connection, cls: type[Any], timeout: float = 5.0) -> Any:
    sub = gcs.subscribe(cls)
    try:
        return sub.get(timeout).msg
    finally:
        gcs.unsubscribe(sub)


def _until(gcs: Connection, pred: Any, timeout: float = 30.0) -> Any:
    sub = gcs.subscribe(m.BalanceState)
    try:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            state = sub.get(timeout).msg
            if pred(state):
                return state
        raise AssertionError("condition not reached")
    finally:
        gcs.unsubscribe(sub)


def test_attitude_and_position_follow_mavlink_conventions(
    robot_and_gcs: tuple[RobotServer, Connection],
) -> None:
    _server, gcs = robot_and_gcs
    assert gcs.command(m.Cmd.BALANCE).accepted
    _until(gcs, lambda s: s.mode == m.BalanceMode.BALANCE)

    # Forward along the track with yaw 0 is north in LOCAL_POSITION_NED.
    assert gcs.command(m.Cmd.GOTO, 0.4).accepted
    _until(gcs, lambda s: abs(s.x - 0.4) < 0.01 and abs(s.velocity) < 0.01)
    pos = _next(gcs, m.LocalPositionNed)
    assert pos.x == pytest.approx(0.4, abs=0.02) and abs(pos.y) < 0.01

    # A left turn (yaw positive left) is a negative, counter-clockwise MAVLink yaw.
    assert gcs.command(m.Cmd.TURN, 90.0).accepted
    _until(gcs, lambda s: abs(s.yaw - math.pi / 2) < 0.02)
    att = _next(gcs, m.Attitude)
    assert att.yaw == pytest.approx(-math.pi / 2, abs=0.05)

    # Leaning forward (theta > 0) is nose-down: ATTITUDE.pitch = -theta.
    assert gcs.command(m.Cmd.PITCH, 5.0).accepted
    state = _until(gcs, lambda s: abs(s.pitch - math.radians(5)) < math.radians(0.5))
    att = _next(gcs, m.Attitude)
    assert state.pitch > 0
    assert att.pitch == pytest.approx(-math.radians(5), abs=math.radians(1))


def test_serial_line_is_never_asked_for_more_than_it_carries() -> None:
    # The robot's shell at 57600 baud, ticked on a virtual clock: every stream at its
    # default rate, BALANCE_TRUTH and BALANCE_SENSORS on, and a full parameter list asked.
    baud = 57600
    params = RobotParams(tel_sens_hz=50.0)
    now = [0.0]
    link = open_link("udpin:127.0.0.1:0")
    client = Endpoint(open_link(reaching_url(link.url)), 255, 190)
    try:
        server = RobotServer(
            Robot(params, 0, start="balance"),
            Endpoint(link, 1, 1, clock=lambda: now[0]),
            clock=lambda: now[0],
            baud=baud,
        )
        client.send(m.ParamRequestList(1, 1))
        peer = None
        end = time.monotonic() + 10
        while peer is None and time.monotonic() < end:
            for p, msg in server.endpoint.poll(0.1):
                server.handle(p, msg, now[0])
                peer = p
        assert peer is not None
        seconds = 20.0
        ticks = round(seconds * params.loop_rate_hz)
        indices: set[int] = set()
        for _ in range(ticks):
            server.tick(now[0])
            now[0] += 1.0 / params.loop_rate_hz
            for _p, msg in client.poll(0.0):
                if isinstance(msg, m.ParamValue):
                    indices.add(msg.param_index)
        for _p, msg in client.poll(0.5):
            if isinstance(msg, m.ParamValue):
                indices.add(msg.param_index)
        sent = server.endpoint.stats()[peer].bytes_out
        assert sent / seconds <= 0.95 * baud / 10
        assert sent > 0.5 * baud / 10 * seconds  # the line is used, not starved
        # BALANCE_STATE was slowed to fit, and the parameter list still came whole.
        assert server.plan()[m.BalanceState.id] > 1.0 / params.loop_rate_hz
        assert indices == set(range(len(server.table)))
    finally:
        client.link.close()
        link.close()


def test_every_tick_is_sent_however_the_ticks_fall_on_the_wall_clock() -> None:
    # On a loaded machine ticks run late and then catch up: wall-clock gaps of 0 to 2.5
    # periods. BALANCE_STATE at the loop rate must still carry every tick, and the
    # 50 Hz BALANCE_TRUTH every fourth, so that a recording has no gaps of its own.
    params = RobotParams()
    period = 1.0 / params.loop_rate_hz
    now = [0.0]
    link = open_link("udpin:127.0.0.1:0")
    client = Endpoint(open_link(reaching_url(link.url)), 255, 190)
    try:
        server = RobotServer(
            Robot(params, 0, start="balance"),
            Endpoint(link, 1, 1, clock=lambda: now[0]),
            clock=lambda: now[0],
        )
        client.send(m.Heartbeat(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
        end = time.monotonic() + 10
        while not link.peers() and time.monotonic() < end:
            for p, msg in server.endpoint.poll(0.1):
                server.handle(p, msg, now[0])
        assert link.peers()
        ticks = 400
        late = [0.0, 2.5, 0.1, 0.0, 1.9, 0.2, 0.05, 0.0]  # periods late, then caught up
        states: list[int] = []
        truths: list[int] = []
        for k in range(ticks):
            now[0] = (k + late[k % len(late)]) * period
            server.tick(now[0])
            for _p, msg in client.poll(0.0):
                if isinstance(msg, m.BalanceState):
                    states.append(msg.time_usec)
                elif isinstance(msg, m.BalanceTruth):
                    truths.append(msg.time_usec)
        for _p, msg in client.poll(0.5):
            if isinstance(msg, m.BalanceState):
                states.append(msg.time_usec)
            elif isinstance(msg, m.BalanceTruth):
                truths.append(msg.time_usec)
        step = round(period * 1e6)
        assert states == [k * step for k in range(ticks)]
        assert truths == [k * 4 * step for k in range(ticks // 4)]
    finally:
        client.link.close()
        link.close()


def test_sysid_takes_its_sid_parameters_for_nan_and_sends_what_it_injects(
    robot_and_gcs: tuple[RobotServer, Connection],
) -> None:
    server, gcs = robot_and_gcs
    nan = float("nan")
    refused = gcs.command(m.Cmd.SYSID, 2.0, 0.05)
    assert not refused.accepted and "not balancing" in refused.reason
    assert gcs.command(m.Cmd.BALANCE).accepted
    _until(gcs, lambda s: s.mode == m.BalanceMode.BALANCE)
    # Position axis, 5 cm; frequencies and timings NaN: SID_F_START_HZ .. SID_F_STOP_HZ,
    # SID_T_REC, the fades.
    assert gcs.command(m.Cmd.SYSID, 2.0, 0.05, nan, nan, nan, nan, nan).accepted
    sid = _next(gcs, m.BalanceSysid)
    assert sid.axis == m.SysidAxis.POSITION and sid.frequency == pytest.approx(0.2)
    state = server.robot.state()
    assert state["sid_a"] == pytest.approx(0.05)  # a float32 on the wire
    assert (state["sid_f1"], state["sid_trec"]) == (8.0, 40.0)
    assert (state["sid_tin"], state["sid_tout"]) == (2.0, 2.0)
    assert gcs.command(m.Cmd.BALANCE).accepted  # aborts it
    _until(gcs, lambda s: s.mode == m.BalanceMode.BALANCE)
class _Shell:
    """A RobotServer on a virtual clock over loopback UDP, and a client endpoint."""

    def __init__(self, params: RobotParams, baud: int | None = None):
        self.now = 0.0
        self.link = open_link("udpin:127.0.0.1:0")
        self.client = Endpoint(open_link(reaching_url(self.link.url)), 255, 190)
        self.server = RobotServer(
            Robot(params, 0, start="balance"),
            Endpoint(self.link, 1, 1, clock=lambda: self.now),
            clock=lambda: self.now,
            baud=baud,
        )
        self.got: list[Any] = []
        self.client.send(m.Heartbeat(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
        self.pump(lambda: bool(self.link.peers()))

    def pump(self, done: Any, ticks: int = 0) -> None:
        end = time.monotonic() + 10  # a hang guard only
        while not done():
            assert time.monotonic() < end, "nothing came"
            for p, msg in self.server.endpoint.poll(0.02):
                self.server.handle(p, msg, self.now)
            self.run(1)

    def run(self, ticks: int) -> None:
        for _ in range(ticks):
            self.server.tick(self.now)
            self.now += 1.0 / self.server.robot.active_params.loop_rate_hz
            self.got.extend(msg for _p, msg in self.client.poll(0.0))

    def command(self, cmd: int, *params: float) -> list[Any]:
        """Send a COMMAND_LONG; the messages that came until its ACK and a tick more."""
        self.got.clear()
        args = [*params, *[0.0] * (7 - len(params))]
        self.client.send(m.CommandLong(1, 1, cmd, 0, *args))
        self.pump(lambda: any(isinstance(g, m.CommandAck) for g in self.got))
        self.run(2)
        self.got.extend(msg for _p, msg in self.client.poll(0.05))
        return list(self.got)

    def close(self) -> None:
        self.client.link.close()
        self.link.close()


def test_a_line_rate_parameter_fits_the_streams_as_a_serial_baud_does() -> None:
    # One budget, whoever tells it: a UDP radio bridge's TEL_LINE_RATE of 5760 B/s gives
    # the plan a 57,600-baud serial line gives.
    serial = _Shell(RobotParams(), baud=57600)
    bridge = _Shell(RobotParams(tel_line_rate_bps=5760.0))
    try:
        assert serial.server.plan() == bridge.server.plan()
        assert serial.server.line.source == m.LineSource.BAUD
        assert bridge.server.line.source == m.LineSource.PARAM
        assert bridge.server.plan()[m.BalanceState.id] > 1 / 200  # slowed to fit
    finally:
        serial.close()
        bridge.close()


def test_a_message_interval_is_granted_at_the_nearest_rate_that_fits() -> None:
    shell = _Shell(RobotParams(), baud=57600)
    try:
        got = shell.command(m.Cmd.SET_MESSAGE_INTERVAL, m.BalanceState.id, 5000.0)
        ack = next(g for g in got if isinstance(g, m.CommandAck))
        assert ack.result == m.Result.ACCEPTED
        # After the ACK: the interval granted. By hand, each stream's frames at its rate
        # (ATTITUDE and LOCAL_POSITION_NED 40 B, SYS_STATUS 55 B, at 10 Hz) asked of 70 %
        # of 5,760 B/s, less what BALANCE_FILTER_INPUTS takes first (every tick, ten a
        # frame: it comes on when BALANCE_STATE must be slowed, and fits).
        state_bps = 200 * (12 + m.BalanceState.unpacker.size)
        truth_bps = 50 * (12 + m.BalanceTruth.unpacker.size)
        asked_bps = state_bps + truth_bps + 10 * (40 + 40 + 55)
        room = 4032 - 20 * (12 + m.BalanceFilterInputs.unpacker.size)
        after = got[got.index(ack) :]
        reply = next(g for g in after if isinstance(g, m.MessageInterval))
        assert reply.message_id == m.BalanceState.id
        assert 1e6 / reply.interval_us == pytest.approx(200 * room / asked_bps, rel=1e-3)
        # A stream whose ask fits is granted as asked; one switched off reads -1.
        got = shell.command(m.Cmd.SET_MESSAGE_INTERVAL, m.BalanceTruth.id, -1.0)
        intervals = [g for g in got if isinstance(g, m.MessageInterval)]
        # The reply first, after the ACK; then, unasked, the streams whose grants that
        # moved (the others now share BALANCE_TRUTH's bytes).
        assert intervals[0].message_id == m.BalanceTruth.id and intervals[0].interval_us == -1
        moved = {g.message_id: g.interval_us for g in intervals[1:]}
        assert set(moved) == {
            m.BalanceState.id, m.Attitude.id, m.LocalPositionNed.id, m.SysStatus.id
        }
        got = shell.command(m.Cmd.GET_MESSAGE_INTERVAL, m.Attitude.id)
        reply = next(g for g in got if isinstance(g, m.MessageInterval))
        # Without BALANCE_TRUTH, ATTITUDE at 10 Hz slowed alike.
        without_truth = asked_bps - truth_bps
        assert 1e6 / reply.interval_us == pytest.approx(10 * room / without_truth, rel=1e-3)
        assert moved[m.Attitude.id] == reply.interval_us  # as announced
        # And the robot reports its line once a second: what it asked and granted.
        shell.got.clear()
        shell.run(220)
        link = [g for g in shell.got if isinstance(g, m.BalanceLink)][-1]
        assert link.line_rate == 5760 and link.source == m.LineSource.BAUD
        slots = dict(zip(link.stream_id, zip(link.asked, link.granted, strict=True), strict=True))
        assert slots[m.BalanceState.id][0] == pytest.approx(200.0)
        assert slots[m.BalanceState.id][1] == pytest.approx(200 * room / without_truth, rel=1e-3)
        assert slots[m.BalanceFilterInputs.id] == (0.0, pytest.approx(20.0))  # not asked: on
        assert 0 < link.used <= 5760
    finally:
        shell.close()


def test_radio_status_slows_the_streams_and_is_reported() -> None:
    shell = _Shell(RobotParams())
    try:
        asked = shell.server.plan()[m.BalanceState.id]
        for k in range(1, 6):  # a radio whose buffer is nearly full, once a second
            shell.client.send(m.RadioStatus(200, 190, 10, 40, 40, 3, 0))
            shell.pump(lambda k=k: shell.server.line.slowdown_ms == 60 * k)
            shell.run(200)
        assert shell.server.line.slowdown_ms == 300
        assert shell.server.plan()[m.BalanceState.id] == pytest.approx(asked + 0.3)
        link = [g for g in shell.got if isinstance(g, m.BalanceLink)][-1]
        assert (link.slowdown, link.txbuf, link.source) == (300, 10, m.LineSource.NONE)
        for k in range(1, 9):  # the buffer empties: the streams come back, 40 ms a time
            shell.client.send(m.RadioStatus(200, 190, 100, 40, 40, 3, 0))
            left = max(300 - 40 * k, 0)
            shell.pump(lambda left=left: shell.server.line.slowdown_ms == left)
        assert shell.server.line.slowdown_ms == 0
        assert shell.server.plan()[m.BalanceState.id] == pytest.approx(asked)
    finally:
        shell.close()


def test_a_refusal_and_its_reason_go_first_on_a_budgeted_line() -> None:
    # A refused command's STATUSTEXT (a message with a field named ``id``) and its ACK
    # are counted against the line like everything else, and sent.
    shell = _Shell(RobotParams(), baud=57600)
    try:
        got = shell.command(m.Cmd.GOTO, math.nan)
        ack = next(g for g in got if isinstance(g, m.CommandAck))
        assert ack.result == m.Result.DENIED
        assert any(isinstance(g, m.Statustext) for g in got)
    finally:
        shell.close()
