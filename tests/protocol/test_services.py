"""The sans-I/O services, joined through real pack/parse on a virtual clock.

Every message goes through the sans-I/O endpoint core's ``pack`` and ``receive`` (so
headers, sequence numbers and float32 rounding are real, and no socket is opened); only
time is virtual, which makes the seeded loss runs exact and fast. Checked against the
parameter table, handler call counts and the MAVLink conventions the services promise.
"""

from __future__ import annotations

import math
import random
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import pytest

from protocol.endpoint import EndpointCore
from protocol.errors import ParamError
from protocol.links import Peer
from protocol.messages import (
    MAV_AUTOPILOT_GENERIC,
    MAV_AUTOPILOT_INVALID,
    MAV_TYPE_GCS,
    MAV_TYPE_GROUND_ROVER,
    CommandAck,
    CommandLong,
    Message,
    ParamSet,
    ParamValue,
    Result,
    Severity,
    Statustext,
)
from protocol.params import ParamSpec, ParamTable
from protocol.services import (
    CommandClient,
    CommandServer,
    HeartbeatService,
    ParamClient,
    ParamServer,
    Remote,
    StatustextAssembler,
    StatustextIds,
    decode_name,
    float32,
    statustext_messages,
)

GCS = Peer("udp", "127.0.0.1:40001")
ROBOT = Peer("udp", "127.0.0.1:14550")


class Service(Protocol):
    def on_message(self, peer: Peer, msg: Message, now: float) -> None: ...
    def tick(self, now: float) -> None: ...


def specs(count: int = 30) -> list[ParamSpec]:
    out = [
        ParamSpec(f"TST_P{k:02d}", float(k % 100), "m", -100.0, 100.0, f"parameter {k}")
        for k in range(count - 1)
    ]
    out.append(ParamSpec("TST_MODE", 1.0, "", 0.0, 5.0, "an integer parameter", "int"))
    return out


class Wire:
    """A robot side and a ground-station side joined by pack/feed, dropping frames at
    random (``loss``, seeded) and delivering the rest one step later."""

    def __init__(self, rng: random.Random, loss: float = 0.0, step: float = 0.01):
        self.now = 0.0
        self.step = step
        self.rng = rng
        self.loss = loss
        self.robot_ep = EndpointCore(1, 1)
        self.gcs_ep = EndpointCore(255, 190)
        self.to_robot: deque[bytes] = deque()
        self.to_gcs: deque[bytes] = deque()
        self.robot: list[Service] = []
        self.gcs: list[Service] = []
        self.sent_by_robot: list[tuple[Message, Peer | None]] = []

    def robot_send(self, msg: Message, peer: Peer | None) -> None:
        self.sent_by_robot.append((msg, peer))
        data = self.robot_ep.pack(msg)
        if peer in (None, GCS) and self.rng.random() >= self.loss:
            self.to_gcs.append(data)

    def gcs_send(self, msg: Message, peer: Peer | None) -> None:
        data = self.gcs_ep.pack(msg)
        if self.rng.random() >= self.loss:
            self.to_robot.append(data)

    def run(self, until: Callable[[], bool], limit: float = 600.0) -> None:
        """Advance virtual time until ``until()``; fail after ``limit`` virtual s."""
        start = self.now
        while not until():
            assert self.now - start < limit, "not done in virtual time"
            self.pump()

    def deliver(self, msg: Message) -> Message:
        """``msg`` from the ground station, as the robot decodes it."""
        (got,) = self.robot_ep.receive(GCS, self.gcs_ep.pack(msg), self.now)
        return got

    def pump(self) -> None:
        to_robot, self.to_robot = self.to_robot, deque()
        to_gcs, self.to_gcs = self.to_gcs, deque()
        for data in to_robot:
            for msg in self.robot_ep.receive(GCS, data, self.now):
                for service in self.robot:
                    service.on_message(GCS, msg, self.now)
        for data in to_gcs:
            for msg in self.gcs_ep.receive(ROBOT, data, self.now):
                for service in self.gcs:
                    service.on_message(ROBOT, msg, self.now)
        self.now += self.step
        for service in (*self.robot, *self.gcs):
            service.tick(self.now)


def robot_services(
    wire: Wire,
    table: ParamTable | None = None,
    validate: Callable[[str, float], None] | None = None,
    on_change: Callable[[str, float], None] | None = None,
) -> tuple[CommandServer, ParamServer]:
    ids = StatustextIds()
    commands = CommandServer(wire.robot_send, system_id=1, component_id=1, text_ids=ids)
    params = ParamServer(
        table or ParamTable(specs()),
        wire.robot_send,
        on_change,
        validate,
        system_id=1,
        component_id=1,
        max_per_tick=5,
        text_ids=ids,
    )
    wire.robot += [commands, params]
    return commands, params


def gcs_services(wire: Wire) -> tuple[CommandClient, ParamClient]:
    commands = CommandClient(
        wire.gcs_send,
        system_id=255,
        component_id=190,
        target_system=1,
        target_component=1,
    )
    params = ParamClient(wire.gcs_send, target_system=1, target_component=1)
    wire.gcs += [commands, params]
    return commands, params


def counting(calls: list[Sequence[float]], result: Result, reason: str = "") -> Any:
    def handler(peer: Peer, msg: Message) -> tuple[Result, str]:
        assert peer == GCS  # handlers are told who asked
        calls.append((msg.param1, msg.param2))
        return result, reason

    return handler


# -- STATUSTEXT ----------------------------------------------------------------------------


@pytest.mark.parametrize("length", [0, 1, 49, 50, 51, 100, 230])
def test_long_texts_travel_in_chunks_and_come_back_whole(length: int) -> None:
    text = "".join(chr(ord("a") + k % 26) for k in range(length))
    sender = EndpointCore(1, 1)
    receiver = EndpointCore(255, 190)
    parts = statustext_messages(text, text_id=77)
    assert all(len(decode_name(p._text_raw)) <= 50 for p in parts)
    assembler = StatustextAssembler()
    data = b"".join(map(sender.pack, parts))
    results = [assembler.feed(m) for m in receiver.receive(ROBOT, data, 0.0)]
    assert results[:-1] == [None] * (len(parts) - 1)
    assert results[-1] == text


def test_statustext_messages_choose_the_id() -> None:
    ids = StatustextIds()
    (short,) = statustext_messages("x" * 50, Severity.NOTICE, ids=ids)
    assert (short.text, short.id, short.severity) == ("x" * 50, 0, Severity.NOTICE)
    first = statustext_messages("y" * 51, ids=ids)
    second = statustext_messages("z" * 120, ids=ids)
    assert [m.id for m in first] == [1, 1] and [m.id for m in second] == [2, 2, 2]
    assert [m.chunk_seq for m in second] == [0, 1, 2]
    # Without a StatustextIds, the id comes from the text: no state kept between calls.
    a, b, c = (statustext_messages(t) for t in ("w" * 80, "w" * 80, "v" * 80))
    assert len(a) == 2 and a[0].id != 0 and a[0].id == b[0].id != c[0].id


def test_an_explicit_text_id_forces_the_form() -> None:
    (cut,) = statustext_messages("x" * 80, Severity.WARNING, 0)  # the former call
    assert cut.text == "x" * 50 and cut.id == 0
    (named,) = statustext_messages("short", Severity.WARNING, 77)  # as a COMMAND_ACK reason
    assert named.id == 77


# -- heartbeat -----------------------------------------------------------------------------


def test_heartbeat_link_up_and_down(rng: random.Random) -> None:
    wire = Wire(rng, step=0.05)
    changes: list[tuple[int, bool]] = []

    def record(remote: Remote) -> None:
        changes.append((remote.system_id, remote.up))

    robot = HeartbeatService(
        wire.robot_send,
        mav_type=MAV_TYPE_GROUND_ROVER,
        autopilot=MAV_AUTOPILOT_GENERIC,
        system_id=1,
        component_id=1,
    )
    gcs = HeartbeatService(
        wire.gcs_send,
        mav_type=MAV_TYPE_GCS,
        autopilot=MAV_AUTOPILOT_INVALID,
        system_id=255,
        component_id=190,
        on_change=record,
    )
    wire.robot.append(robot)
    wire.gcs.append(gcs)
    wire.run(lambda: wire.now >= 10.0)
    beats = [m for m, _ in wire.sent_by_robot]
    assert 10 <= len(beats) <= 11  # 1 Hz
    assert gcs.is_up(1) and robot.is_up(255) and not gcs.is_up(2)
    assert gcs.heartbeat_of(1).type == MAV_TYPE_GROUND_ROVER
    wire.robot.remove(robot)  # the robot goes silent
    silent_at = wire.now
    wire.run(lambda: not gcs.is_up(1))
    assert 3.5 - 1.0 < wire.now - silent_at <= 3.5 + 0.1  # 3.5 s after the last beat
    assert changes == [(1, True), (1, False)]
    wire.robot.append(robot)
    wire.run(lambda: gcs.is_up(1))
    assert changes[-1] == (1, True)


# -- commands ------------------------------------------------------------------------------


def test_command_accepted_runs_its_handler_once(rng: random.Random) -> None:
    wire = Wire(rng)
    server, _ = robot_services(wire)
    client, _ = gcs_services(wire)
    calls: list[Sequence[float]] = []
    server.register(44102, counting(calls, Result.ACCEPTED))
    op = client.start(44102, (0.5, 2.0), now=wire.now)
    wire.run(lambda: op.done)
    assert op.outcome is not None and op.outcome.accepted and op.outcome.attempts == 1
    assert calls == [(0.5, 2.0)]


def test_refusal_comes_with_the_robot_reason(rng: random.Random) -> None:
    wire = Wire(rng)
    server, _ = robot_services(wire)
    client, _ = gcs_services(wire)
    reason = "cannot balance: the robot is lying on its side; stand it up within 25 deg first"
    server.register(44100, counting([], Result.DENIED, reason))
    op = client.start(44100, now=wire.now)
    wire.run(lambda: op.done)
    assert op.outcome is not None
    assert (op.outcome.result, op.outcome.reason) == (Result.DENIED, reason)
    texts = [m for m, _ in wire.sent_by_robot if isinstance(m, Statustext)]
    acks = [m for m, _ in wire.sent_by_robot if isinstance(m, CommandAck)]
    assert len(texts) == 2 and all(t.id == acks[0].result_param2 != 0 for t in texts)


def test_unknown_command_is_unsupported(rng: random.Random) -> None:
    wire = Wire(rng)
    robot_services(wire)
    client, _ = gcs_services(wire)
    op = client.start(31337, now=wire.now)
    wire.run(lambda: op.done)
    assert op.outcome is not None and op.outcome.result == Result.UNSUPPORTED
    assert op.outcome.reason == ""
    # Ground stations probe commands at connect time: the ACK says it, no text.
    assert [type(m) for m, _ in wire.sent_by_robot] == [CommandAck]


def test_a_resend_is_answered_without_running_the_handler_again() -> None:
    sent: list[tuple[Message, Peer | None]] = []
    server = CommandServer(lambda m, p: sent.append((m, p)), system_id=1, component_id=1)
    calls: list[Sequence[float]] = []
    server.register(44104, counting(calls, Result.ACCEPTED))
    gcs = EndpointCore(255, 190)
    robot = EndpointCore(1, 1)

    def deliver(confirmation: int, x: float) -> None:
        frame = gcs.pack(CommandLong(1, 1, 44104, confirmation, x, 0, 0, 0, 0, 0, math.nan))
        (msg,) = robot.receive(GCS, frame, 100.0)
        server.on_message(GCS, msg, 100.0)

    deliver(0, 2.0)
    deliver(1, 2.0)  # the ACK was lost: the client resends
    deliver(2, 2.0)
    assert calls == [(2.0, 0.0)]
    deliver(1, 3.0)  # a different target is a different command
    deliver(0, 3.0)  # confirmation 0 is always a new command
    assert calls == [(2.0, 0.0), (3.0, 0.0), (3.0, 0.0)]
    acks = [m for m, p in sent if isinstance(m, CommandAck)]
    assert len(acks) == 5 and all(a.result == Result.ACCEPTED for a in acks)
    assert all(p == GCS for _, p in sent)  # replies go to the requester only


def test_commands_through_30_percent_loss_take_effect_exactly_once(rng: random.Random) -> None:
    wire = Wire(rng, loss=0.3)
    server, _ = robot_services(wire)
    client, _ = gcs_services(wire)
    calls: list[Sequence[float]] = []
    server.register(44104, counting(calls, Result.ACCEPTED))
    attempts = 0
    for k in range(60):
        op = client.start(44104, (float(k),), tries=30, timeout=0.2, now=wire.now)
        wire.run(lambda op=op: op.done)
        assert op.outcome is not None and op.outcome.accepted, k
        attempts += op.outcome.attempts
    assert calls == [(float(k), 0.0) for k in range(60)]
    assert attempts > 60  # the loss did force resends


def test_no_ack_after_all_tries(rng: random.Random) -> None:
    wire = Wire(rng, loss=1.0)
    robot_services(wire)
    client, _ = gcs_services(wire)
    op = client.start(44100, tries=3, timeout=0.5, now=wire.now)
    wire.run(lambda: op.done)
    assert op.outcome is not None and op.outcome.result is None
    assert op.outcome.attempts == 3
    assert "no COMMAND_ACK after 3 tries" in op.outcome.describe()


# -- parameters: server --------------------------------------------------------------------


def values_sent(wire: Wire) -> list[tuple[Message, Peer | None]]:
    return [(m, p) for m, p in wire.sent_by_robot if isinstance(m, ParamValue)]


def test_list_is_paced_and_numbered(rng: random.Random) -> None:
    wire = Wire(rng)
    _, server = robot_services(wire)
    table = server.table
    server.on_message(GCS, wire.deliver(_list_request()), wire.now)
    server.tick(0.0)
    assert len(values_sent(wire)) == 5  # max_per_tick
    for _ in range(10):
        server.tick(0.0)
    sent = values_sent(wire)
    assert len(sent) == len(table)
    assert [m.param_index for m, _ in sent] == list(range(len(table)))
    assert {m.param_count for m, _ in sent} == {len(table)}
    assert [decode_name(m.param_id) for m, _ in sent] == [s.name for s in table.specs]
    assert all(p == GCS for _, p in sent)


def _list_request() -> Message:
    from protocol.messages import ParamRequestList

    return ParamRequestList(1, 1)


def _set(wire: Wire, server: ParamServer, name: bytes, value: float) -> None:
    server.on_message(GCS, wire.deliver(ParamSet(1, 1, name, value, 9)), wire.now)


def test_param_set_validation(rng: random.Random) -> None:
    wire = Wire(rng)
    changes: list[tuple[str, float]] = []

    def validate(name: str, value: float) -> None:
        if name == "TST_P05" and value < 0:
            raise ParamError("TST_P05: must not be negative while balancing")

    _, server = robot_services(
        wire, validate=validate, on_change=lambda n, v: changes.append((n, v))
    )
    table = server.table

    def last(count: int) -> list[tuple[Message, Peer | None]]:
        return wire.sent_by_robot[-count:]

    _set(wire, server, b"TST_P01", 12.5)
    ((echo, to),) = last(1)
    assert isinstance(echo, ParamValue) and echo.param_value == 12.5 and to is None  # broadcast
    assert table.get("TST_P01") == 12.5 and changes == [("TST_P01", 12.5)]

    _set(wire, server, b"TST_P01", 12.5)  # unchanged: echoed, no change reported
    assert len(changes) == 1

    for raw, value, why in [
        (b"TST_P02", 1000.0, "TST_P02: 1000 is outside the range -100 .. 100 m"),
        (b"TST_P02", math.nan, "TST_P02: nan is not a finite number"),
        (b"TST_P02", math.inf, "TST_P02: inf is not a finite number"),
        (b"TST_MODE", 2.5, "TST_MODE: 2.5 is not a whole number"),
        (b"TST_P05", -1.0, "TST_P05: must not be negative while balancing"),
    ]:
        _set(wire, server, raw, value)
        (text, to_a), (echo, to_b) = last(2)
        name = raw.decode()
        assert isinstance(text, Statustext) and text.text == why
        assert isinstance(echo, ParamValue) and echo.param_value == float32(table.get(name))
        assert to_a == to_b == GCS  # a refusal goes to the requester only
    assert len(changes) == 1

    before = len(wire.sent_by_robot)
    _set(wire, server, b"TST_P1", 1.0)  # unknown name: a reason, and no PARAM_VALUE
    sent = wire.sent_by_robot[before:]
    assert {type(m) for m, _ in sent} == {Statustext}  # two chunks of one text
    assembler = StatustextAssembler()
    texts = [
        assembler.feed(m)
        for m in wire.gcs_ep.receive(ROBOT, b"".join(wire.robot_ep.pack(m) for m, _ in sent), 0.0)
    ]
    assert texts[-1] is not None
    assert texts[-1].startswith("unknown parameter 'TST_P1'; did you mean TST_P")

    _set(wire, server, b"TST_P03\x00\x00\x00\x00\x00\x00\x00\x00\x00", 3.5)  # NUL padded
    _set(wire, server, b"TST_PARAM_16CHAR"[:16], 1.0)  # 16 characters, no NUL at all
    assert table.get("TST_P03") == 3.5


def test_param_read_by_name_and_index(rng: random.Random) -> None:
    from protocol.messages import ParamRequestRead

    wire = Wire(rng)
    _, server = robot_services(wire)
    for request in (
        ParamRequestRead(1, 1, b"TST_P07", -1),
        ParamRequestRead(1, 1, b"", 7),
        ParamRequestRead(1, 1, b"", 99),
        ParamRequestRead(1, 1, b"NOPE", -1),
        ParamRequestRead(2, 1, b"TST_P07", -1),  # for another system: ignored
    ):
        server.on_message(GCS, wire.deliver(request), wire.now)
    (a, _), (b, _), (c, _), (d, _) = wire.sent_by_robot
    assert decode_name(a.param_id) == decode_name(b.param_id) == "TST_P07"
    assert a.param_index == b.param_index == 7 and a.param_value == 7.0
    assert c.text == "parameter index 99 out of range 0..29"
    assert d.text == "unknown parameter 'NOPE'"


# -- parameters: client --------------------------------------------------------------------


def test_list_through_30_percent_loss_is_complete(rng: random.Random) -> None:
    wire = Wire(rng, loss=0.3)
    _, server = robot_services(wire, table=ParamTable(specs(120)))
    _, client = gcs_services(wire)
    op = client.start_list(tries=30, timeout=0.2, now=wire.now)
    wire.run(lambda: op.done)
    assert op.error is None
    assert op.values == pytest.approx(server.table.values())
    assert op.count == 120


def test_set_through_30_percent_loss_verifies(rng: random.Random) -> None:
    wire = Wire(rng, loss=0.3)
    _, server = robot_services(wire)
    _, client = gcs_services(wire)
    for k in range(40):
        value = rng.uniform(-100, 100)
        op = client.start_set(f"TST_P{k % 29:02d}", value, tries=30, timeout=0.2, now=wire.now)
        wire.run(lambda op=op: op.done)
        assert op.error is None and op.value == float32(value)
        assert server.table.get(f"TST_P{k % 29:02d}") == float32(value)


def test_refused_set_reports_the_reason(rng: random.Random) -> None:
    wire = Wire(rng)
    robot_services(wire)
    _, client = gcs_services(wire)
    op = client.start_set("TST_P02", 500.0, now=wire.now)
    wire.run(lambda: op.done)
    assert op.error == "TST_P02: 500 is outside the range -100 .. 100 m"
    assert op.value is None or op.value == 2.0
    unknown = client.start_set("QQQ", 1.0, now=wire.now)
    wire.run(lambda: unknown.done)
    assert unknown.error == "unknown parameter 'QQQ'"
    get = client.start_get("QQQ", now=wire.now)
    wire.run(lambda: get.done)
    assert get.error == "unknown parameter 'QQQ'"
    good = client.start_get("TST_P04", now=wire.now)
    wire.run(lambda: good.done)
    assert good.error is None and good.value == 4.0


class StubbornServer:
    """A server that answers every PARAM_SET with its old value and no reason."""

    def __init__(self, send: Callable[[Message, Peer | None], None]):
        self.send = send
        self.sets = 0

    def on_message(self, peer: Peer, msg: Message, now: float) -> None:
        if isinstance(msg, ParamSet):
            self.sets += 1
            self.send(ParamValue(msg._param_id_raw, 1.0, 9, 1, 0), peer)

    def tick(self, now: float) -> None:
        pass


def test_set_without_reason_retries_then_reports_the_value_kept(rng: random.Random) -> None:
    wire = Wire(rng)
    stubborn = StubbornServer(wire.robot_send)
    wire.robot.append(stubborn)
    _, client = gcs_services(wire)
    op = client.start_set("TST_P01", 2.0, tries=3, timeout=1.0, now=wire.now)
    wire.run(lambda: op.done)
    assert stubborn.sets == 3
    assert op.error == "TST_P01: the robot holds 1, not 2, after 3 tries"


def test_names_longer_than_16_are_refused_before_sending(rng: random.Random) -> None:
    wire = Wire(rng)
    _, client = gcs_services(wire)
    with pytest.raises(ParamError, match="longer than 16"):
        client.start_set("A_NAME_OF_17_CHAR", 1.0, now=wire.now)


class TextingServer:
    """Answers PARAM_SET and PARAM_REQUEST_READ with a STATUSTEXT naming the parameter,
    then (``answer``) the requested value, the old value 1.0, or nothing."""

    def __init__(self, send: Callable[[Message, Peer | None], None], severity: int, answer: str):
        self.send = send
        self.severity = severity
        self.answer = answer
        self.requests = 0

    def on_message(self, peer: Peer, msg: Message, now: float) -> None:
        from protocol.messages import ParamRequestRead

        if not isinstance(msg, ParamSet | ParamRequestRead):
            return
        self.requests += 1
        name = decode_name(msg.param_id)
        for text in statustext_messages(f"{name}: check the wheel radius", self.severity):
            self.send(text, None)
        requested = msg.param_value if isinstance(msg, ParamSet) else 1.0
        value = {"requested": requested, "old": 1.0}.get(self.answer)
        if value is not None:
            self.send(ParamValue(msg._param_id_raw, value, 9, 1, 0), None)

    def tick(self, now: float) -> None:
        pass


TEXT = "TST_P01: check the wheel radius"


@pytest.mark.parametrize(
    ("severity", "answer", "error", "requests"),
    [
        # The echo carries the requested value: a success, whatever the text says.
        (Severity.WARNING, "requested", None, 1),
        (Severity.NOTICE, "requested", None, 1),
        # Another value, after a serious enough text: refused, with that reason.
        (Severity.WARNING, "old", TEXT, 1),
        (Severity.ERROR, "old", TEXT, 1),
        # A NOTICE is no reason: an echo without one is resent, then reported.
        (Severity.NOTICE, "old", "TST_P01: the robot holds 1, not 2, after 3 tries", 3),
        # No PARAM_VALUE at all (an unknown name): the reason, if it was serious enough.
        (Severity.WARNING, "none", TEXT, 1),
        (Severity.INFO, "none", "TST_P01: no PARAM_VALUE after 3 tries", 3),
    ],
)
def test_set_outcome_follows_the_echo_and_serious_texts_only(
    rng: random.Random, severity: int, answer: str, error: str | None, requests: int
) -> None:
    wire = Wire(rng)
    server = TextingServer(wire.robot_send, severity, answer)
    wire.robot.append(server)
    _, client = gcs_services(wire)
    op = client.start_set("TST_P01", 2.0, tries=3, timeout=1.0, now=wire.now)
    wire.run(lambda: op.done)
    assert op.error == error
    assert server.requests == requests
    if error is None:
        assert op.value == 2.0


@pytest.mark.parametrize(
    ("severity", "answer", "error"),
    [
        (Severity.WARNING, "requested", None),
        (Severity.CRITICAL, "none", TEXT),
        (Severity.NOTICE, "none", "TST_P01: no PARAM_VALUE after 3 requests"),
    ],
)
def test_get_succeeds_when_a_value_arrives_whatever_the_texts(
    rng: random.Random, severity: int, answer: str, error: str | None
) -> None:
    wire = Wire(rng)
    wire.robot.append(TextingServer(wire.robot_send, severity, answer))
    _, client = gcs_services(wire)
    op = client.start_get("TST_P01", tries=3, timeout=1.0, now=wire.now)
    wire.run(lambda: op.done)
    assert op.error == error
    if error is None:
        assert op.value == 1.0


# -- heartbeat: a bounded table of remotes -------------------------------------------------


def test_remotes_long_silent_are_forgotten() -> None:
    from protocol.messages import Heartbeat

    service = HeartbeatService(lambda m, p: None, system_id=1, component_id=1)
    beat = Heartbeat(MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0, 4, 3)
    robot = EndpointCore(1, 1)

    def heard_from(peer: Peer, client: EndpointCore, now: float) -> None:
        (msg,) = robot.receive(peer, client.pack(beat), now)
        service.on_message(peer, msg, now)

    steady = Peer("udp", "127.0.0.1:40000"), EndpointCore(254, 190)
    heard_from(*steady, 0.0)
    # A ground station restarted 20 times: each run is a new UDP port, a new peer.
    for k in range(20):
        heard_from(Peer("udp", f"127.0.0.1:{40001 + k}"), EndpointCore(255, 190), 0.0)
    assert len(service.remotes()) == 21
    for step in range(1, 71):
        now = float(step)
        heard_from(*steady, now)  # this one keeps beating
        service.tick(now)
        if step == 10:
            remotes = service.remotes()
            assert len(remotes) == 21  # down, but still listed for a while
            assert [r.system_id for r in remotes if r.up] == [254]
    (only,) = service.remotes()
    assert only.system_id == 254 and only.up
