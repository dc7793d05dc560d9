"""Fixtures of the protocol tests: a robot-side stub and a lossy UDP proxy (the seeds are
tests/conftest.py's).

Everything here runs on loopback, and every thread and socket it starts is stopped by its
own handle when the fixture ends.
"""

from __future__ import annotations

import random
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import pytest

from protocol.endpoint import AcceptUnsigned, Endpoint
from protocol.links import Link, Peer, open_link, open_pty_pair
from protocol.messages import (
    MAV_AUTOPILOT_GENERIC,
    MAV_TYPE_GROUND_ROVER,
    ROBOT_COMPID,
    ROBOT_SYSID,
    Message,
    Result,
)
from protocol.netem import Impairments, NetemProxy
from protocol.params import ParamSpec, ParamTable
from protocol.services import (
    CommandHandler,
    CommandServer,
    HeartbeatService,
    ParamServer,
    StatustextIds,
)


def demo_specs(count: int = 40) -> list[ParamSpec]:
    """A parameter declaration like the robot's: ``count`` floats in [-100, 100], one int."""
    specs = [
        ParamSpec(f"TST_P{k:02d}", float(k), "m", -100.0, 100.0, f"test parameter {k}")
        for k in range(count - 1)
    ]
    specs.append(ParamSpec("TST_MODE", 1.0, "", 0.0, 5.0, "an integer parameter", "int"))
    return specs


@dataclass
class RobotStub:
    """The robot's side of the protocol (heartbeat, commands, parameters) in a thread.

    ``handler_calls`` counts how often each command handler ran, by command id.
    """

    url: str
    key: bytes | None = None
    accept_unsigned: AcceptUnsigned | None = None
    table: ParamTable = field(default_factory=lambda: ParamTable(demo_specs()))
    max_per_tick: int = 8
    validate: Callable[[str, float], None] | None = None
    on_change: Callable[[str, float], None] | None = None
    handler_calls: dict[int, int] = field(default_factory=dict)
    received: list[tuple[Peer, Message]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.link: Link
        self.pty_path = ""
        if self.url == "pty":
            self.link, self.pty_path = open_pty_pair()
        else:
            self.link = open_link(self.url)
        self.endpoint = Endpoint(
            self.link, ROBOT_SYSID, ROBOT_COMPID, self.key, accept_unsigned=self.accept_unsigned
        )
        send = self.endpoint.send
        ids = StatustextIds()
        self.heartbeat = HeartbeatService(
            send,
            mav_type=MAV_TYPE_GROUND_ROVER,
            autopilot=MAV_AUTOPILOT_GENERIC,
            system_id=ROBOT_SYSID,
            component_id=ROBOT_COMPID,
        )
        self.commands = CommandServer(
            send, system_id=ROBOT_SYSID, component_id=ROBOT_COMPID, text_ids=ids
        )
        self.text_ids = ids
        self.params = ParamServer(
            self.table,
            send,
            on_change=self.on_change,
            validate=self.validate,
            system_id=ROBOT_SYSID,
            component_id=ROBOT_COMPID,
            max_per_tick=self.max_per_tick,
            text_ids=ids,
        )
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._extra: list[Callable[[float], None]] = []
        self._thread = threading.Thread(target=self._run, name="robot-stub", daemon=True)

    def register(self, command: int, result: Result, reason: str = "") -> None:
        """A handler that counts its calls and answers ``result`` with ``reason``."""

        def handler(peer: Peer, msg: Message) -> tuple[Result, str]:
            self.handler_calls[command] = self.handler_calls.get(command, 0) + 1
            return result, reason

        self.register_handler(command, handler)

    def register_handler(self, command: int, handler: CommandHandler) -> None:
        with self._lock:
            self.commands.register(command, handler)

    def every_tick(self, action: Callable[[float], None]) -> None:
        with self._lock:
            self._extra.append(action)

    def _run(self) -> None:
        while not self._stop.is_set():
            batch = self.endpoint.poll(0.005)
            now = time.monotonic()
            with self._lock:
                for peer, msg in batch:
                    self.received.append((peer, msg))
                    self.heartbeat.on_message(peer, msg, now)
                    self.commands.on_message(peer, msg, now)
                    self.params.on_message(peer, msg, now)
                self.heartbeat.tick(now)
                self.commands.tick(now)
                self.params.tick(now)
                for action in self._extra:
                    action(now)

    @property
    def port(self) -> int:
        return int(self.link.url.rpartition(":")[2])

    def stats_of(self, system_id: int) -> list[object]:
        """The endpoint counters of the peers that sent messages from ``system_id``."""
        with self._lock:
            peers = {p for p, m in self.received if m.get_srcSystem() == system_id}
        stats = self.endpoint.stats()
        return [stats[p] for p in peers]

    def start(self) -> RobotStub:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        assert not self._thread.is_alive(), "robot stub thread did not stop"
        self.link.close()


@pytest.fixture
def robot_factory() -> Iterator[Callable[..., RobotStub]]:
    """Start RobotStubs; each is stopped at the end of the test."""
    started: list[RobotStub] = []

    def make(url: str = "udpin:127.0.0.1:0", **kwargs: object) -> RobotStub:
        robot = RobotStub(url, **kwargs)  # type: ignore[arg-type]
        started.append(robot)
        return robot.start()

    yield make
    for robot in started:
        robot.stop()


class LossyUdpProxy(NetemProxy):
    """The project's netem with loss alone, each way, seeded from the test's ``rng``.

    The client sends to :attr:`port`; each client gets its own socket towards
    ``upstream``, so the server sees the proxy as its peer. One datagram is one MAVLink
    frame on our UDP links, so this drops frames. Drops in each direction are counted.
    """

    def __init__(self, upstream: tuple[str, int], loss: float, rng: random.Random):
        super().__init__(upstream, Impairments(loss=loss), seed=rng.getrandbits(64))

    @property
    def dropped(self) -> dict[str, int]:
        return {way: s.dropped for way, s in self.stats().items()}

    @property
    def forwarded(self) -> dict[str, int]:
        return {way: s.sent for way, s in self.stats().items()}


@pytest.fixture
def lossy_proxy() -> Iterator[Callable[[tuple[str, int], float, random.Random], LossyUdpProxy]]:
    proxies: list[LossyUdpProxy] = []

    def make(upstream: tuple[str, int], loss: float, rng: random.Random) -> LossyUdpProxy:
        proxy = LossyUdpProxy(upstream, loss, rng)
        proxies.append(proxy)
        return proxy

    yield make
    for proxy in proxies:
        proxy.stop()
