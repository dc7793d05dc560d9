"""The services through netem's impairments, on a virtual clock: 20 % and 40 % loss each
way, 50 ms of jitter that reorders, and duplicated frames.

The robot's and the ground station's services are joined by the sans-I/O endpoint
core's real pack and receive (so sequence numbers, duplicate detection and float32
rounding are real) and by :class:`~protocol.netem.Impairer`, the proxy's own decisions;
only time is virtual, so each seeded run is exact and takes a fraction of a second. The
client runs with the ground station's own settings (:mod:`protocol.client`): a resend
every 0.25 s and a deadline. Checked against the robot's handler calls and parameter table.
"""

from __future__ import annotations

import heapq
import itertools
import math
import random
from collections.abc import Callable

import pytest

from protocol.client import ANSWER_DEADLINE_S, LIST_DEADLINE_S, RESEND_S
from protocol.endpoint import EndpointCore
from protocol.links import Peer
from protocol.messages import Cmd, Message, Result
from protocol.netem import Impairer, Impairments
from protocol.params import ParamSpec, ParamTable
from protocol.services import (
    CommandClient,
    CommandServer,
    ParamClient,
    ParamServer,
    StatustextIds,
    float32,
)

GCS = Peer("udp", "127.0.0.1:40001")
ROBOT = Peer("udp", "127.0.0.1:14550")
TICK_S = 0.005  # the robot's 200 Hz loop


def robot_specs(count: int = 61) -> list[ParamSpec]:
    """As many parameters as the robot has, in [-100, 100]."""
    return [
        ParamSpec(f"TST_P{k:02d}", float(k), "m", -100.0, 100.0, f"parameter {k}")
        for k in range(count)
    ]


class LossyWire:
    """Robot and ground station joined through two Impairers, on a virtual clock that
    advances one robot tick at a time."""

    def __init__(self, rng: random.Random, impairments: Impairments):
        self.now = 0.0
        self.robot_ep = EndpointCore(1, 1)
        self.gcs_ep = EndpointCore(255, 190)
        self.up = Impairer(impairments, random.Random(rng.getrandbits(64)))
        self.down = Impairer(impairments, random.Random(rng.getrandbits(64)))
        self._due: list[tuple[float, int, bool, bytes]] = []
        self._order = itertools.count()
        ids = StatustextIds()
        self.table = ParamTable(robot_specs())
        self.commands = CommandServer(self.robot_send, system_id=1, component_id=1)
        self.params = ParamServer(
            self.table, self.robot_send, system_id=1, component_id=1, text_ids=ids
        )
        self.command_client = CommandClient(self.gcs_send)
        self.param_client = ParamClient(self.gcs_send)

    def _queue(self, impairer: Impairer, to_robot: bool, data: bytes) -> None:
        for at, payload in impairer.admit(data, self.now):
            heapq.heappush(self._due, (at, next(self._order), to_robot, payload))

    def robot_send(self, msg: Message, peer: Peer | None) -> None:
        self._queue(self.down, False, self.robot_ep.pack(msg))

    def gcs_send(self, msg: Message, peer: Peer | None) -> None:
        self._queue(self.up, True, self.gcs_ep.pack(msg))

    def step(self) -> None:
        self.now += TICK_S
        while self._due and self._due[0][0] <= self.now:
            _, _, to_robot, data = heapq.heappop(self._due)
            if to_robot:
                for msg in self.robot_ep.receive(GCS, data, self.now):
                    self.commands.on_message(GCS, msg, self.now)
                    self.params.on_message(GCS, msg, self.now)
            else:
                for msg in self.gcs_ep.receive(ROBOT, data, self.now):
                    self.command_client.on_message(ROBOT, msg, self.now)
                    self.param_client.on_message(ROBOT, msg, self.now)
        self.commands.tick(self.now)
        self.params.tick(self.now)
        self.command_client.tick(self.now)
        self.param_client.tick(self.now)

    def run(self, done: Callable[[], bool], limit: float = 120.0) -> float:
        """Virtual seconds until ``done()``; fails past ``limit``."""
        start = self.now
        while not done():
            assert self.now - start < limit, "not done in virtual time"
            self.step()
        return self.now - start


def impaired(loss: float) -> Impairments:
    return Impairments(loss=loss, jitter_s=0.05, duplicate=0.05)


LOSSES = [0.2, 0.4]


@pytest.mark.parametrize("loss", LOSSES)
def test_the_list_completes_well_within_its_deadline(rng: random.Random, loss: float) -> None:
    wire = LossyWire(rng, impaired(loss))
    op = wire.param_client.start_list(
        now=wire.now, tries=None, timeout=RESEND_S, deadline=LIST_DEADLINE_S
    )
    took = wire.run(lambda: op.done)
    assert op.error is None
    assert op.values == pytest.approx(wire.table.values())
    # MAVProxy took about 5 s for 60 parameters at 20 % loss, 13-25 s at 40 %.
    assert took < (5.0 if loss < 0.3 else 13.0)


@pytest.mark.parametrize("loss", LOSSES)
def test_every_command_is_acknowledged_and_runs_once(rng: random.Random, loss: float) -> None:
    wire = LossyWire(rng, impaired(loss))
    calls: list[float] = []

    def goto(peer: Peer, msg: Message) -> tuple[Result, str]:
        calls.append(msg.param1)
        return Result.ACCEPTED, ""

    wire.commands.register(Cmd.GOTO, goto)
    resent = 0
    for k in range(60):
        op = wire.command_client.start(
            Cmd.GOTO,
            (float(k),),
            now=wire.now,
            tries=None,
            timeout=RESEND_S,
            deadline=ANSWER_DEADLINE_S,
        )
        wire.run(lambda op=op: op.done)
        assert op.outcome is not None and op.outcome.accepted, k
        resent += op.outcome.attempts - 1
    assert calls == [float(k) for k in range(60)]  # each once, in order
    assert resent > 10  # the loss did force resends
    assert wire.robot_ep.stats()[GCS].duplicates > 0  # ... and duplicates came


@pytest.mark.parametrize("loss", LOSSES)
def test_the_same_command_again_runs_again(rng: random.Random, loss: float) -> None:
    """Ten identical relative turns are ten turns: the instance number in param7 tells a
    new one whose first try was lost from a resend of the one before."""
    wire = LossyWire(rng, impaired(loss))
    calls: list[tuple[float, float]] = []

    def turn(peer: Peer, msg: Message) -> tuple[Result, str]:
        calls.append((msg.param1, msg.param2))
        return Result.ACCEPTED, ""

    wire.commands.register(Cmd.TURN, turn)
    first_lost = 0
    for _ in range(60):
        sent = wire.up.stats.dropped
        op = wire.command_client.start(
            Cmd.TURN,
            (10.0, 360.0),
            now=wire.now,
            tries=None,
            timeout=RESEND_S,
            deadline=ANSWER_DEADLINE_S,
        )
        first_lost += wire.up.stats.dropped > sent
        wire.run(lambda op=op: op.done)
        assert op.outcome is not None and op.outcome.accepted
    assert calls == [(10.0, 360.0)] * 60
    assert first_lost > 5  # the case that needs the instance number did occur


@pytest.mark.parametrize("loss", LOSSES)
def test_arm_and_disarm_in_a_row_each_get_their_own_answer(rng: random.Random, loss: float) -> None:
    """Both are COMMAND_LONG 400: the ACK of a resent arm must not end the disarm."""
    wire = LossyWire(rng, impaired(loss))
    calls: list[float] = []

    def arm(peer: Peer, msg: Message) -> tuple[Result, str]:
        calls.append(msg.param1)
        return (Result.ACCEPTED, "") if msg.param1 else (Result.DENIED, "disarm refused")

    wire.commands.register(Cmd.COMPONENT_ARM_DISARM, arm)
    for k in range(40):
        want = float(k % 2 == 0)
        op = wire.command_client.start(
            Cmd.COMPONENT_ARM_DISARM,
            (want,),
            now=wire.now,
            tries=None,
            timeout=RESEND_S,
            deadline=ANSWER_DEADLINE_S,
        )
        wire.run(lambda op=op: op.done)
        assert op.outcome is not None
        assert op.outcome.result == (Result.ACCEPTED if want else Result.DENIED), k
    assert calls == [float(k % 2 == 0) for k in range(40)]


@pytest.mark.parametrize("loss", LOSSES)
def test_sets_are_verified_and_none_that_took_effect_is_reported_failed(
    rng: random.Random, loss: float
) -> None:
    wire = LossyWire(rng, impaired(loss))
    for k in range(40):
        name = f"TST_P{k % 61:02d}"
        value = rng.uniform(-100.0, 100.0)
        op = wire.param_client.start_set(
            name, value, now=wire.now, tries=None, timeout=RESEND_S, deadline=ANSWER_DEADLINE_S
        )
        wire.run(lambda op=op: op.done)
        assert op.error is None, op.error
        assert op.value == float32(value) == wire.table.get(name)
    refused = wire.param_client.start_set(
        "TST_P03", 500.0, now=wire.now, tries=None, timeout=RESEND_S, deadline=ANSWER_DEADLINE_S
    )
    wire.run(lambda: refused.done)
    assert refused.error == "TST_P03: 500 is outside the range -100 .. 100 m"
    assert wire.table.get("TST_P03") != 500.0


def test_a_deadline_ends_an_operation_nobody_answers(rng: random.Random) -> None:
    wire = LossyWire(rng, Impairments(loss=1.0))
    command = wire.command_client.start(
        Cmd.STOP, now=wire.now, tries=None, timeout=0.25, deadline=6.0
    )
    setting = wire.param_client.start_set(
        "TST_P01", 2.0, now=wire.now, tries=None, timeout=0.25, deadline=6.0
    )
    listing = wire.param_client.start_list(now=wire.now, tries=None, timeout=0.5, deadline=30.0)
    took = wire.run(lambda: command.done)
    assert math.isclose(took, 6.0, abs_tol=2 * TICK_S)
    assert command.outcome is not None and command.outcome.result is None
    assert command.outcome.attempts == 24  # one every 0.25 s
    assert command.outcome.describe() == "STOP: no COMMAND_ACK after 24 tries in 6.0 s"
    wire.run(lambda: setting.done)
    assert setting.error == "TST_P01: no PARAM_VALUE after 24 tries in 6 s"
    took = wire.run(lambda: listing.done)
    assert math.isclose(wire.now, 30.0, abs_tol=2 * TICK_S)
    assert listing.error == "no PARAM_VALUE within 30 s (60 list requests)"
