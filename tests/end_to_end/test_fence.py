"""The fence kept by `sim serve` over UDP loopback: a drive, the sticks (MANUAL_CONTROL
from the test, as a joystick sends it) and a mission towards a fence of 1.5 m, a return
to the start as the breach action, and a push out of the fence. The check is the
plant's truth (BALANCE_TRUTH, read by the test's observer), the robot's STATUSTEXT,
MISSION_CURRENT and SYS_STATUS, and `log summary` of the robot's on-board log and of a
recording."""

from __future__ import annotations

import json
import math
import signal
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from protocol import messages as m

Fixture = Callable[..., Any]

RADIUS_M = 1.5
MARGIN_M = 0.3  # FENCE_MARGIN's default
WAIT_S = 60.0


class Watch:
    """The truth's farthest distance from the start and the STATUSTEXTs, from the
    moment it is made (the observer's subscriptions keep every message)."""

    def __init__(self, obs: Any):
        self.conn = obs.conn
        self.truth = obs.conn.subscribe(m.BalanceTruth)
        self.texts = obs.conn.subscribe(m.Statustext)
        self.farthest = 0.0
        self.said: list[str] = []

    def _drain(self) -> None:
        for got in self.truth.drain():
            self.farthest = max(self.farthest, math.hypot(got.msg.north, got.msg.east))
        for got in self.texts.drain():
            self.said.append(got.msg.text)

    def until_said(self, start: str, timeout: float = WAIT_S) -> str:
        """The first STATUSTEXT that begins with ``start`` (failing after ``timeout`` s)."""
        end = time.monotonic() + timeout
        while True:
            self._drain()
            for text in self.said:
                if text.startswith(start):
                    self.said.remove(text)
                    return text
            assert time.monotonic() < end, f"no {start!r} in {self.said}"
            time.sleep(0.05)

    def settle(self, obs: Any) -> None:
        """Until the robot stands (its reference still for 1 s of its own time)."""
        assert obs.wait_still(WAIT_S) is not None
        self._drain()

    def close(self) -> None:
        self.conn.unsubscribe(self.truth)
        self.conn.unsubscribe(self.texts)


def _radius(obs: Any) -> float:
    """The robot's distance from the start, as its LOCAL_POSITION_NED has it (m)."""
    at = obs.latest(m.LocalPositionNed)
    return math.hypot(at.x, at.y)


def test_drive_sticks_and_mission_stop_at_the_fence(
    robot: Fixture, gs: Fixture, observe: Fixture, tmp_path: Path
) -> None:
    log = tmp_path / "onboard.mcap"
    r = robot("--log", str(log))
    obs = observe(r.url)
    gs(r.url, "balance", "--wait").ok()
    gs(r.url, "fence", "set", "--radius", str(RADIUS_M)).ok()
    watch = Watch(obs)
    edge = RADIUS_M - MARGIN_M

    # A drive without end near DRV_SPEED_MAX: held at the edge, ahead.
    gs(r.url, "forward", "--speed", "0.75").ok()
    text = watch.until_said("fence: edge at")
    assert text.endswith(", hold"), text
    watch.settle(obs)
    assert edge - 0.1 < watch.farthest <= RADIUS_M
    assert obs.state().mode == m.BalanceMode.BALANCE

    # Full stick forward after a half turn, streamed at 20 Hz as a joystick does: held at
    # the edge behind the start.
    gs(r.url, "turn", "left", "--angle", "180", "--wait").ok()
    watch.farthest = 0.0
    end = time.monotonic() + WAIT_S
    sticks = m.ManualControl(m.ROBOT_SYSID, 1000, 0, 0, 0, 0)
    while True:
        obs.conn.send(sticks)
        watch._drain()
        if any(t.startswith("fence: edge at") for t in watch.said):
            break
        assert time.monotonic() < end, watch.said
        time.sleep(0.05)
    for _ in range(40):  # still pressing: the robot stays at the edge, one event told
        obs.conn.send(sticks)
        time.sleep(0.05)
    watch.settle(obs)
    assert sum(t.startswith("fence: edge at") for t in watch.said) == 1, watch.said
    watch.until_said("fence: edge at")
    at = obs.latest(m.LocalPositionNed)
    assert at.x < -(edge - 0.1)  # behind the start, where the half turn faced
    assert edge - 0.1 < watch.farthest <= RADIUS_M

    # A mission to a point inside the fence but beyond its edge: refused at upload
    # against the fence held, as the robot would stop short of it. Uploaded before the
    # fence (which is not checked against the mission held), it runs: the fence stops
    # the robot short of the point, and the mission pauses there.
    point = tmp_path / "near-fence.csv"
    point.write_text(f"{RADIUS_M - 0.1},0,0.5\n")
    refused = gs(r.url, "mission", "upload", str(point))
    assert refused.code == 1
    assert f"within FENCE_MARGIN {MARGIN_M:g} m" in refused.one_error()
    gs(r.url, "fence", "clear").ok()
    gs(r.url, "mission", "upload", str(point)).ok()
    gs(r.url, "fence", "set", "--radius", str(RADIUS_M)).ok()
    watch.farthest = 0.0
    gs(r.url, "mission", "start").ok()
    watch.until_said("fence: edge at")
    watch.until_said("mission paused: the fence")
    watch.settle(obs)
    assert obs.latest(m.MissionCurrent).mission_state == m.dialect.MISSION_STATE_PAUSED
    assert edge - 0.1 < watch.farthest <= RADIUS_M
    watch.close()

    r.stop()
    summary = json.loads(gs(None, "log", "summary", str(log), "--json").ok())
    fence = summary["fence"]
    assert fence["at_edge"] == 3 and fence["outside"] == 0, fence
    assert [e["action"] for e in fence["events"]] == ["hold"] * 3
    assert "fence: 3 events (3 held at the edge, 0 outside it)" in gs(
        None, "log", "summary", str(log)
    ).ok()


def test_return_to_start_as_the_breach_action(
    robot: Fixture, gs: Fixture, observe: Fixture, spawn: Fixture, tmp_path: Path
) -> None:
    """FENCE_ACTION 2: held at the edge, then back at the start; a recording of it (what
    the ground station received) has the event for `log summary`."""
    r = robot("--set", "FENCE_ACTION=2")
    recording = tmp_path / "recording.mcap"
    rec = spawn(r.url, "record", str(recording))
    rec.wait_for("recording")
    obs = observe(r.url)
    gs(r.url, "balance", "--wait").ok()
    gs(r.url, "fence", "set", "--radius", str(RADIUS_M)).ok()
    watch = Watch(obs)
    gs(r.url, "forward", "--speed", "0.5").ok()
    assert watch.until_said("fence: edge at").endswith(", return")
    watch.until_said("return to launch: the fence's action")
    watch.until_said("back at the start")
    watch.settle(obs)
    assert RADIUS_M - MARGIN_M - 0.1 < watch.farthest <= RADIUS_M
    assert _radius(obs) < 0.1
    beat = obs.latest(m.Heartbeat)
    assert beat.custom_mode & 0xFF == m.BalanceMode.BALANCE
    watch.close()
    assert rec.finish(signal.SIGINT) == 0
    fence = json.loads(gs(None, "log", "summary", str(recording), "--json").ok())["fence"]
    assert [(e["where"], e["action"]) for e in fence["events"]] == [("edge", "return")]


def test_pushed_out_of_the_fence_it_says_so_and_comes_back(
    robot: Fixture, gs: Fixture, observe: Fixture
) -> None:
    """A push (the simulator's MAV_CMD_BALANCE_PUSH) takes the robot out of a 0.5 m
    fence: the outside event, SYS_STATUS's GEOFENCE health bit clear meanwhile (how
    MAVProxy and ArduPilot tell a breach), and the hold brings it back inside."""
    r = robot()
    obs = observe(r.url)
    gs(r.url, "balance", "--wait").ok()
    gs(r.url, "fence", "set", "--radius", "0.5").ok()
    watch = Watch(obs)
    health = obs.conn.subscribe(m.SysStatus)
    assert obs.conn.command(m.Cmd.PUSH, 30.0, 0.3).result == m.Result.ACCEPTED
    assert watch.until_said("fence: outside at").endswith(", hold")
    # Back inside, by the robot's own position, and standing there.
    end = time.monotonic() + WAIT_S
    while _radius(obs) >= 0.45:
        assert time.monotonic() < end, "never back inside the fence"
    watch.settle(obs)
    geofence = m.dialect.MAV_SYS_STATUS_GEOFENCE
    assert obs.latest(m.SysStatus).onboard_control_sensors_health & geofence
    bits = [got.msg.onboard_control_sensors_health for got in health.drain()]
    obs.conn.unsubscribe(health)
    assert any(not b & geofence for b in bits), "the breach never showed in SYS_STATUS"
    assert watch.farthest > 0.5
    watch.close()
