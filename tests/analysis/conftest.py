"""Logs from real runs, made once per test session.

- ``scenario_log``: `sim scenario fig17` (lockstep, DC motors, noise, a shaped move).
- ``recording``: a ground-station recording of the real-time robot over loopback UDP
  through a relay that drops 3 % of the frames (seeded), with a KF_R change mid-run,
  across a restart of the robot (a new robot on the same port: its clock starts again).
- ``idle_log``: a robot left on its stand for 600 s with KF_COMP off: the filter's model
  holds exactly, so the right Q and R are known from the sensor noise parameters.
"""

from __future__ import annotations

import contextlib
import math
import random
import selectors
import socket
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from protocol import messages as m
from protocol.client import Connection, Subscription
from protocol.log import LogWriter
from protocol.params import from_values
from sim_robot.params import RobotParams

DROP = 0.03
DROP_SEED = 8
IDLE_SECONDS = 600.0
IDLE_SEED = 3
IDLE_OVERRIDES = {"KF_COMP": 0.0, "SIM_NOISE": 1.0, "SIM_GYR_RW": 0.005}


@pytest.fixture(scope="session")
def scenario_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from sim_robot.onboard_log import write_scenario_log
    from sim_robot.scenarios import run_scenario

    path = tmp_path_factory.mktemp("scenario") / "fig17.mcap"
    write_scenario_log(path, run_scenario("fig17", seed=0))
    return path


class DroppingRelay:
    """A UDP relay on loopback that drops each robot-to-ground frame with probability
    ``loss`` (seeded): telemetry lost on the way, as on a radio link."""

    def __init__(self, upstream_port: int, loss: float, seed: int) -> None:
        self.upstream = ("127.0.0.1", upstream_port)
        self.loss = loss
        self._rng = random.Random(seed)
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", 0))
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind(("127.0.0.1", 0))
        self.port: int = self.front.getsockname()[1]
        self.dropped = 0
        self._client: tuple[str, int] | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="dropping-relay")
        self._thread.start()

    def _run(self) -> None:
        with selectors.DefaultSelector() as sel:
            sel.register(self.front, selectors.EVENT_READ, "up")
            sel.register(self.back, selectors.EVENT_READ, "down")
            while not self._stop.is_set():
                for key, _ in sel.select(0.02):
                    sock: socket.socket = key.fileobj  # type: ignore[assignment]
                    try:
                        data, addr = sock.recvfrom(65536)
                        if key.data == "up":
                            self._client = addr
                            self.back.sendto(data, self.upstream)
                        elif self._rng.random() < self.loss:
                            self.dropped += 1
                        elif self._client is not None:
                            self.front.sendto(data, self._client)
                    except OSError:
                        continue

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        assert not self._thread.is_alive()
        self.front.close()
        self.back.close()


def _record(sub: Subscription, log: LogWriter, seconds: float, robot_clock: bool = True) -> int:
    """Write what arrives until the robot's own clock has run ``seconds`` from the first
    BALANCE_STATE seen here (``robot_clock`` False: wall seconds, while no robot runs),
    within a bounded deadline: the log holds the same robot time on a slow machine."""
    deadline = time.monotonic() + (10.0 * seconds + 10.0 if robot_clock else seconds)
    first: int | None = None
    n = 0
    while time.monotonic() < deadline:
        for item in sub.drain():
            log.write(
                item.msg,
                int(item.time * 1e9),
                raw=bytes(item.msg.get_msgbuf()),
                peer=str(item.peer),
            )
            n += 1
            if robot_clock and isinstance(item.msg, m.BalanceState):
                now = int(item.msg.time_usec)
                first = now if first is None or now < first else first
                if now - first >= seconds * 1e6:
                    return n
        time.sleep(0.02)
    assert not robot_clock, f"the robot's clock did not run {seconds} s"
    return n


@dataclass(frozen=True)
class Recording:
    path: Path
    dropped: int
    kf_r_set: float


@pytest.fixture(scope="session")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Recording]:
    from sim_robot.realtime import running_robot

    path = tmp_path_factory.mktemp("recording") / "recording.mcap"
    # Truth at every tick, so the re-filtering's error is measured at every sample.
    params = from_values(RobotParams, {"TEL_TRUTH_HZ": 200.0})
    first = contextlib.ExitStack()
    _server, url = first.enter_context(running_robot(params, seed=1))
    port = int(url.rsplit(":", 1)[1])
    relay = DroppingRelay(port, DROP, DROP_SEED)
    try:
        with Connection(f"udpout:127.0.0.1:{relay.port}") as gcs:
            sub = gcs.subscribe()
            gcs.wait_heartbeat(10)
            values = gcs.param_list()
            with LogWriter(path, source="test recording", clock="unix", params=values) as log:
                assert gcs.command(m.Cmd.BALANCE).accepted
                _record(sub, log, 2.5)
                value = gcs.param_set("KF_R", 0.2)
                _record(sub, log, 1.5)
                # The robot restarts: a new one on the same port, its clock from zero.
                first.close()
                _record(sub, log, 0.3, robot_clock=False)
                with running_robot(params, seed=2, listen=f"udpin:127.0.0.1:{port}"):
                    _record(sub, log, 1.5)
                    assert gcs.command(m.Cmd.BALANCE).accepted
                    _record(sub, log, 2.0)
    finally:
        first.close()
        relay.close()
    yield Recording(path, relay.dropped, value)


@dataclass(frozen=True)
class IdleLog:
    path: Path
    q_angle: float
    q_bias: float
    r: float
    """The noise the filter's model should have (KF_ units), from the sensor noise."""


@pytest.fixture(scope="session")
def idle_log(tmp_path_factory: pytest.TempPathFactory) -> IdleLog:
    from sim_robot.lockstep import Robot
    from sim_robot.onboard_log import open_onboard_log

    params = from_values(RobotParams, IDLE_OVERRIDES)
    robot = Robot(params, IDLE_SEED, theta0_rad=math.radians(3.0), start="idle")
    tel = robot.run(round(IDLE_SECONDS * params.loop_rate_hz))
    path = tmp_path_factory.mktemp("idle") / "idle.mcap"
    with open_onboard_log(path, params, {"mode": "lockstep", "seed": str(IDLE_SEED)}) as log:
        log.write_columns(tel)
    deg2 = (math.pi / 180.0) ** 2
    dt = 1.0 / params.loop_rate_hz
    # Held still: the angle walks only with the gyro's white noise, the bias with its
    # random walk, and the accelerometer angle carries its noise over g.
    return IdleLog(
        path,
        q_angle=params.sim_gyr_noise**2 * dt / deg2,
        q_bias=params.sim_gyr_rw**2 / deg2,
        r=(params.sim_acc_noise / params.sim_g_m_s2) ** 2 / deg2,
    )
