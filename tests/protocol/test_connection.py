"""The ground station's Connection against a robot-side stub, on real loopback links.

Checked against the stub's parameter table and its handler call counts; the lossy tests
put a seeded UDP relay that drops 30 % of the frames each way between the two.
"""

from __future__ import annotations

import math
import queue
import random
import threading
import time
from collections.abc import Callable
from typing import Any

import pytest

from protocol.client import Connection
from protocol.endpoint import Endpoint, allow_heartbeats_from_others
from protocol.errors import CommandError, LinkError, ParamError
from protocol.links import Peer, open_link
from protocol.messages import (
    Attitude,
    Cmd,
    Heartbeat,
    ManualControl,
    Message,
    Result,
    Severity,
    Statustext,
)
from protocol.params import ParamSpec, ParamTable
from protocol.services import ParamClient, ParamServer, float32, statustext_messages

KEY = bytes(range(3, 35))
# The fixtures of conftest.py: a RobotStub factory and a LossyUdpProxy factory.
Robots = Callable[..., Any]
Proxies = Callable[[tuple[str, int], float, random.Random], Any]


def connect(url: str, **kwargs: object) -> Connection:
    return Connection(url, **kwargs)  # type: ignore[arg-type]


def udp_url(robot: Any) -> str:
    return f"udpout:127.0.0.1:{robot.port}"


def test_heartbeat_commands_and_parameters(robot_factory: Robots) -> None:
    robot = robot_factory()
    robot.register(Cmd.BALANCE, Result.ACCEPTED)
    robot.register(Cmd.GOTO, Result.DENIED, "x_ref 50 m is beyond the 10 m track limit")
    with connect(udp_url(robot)) as gcs:
        beat = gcs.wait_heartbeat(5.0)
        assert isinstance(beat, Heartbeat) and gcs.link_up
        outcome = gcs.command(Cmd.BALANCE)
        assert outcome.accepted and robot.handler_calls[Cmd.BALANCE] == 1
        refused = gcs.command(Cmd.GOTO, 50.0)
        assert refused.result == Result.DENIED
        assert refused.reason == "x_ref 50 m is beyond the 10 m track limit"
        assert gcs.command(31000).result == Result.UNSUPPORTED

        assert gcs.param_list(10.0) == pytest.approx(robot.table.values())
        assert gcs.param_get("TST_P07") == 7.0
        assert gcs.param_set("TST_P07", 1.1) == float32(1.1)
        assert robot.table.get("TST_P07") == float32(1.1)
        with pytest.raises(ParamError, match=r"^TST_P07: 1000 is outside the range -100 \.\. 100"):
            gcs.param_set("TST_P07", 1000.0)
        with pytest.raises(ParamError, match=r"^unknown parameter 'NOPE'"):
            gcs.param_set("NOPE", 1.0)
        with pytest.raises(ParamError, match=r"^unknown parameter 'NOPE'"):
            gcs.param_get("NOPE")
        assert robot.table.get("TST_P07") == float32(1.1)
        # The robot heard the ground station's own 1 Hz HEARTBEAT, as a GCS.
        assert robot.heartbeat.is_up(255)
        (remote,) = [r for r in robot.heartbeat.remotes() if r.system_id == 255]
        assert remote.heartbeat.type == 6  # MAV_TYPE_GCS


def test_close_stops_the_receive_thread(robot_factory: Robots) -> None:
    robot = robot_factory()
    gcs = connect(udp_url(robot))
    gcs.wait_heartbeat(5.0)
    sub = gcs.subscribe()
    gcs.close()
    assert not gcs._thread.is_alive()
    assert gcs.link.closed
    assert sub.closed
    sub.drain()
    with pytest.raises(LinkError):
        sub.get(timeout=1.0)
    with pytest.raises(LinkError, match="closed"):
        gcs.command(Cmd.STOP)
    gcs.close()  # idempotent


def test_subscriptions_fan_out_and_filter(robot_factory: Robots) -> None:
    robot = robot_factory()
    k = [0]

    def telemetry(now: float) -> None:
        k[0] += 1
        if k[0] % 4 == 0:
            robot.endpoint.send(Attitude(k[0], 0.0, -0.05, 0.0, 0.0, 0.0, 0.0))

    robot.every_tick(telemetry)
    with connect(udp_url(robot)) as gcs:
        everything = gcs.subscribe()
        attitudes = gcs.subscribe(Attitude)
        tiny = gcs.subscribe(maxsize=3)
        gcs.wait_heartbeat(5.0)
        got = [attitudes.get(timeout=5.0) for _ in range(20)]
        assert all(isinstance(r.msg, Attitude) for r in got)
        stamps = [r.msg.time_boot_ms for r in got]
        assert stamps == sorted(stamps)
        kinds = {type(r.msg) for r in everything.drain()}
        assert {Attitude, Heartbeat} <= kinds
        assert tiny.qsize() <= 3 and tiny.dropped > 0
        gcs.unsubscribe(attitudes)
        assert attitudes.closed
        attitudes.drain()
        time.sleep(0.1)  # the telemetry goes on; a closed subscription takes none of it
        with pytest.raises(LinkError):
            attitudes.get(timeout=1.0)
        everything.drain()
        with pytest.raises(queue.Empty):
            everything.get_nowait()


def test_subscriptions_taken_and_ended_together_see_the_same_messages(
    robot_factory: Robots,
) -> None:
    # A recording and what a viewer is fed of it: the link goes on receiving while they
    # begin and end, and neither may be given a message the other was not.
    robot = robot_factory()
    k = [0]

    def telemetry(now: float) -> None:
        for _ in range(5):  # several a tick: batches of them come in one receive pass
            k[0] += 1
            robot.endpoint.send(Attitude(k[0], 0.0, -0.05, 0.0, 0.0, 0.0, 0.0))

    robot.every_tick(telemetry)
    with connect(udp_url(robot)) as gcs:
        gcs.wait_heartbeat(5.0)
        for cut in range(20):
            everything, attitudes = gcs.subscribe_together([(), (Attitude,)])
            time.sleep(0.01 * (cut % 5))
            gcs.unsubscribe_together([everything, attitudes])
            every = [r.msg.time_boot_ms for r in everything.drain() if isinstance(r.msg, Attitude)]
            only = [r.msg.time_boot_ms for r in attitudes.drain()]
            assert every == only, cut
            assert everything.dropped == attitudes.dropped == 0


def test_two_ground_stations_at_once(robot_factory: Robots) -> None:
    """A monitor and a command terminal on the same robot endpoint."""
    robot = robot_factory()
    robot.register(Cmd.STOP, Result.ACCEPTED)
    robot.every_tick(lambda now: robot.endpoint.send(Attitude(1, 0, 0, 0, 0, 0, 0)))
    with connect(udp_url(robot)) as monitor, connect(udp_url(robot), system_id=254) as term:
        watch = monitor.subscribe(Attitude)
        monitor.wait_heartbeat(5.0)
        term.wait_heartbeat(5.0)
        assert term.command(Cmd.STOP).accepted
        assert term.param_set("TST_P03", 4.5) == 4.5
        deadline = time.monotonic() + 5
        while monitor.param_cache.get("TST_P03") != 4.5:  # accepted sets are broadcast
            assert time.monotonic() < deadline
            time.sleep(0.02)
        assert watch.get(timeout=5.0).msg.get_srcSystem() == 1
        assert robot.handler_calls[Cmd.STOP] == 1


def test_lossy_link_parameters_and_commands(
    robot_factory: Robots, lossy_proxy: Proxies, rng: random.Random
) -> None:
    robot = robot_factory()
    robot.register(Cmd.GOTO, Result.ACCEPTED)
    proxy = lossy_proxy(("127.0.0.1", robot.port), 0.3, rng)
    with connect(f"udpout:127.0.0.1:{proxy.port}") as gcs:
        gcs.wait_heartbeat(10.0)
        values = gcs.param_list(60.0, tries=40, request_timeout=0.15)
        assert values == pytest.approx(robot.table.values())
        for k in range(12):
            value = rng.uniform(-100.0, 100.0)
            name = f"TST_P{k:02d}"
            assert gcs.param_set(name, value, tries=40, timeout=0.15) == float32(value)
            assert robot.table.get(name) == float32(value)
        for k in range(12):
            outcome = gcs.command(Cmd.GOTO, float(k), tries=40, timeout=0.15)
            assert outcome.accepted
        assert robot.handler_calls[Cmd.GOTO] == 12  # each took effect exactly once
    assert proxy.dropped["up"] > 0 and proxy.dropped["down"] > 0
    loss_up = proxy.dropped["up"] / (proxy.dropped["up"] + proxy.forwarded["up"])
    assert 0.2 < loss_up < 0.4


def test_signed_robot_accepts_only_the_keyed_ground_station(robot_factory: Robots) -> None:
    robot = robot_factory(key=KEY, accept_unsigned=allow_heartbeats_from_others(1))
    robot.register(Cmd.BALANCE, Result.ACCEPTED)
    with connect(udp_url(robot), key=KEY) as keyed, connect(udp_url(robot), system_id=254) as plain:
        keyed.wait_heartbeat(5.0)
        assert keyed.command(Cmd.BALANCE).accepted
        with pytest.raises(CommandError, match="no COMMAND_ACK after 2 tries"):
            plain.command(Cmd.BALANCE, tries=2, timeout=0.2)
        assert robot.handler_calls[Cmd.BALANCE] == 1
        deadline = time.monotonic() + 5
        while not robot.heartbeat.is_up(254):  # its heartbeat passes the callback
            assert time.monotonic() < deadline
            time.sleep(0.02)
        (stats,) = robot.stats_of(254)
        assert stats.unsigned_rejects >= 2  # type: ignore[attr-defined]


def test_tcp_connection_survives_a_robot_restart(robot_factory: Robots) -> None:
    robot = robot_factory("tcpin:127.0.0.1:0")
    port = robot.port
    with connect(f"tcp:127.0.0.1:{port}") as gcs:
        gcs.wait_heartbeat(5.0)
        robot.stop()
        deadline = time.monotonic() + 10
        while gcs.link.peers():
            assert time.monotonic() < deadline
            time.sleep(0.02)
        robot = robot_factory(f"tcpin:127.0.0.1:{port}")
        robot.register(Cmd.STOP, Result.ACCEPTED)
        deadline = time.monotonic() + 10
        while not gcs.link.peers():
            assert time.monotonic() < deadline
            time.sleep(0.02)
        assert gcs.command(Cmd.STOP, tries=5, timeout=0.5).accepted


def test_over_a_pty_serial_link(robot_factory: Robots) -> None:
    robot = robot_factory("pty")
    with connect(f"{robot.pty_path},115200") as gcs:
        gcs.wait_heartbeat(5.0)
        assert gcs.param_list(10.0) == pytest.approx(robot.table.values())
        gcs.send(ManualControl(1, 500, 0, 0, -200, 0))
        deadline = time.monotonic() + 5
        while not any(isinstance(m, ManualControl) for _, m in list(robot.received)):
            assert time.monotonic() < deadline
            time.sleep(0.02)


def test_no_robot_means_a_clear_timeout() -> None:
    with connect("udpout:127.0.0.1:9") as gcs:
        with pytest.raises(
            LinkError, match=r"^no HEARTBEAT from system 1 on udpout:127\.0\.0\.1:9 within 0\.3 s$"
        ):
            gcs.wait_heartbeat(0.3)
        with pytest.raises(CommandError, match="no COMMAND_ACK after 2 tries"):
            gcs.command(Cmd.STOP, tries=2, timeout=0.1)


def test_bad_url_raises_link_error() -> None:
    with pytest.raises(LinkError, match="bad link URL"):
        connect("udpot:127.0.0.1:14550")


def test_sends_from_many_threads_do_not_interleave(robot_factory: Robots) -> None:
    robot = robot_factory("tcpin:127.0.0.1:0")  # a byte stream, where interleaving would show
    with connect(f"tcp:127.0.0.1:{robot.port}") as gcs:
        gcs.wait_heartbeat(5.0)

        def spam() -> None:
            for _ in range(200):
                gcs.send(ManualControl(1, 100, 0, 0, 0, 0))

        threads = [threading.Thread(target=spam) for _ in range(4)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join(10)
            assert not thread.is_alive()
        deadline = time.monotonic() + 5
        while sum(isinstance(m, ManualControl) for _, m in list(robot.received)) < 800:
            assert time.monotonic() < deadline
            time.sleep(0.02)
        stats = robot.stats_of(255)[0]
        assert stats.bad_crc == 0 and stats.seq_lost == 0  # type: ignore[attr-defined]


# -- texts that are not refusals -----------------------------------------------------------

RESTART_NOTE = "LOOP_RATE: takes effect at restart"


def _with_loop_rate() -> ParamTable:
    return ParamTable(
        [
            ParamSpec("TST_P01", 1.0, "m", -100.0, 100.0, "a parameter that applies at once"),
            ParamSpec("LOOP_RATE", 200.0, "Hz", 50.0, 1000.0, "applies at restart", "int"),
        ]
    )


def _broadcast_note(endpoint: Endpoint) -> None:
    for msg in statustext_messages(RESTART_NOTE, Severity.NOTICE):
        endpoint.send(msg, None)


@pytest.mark.parametrize("when", ["before", "after"])
def test_an_accepted_set_with_a_notice_succeeds(robot_factory: Robots, when: str) -> None:
    """The robot accepts a restart-only parameter and says so in a broadcast NOTICE."""
    robots: list[Any] = []
    queued: list[str] = []

    def changed(name: str, value: float) -> None:
        if name != "LOOP_RATE":
            return
        if when == "before":
            _broadcast_note(robots[0].endpoint)  # on_change runs before the echo goes out
        else:
            queued.append(name)

    def after_echo(now: float) -> None:
        while queued:
            queued.pop()
            _broadcast_note(robots[0].endpoint)

    robot = robot_factory(table=_with_loop_rate(), on_change=changed)
    robots.append(robot)
    robot.every_tick(after_echo)
    with connect(udp_url(robot)) as gcs, connect(udp_url(robot), system_id=254) as other:
        notes = other.subscribe(Statustext)
        gcs.wait_heartbeat(5.0)
        other.wait_heartbeat(5.0)
        assert gcs.param_set("LOOP_RATE", 100) == 100.0
        assert robot.table.get("LOOP_RATE") == 100.0
        assert notes.get(timeout=5.0).msg.text == RESTART_NOTE  # the NOTICE did come


@pytest.mark.parametrize("when", ["before", "after"])
def test_a_broadcast_notice_fails_no_operation_in_flight(when: str) -> None:
    """Ground station B reads LOOP_RATE while A sets it; the robot takes A's set first, so
    B hears the broadcast NOTICE while its read is in flight. Driven by hand, in that
    order, over real UDP sockets."""
    robot_link = open_link("udpin:127.0.0.1:0")
    port = robot_link.url.rpartition(":")[2]
    robot = Endpoint(robot_link, 1, 1)

    def changed(name: str, value: float) -> None:
        if when == "before":
            _broadcast_note(robot)

    server = ParamServer(_with_loop_rate(), robot.send, on_change=changed)
    a_ep = Endpoint(open_link(f"udpout:127.0.0.1:{port}"), 255, 190)
    b_ep = Endpoint(open_link(f"udpout:127.0.0.1:{port}"), 254, 190)
    a, b = ParamClient(a_ep.send), ParamClient(b_ep.send)
    try:
        get = b.start_get("LOOP_RATE", now=time.monotonic())
        put = a.start_set("LOOP_RATE", 100, now=time.monotonic())
        requests: dict[int, tuple[Peer, Message]] = {}
        deadline = time.monotonic() + 10  # a hang guard only
        while len(requests) < 2:
            assert time.monotonic() < deadline, "the robot did not get both requests"
            requests.update({m.get_srcSystem(): (p, m) for p, m in robot.poll(0.02)})
        server.on_message(*requests[255], time.monotonic())  # A's set: NOTICE, echo to all
        if when == "after":
            _broadcast_note(robot)
        server.on_message(*requests[254], time.monotonic())  # B's read
        while not (get.done and put.done):
            assert time.monotonic() < deadline, "the operations did not finish"
            for client, endpoint in ((a, a_ep), (b, b_ep)):
                for peer, msg in endpoint.poll(0.01):
                    client.on_message(peer, msg, time.monotonic())
                client.tick(time.monotonic())
        assert (put.error, put.value) == (None, 100.0)
        assert (get.error, get.value) == (None, 100.0)
    finally:
        for endpoint in (a_ep, b_ep, robot):
            endpoint.link.close()


# -- commands: probes and broken handlers --------------------------------------------------


def test_unsupported_commands_come_without_statustext(robot_factory: Robots) -> None:
    robot = robot_factory()
    with connect(udp_url(robot)) as gcs:
        texts = gcs.subscribe(Statustext)
        gcs.wait_heartbeat(5.0)
        # What QGroundControl asks a new vehicle, among others.
        for probe in (520, 512, 519, 31000):
            assert gcs.command(probe).result == Result.UNSUPPORTED
        # One more round trip: whatever came before the last ACK has reached `texts`.
        assert gcs.param_get("TST_P01") == 1.0
        assert texts.drain() == []


def test_a_handler_that_raises_gives_a_short_reason(robot_factory: Robots) -> None:
    robot = robot_factory()

    def whole_metres(peer: Peer, msg: Message) -> tuple[Result, str]:
        int(msg.param1)  # ValueError for NaN, OverflowError for inf
        return Result.ACCEPTED, ""

    def broken(peer: Peer, msg: Message) -> tuple[Result, str]:
        return {}["missing"]  # type: ignore[no-any-return]

    robot.register_handler(Cmd.DRIVE, whole_metres)
    robot.register_handler(Cmd.TURN, broken)
    with connect(udp_url(robot)) as gcs:
        gcs.wait_heartbeat(5.0)
        assert gcs.command(Cmd.DRIVE, 2.0).accepted
        for bad in (math.nan, math.inf):
            outcome = gcs.command(Cmd.DRIVE, bad)
            assert outcome.result == Result.FAILED
            assert outcome.reason == "MAV_CMD_BALANCE_DRIVE: bad parameters"
        outcome = gcs.command(Cmd.TURN)
        assert (outcome.result, outcome.reason) == (
            Result.FAILED,
            "MAV_CMD_BALANCE_TURN: internal error",
        )
