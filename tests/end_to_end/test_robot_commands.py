"""The robot commands as a user types them, against `sim serve`, over UDP, TCP and a pty.

Each command runs as its own `groundstation` process while the test's observer (a second
ground station) reads the simulator's truth, so every check is of the robot itself,
not of what the command says about it.
"""

from __future__ import annotations

import json
import math
import socket
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from groundstation.session import Session
from protocol import messages as m
from protocol.signing import write_key

# The fixtures of conftest.py: robot(...) starts `sim serve`, gs(url, *args) runs a
# command to its end, spawn(url, *args) starts one, observe(url) is the test's own
# ground station.
Fixture = Callable[..., Any]
#: The bound on a command left running (s): far beyond what it takes, however loaded.
COMMAND_S = 90.0


def test_every_command_over_udp_moves_the_robot(
    robot: Fixture, observe: Fixture, gs: Fixture
) -> None:
    r = robot()
    obs = observe(r.url)

    gs(r.url, "balance", "--wait").ok()
    state = obs.state()
    assert state.mode == m.BalanceMode.BALANCE and abs(obs.truth().theta) < math.radians(3)

    x0 = obs.truth().x
    out = gs(r.url, "forward", "--distance", "0.5", "--wait").ok()
    assert "forward: done" in out
    assert obs.truth().x == pytest.approx(x0 + 0.5, abs=0.04)

    yaw0 = obs.state().yaw_ref
    gs(r.url, "turn", "left", "--angle", "90", "--wait").ok()
    assert math.degrees(obs.truth().yaw - yaw0) == pytest.approx(90.0, abs=3.0)

    x1 = obs.truth().x
    gs(r.url, "back", "--distance", "0.2", "--wait").ok()
    assert obs.truth().x == pytest.approx(x1 - 0.2, abs=0.04)

    gs(r.url, "goto", "0.8", "--wait").ok()
    assert obs.truth().x == pytest.approx(0.8, abs=0.04)

    # Refused, with the robot's reason, and nothing changes.
    refused = gs(r.url, "pitch", "40")
    assert refused.code == 1 and "outside" in refused.one_error()
    assert obs.state().mode == m.BalanceMode.BALANCE

    gs(r.url, "pitch", "3", "--wait").ok()
    assert math.degrees(obs.state().pitch_ref) == pytest.approx(3.0, abs=0.01)
    gs(r.url, "balance", "--wait").ok()  # brake and hold again

    # Motors off off the stand: the robot falls, and motion is refused until it is stood
    # up again (sim reset, a person's hands on a real robot).
    gs(r.url, "stop", "--wait").ok()
    lying = obs.wait_state(lambda s: abs(s.pitch) > math.radians(60), 10.0)
    assert lying is not None, "the robot did not fall over with its motors off"
    refused = gs(r.url, "goto", "-0.4")
    assert refused.code == 1 and "not balancing" in refused.one_error()
    refused = gs(r.url, "balance")
    assert refused.code == 1 and "stand it up" in refused.one_error()
    out = gs(r.url, "sim", "reset", "--balance").ok()
    assert "stands at 0 deg" in out and "balance: done" in out
    assert obs.state().mode == m.BalanceMode.BALANCE
    assert abs(obs.truth().theta) < math.radians(5)


@pytest.mark.parametrize("transport", ["tcp", "pty"])
def test_commands_over_tcp_and_a_shared_serial_line(
    transport: str, robot: Fixture, observe: Fixture, gs: Fixture
) -> None:
    r = robot(pty=True) if transport == "pty" else robot(listen="tcpin:127.0.0.1:0")
    # On the pty the observer holds the device; every command below reaches the robot
    # through its relay, as a second terminal would.
    obs = observe(r.url)
    gs(r.url, "balance", "--wait").ok()
    gs(r.url, "goto", "0.8", "--wait").ok()
    assert obs.truth().x == pytest.approx(0.8, abs=0.04)
    refused = gs(r.url, "pitch", "40")
    assert refused.code == 1 and "outside" in refused.one_error()
    status = json.loads(gs(r.url, "status", "--json").ok())
    assert status["mode"] == "BALANCE" and status["x_m"] == pytest.approx(0.8, abs=0.04)
    # A rate measured from what arrived (how much, depends on this machine's load).
    assert status["link"]["rates_hz"]["BALANCE_STATE"] > 0
    if transport == "pty":
        assert "shared by another ground station" in status["url"]


def test_status_watch_prints_one_json_object_a_line_while_others_command(
    robot: Fixture, gs: Fixture, spawn: Fixture
) -> None:
    r = robot()
    gs(r.url, "balance", "--wait").ok()
    watcher = spawn(r.url, "status", "--watch", "--json", "--interval", "0.3")
    watcher.wait_for('"mode"')
    gs(r.url, "goto", "0.3", "--wait").ok()
    assert watcher.finish() == 0
    rows = [json.loads(line) for line in watcher.text().splitlines()]
    assert len(rows) >= 3
    assert {"BALANCE", "GOTO"} <= {row["mode"] for row in rows}
    assert rows[-1]["x_m"] == pytest.approx(0.3, abs=0.05)
    assert all(row["link"]["up"] for row in rows)


def test_a_wait_fails_at_once_when_another_command_replaces_its_motion(
    robot: Fixture, gs: Fixture, spawn: Fixture
) -> None:
    """goto 1 --wait, and from another terminal goto -0.2: the mode stays GOTO, and the
    first goto fails (exit 1) as the robot's reference turns, not at its timeout."""
    r = robot()
    gs(r.url, "balance", "--wait").ok()
    first = spawn(r.url, "goto", "1", "--wait")
    first.wait_for("to go")
    gs(r.url, "goto", "-0.2").ok()
    assert first.proc.wait(COMMAND_S) == 1, first.text()
    assert "goto: replaced by another command" in first.text()
    assert "not done within" not in first.text()


def test_a_lost_link_ends_a_wait_and_a_watch_with_exit_3(
    robot: Fixture, gs: Fixture, spawn: Fixture
) -> None:
    """The ground station holding a shared serial line exits: a waiting goto and a
    status --watch reached through its relay both say that the link is lost; the goto
    ends (exit 3) and the watch goes on, exiting 3 when it ends without the link."""
    r = robot(pty=True)
    holder = Session(r.url, command="test holder")  # the commands go through its relay
    try:
        holder.connection.wait_heartbeat(30)
        gs(r.url, "balance", "--wait").ok()
        watch = spawn(r.url, "status", "--watch", "--interval", "0.5")
        watch.wait_for("robot ")
        goto = spawn(r.url, "goto", "5", "--wait")  # about 17 s of driving
        goto.wait_for("to go")
    finally:
        holder.close()
    assert goto.proc.wait(COMMAND_S) == 3, goto.text()
    assert "goto: the link is lost: nothing from the robot" in goto.text()
    assert "not done within" not in goto.text()
    watch.wait_for("groundstation: link lost: nothing from the robot")
    assert watch.proc.poll() is None  # still watching for it to come back
    assert watch.finish() == 3
    assert "groundstation: error: the link is lost" in watch.text()


def test_nobody_answering_exits_3_saying_what_to_check(
    robot: Fixture, gs: Fixture, tmp_path: Path
) -> None:
    r = robot()
    r.stop()
    ran = gs(r.url, "balance")
    assert ran.code == 3
    line = ran.one_error()
    assert r.url in line and "sim serve" in line

    # A robot that signs, asked without a key, and with the wrong one.
    key, other = tmp_path / "robot.key", tmp_path / "other.key"
    write_key(key)
    write_key(other)
    signed = robot("--key", str(key))
    ran = gs(signed.url, "balance")
    assert ran.code == 3 and "--key" in ran.one_error()
    ran = gs(signed.url, "balance", key=other)
    assert ran.code == 3 and "wrong signature" in ran.one_error()
    gs(signed.url, "balance", key=key).ok()


def test_bad_input_is_one_line_and_its_exit_status(gs: Fixture, tmp_path: Path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        ran = gs(f"udpin:127.0.0.1:{port}", "balance")
        assert ran.code == 3 and "already in use" in ran.one_error()
    cases = [
        (["--connect", "bogus:1:2"], ["balance"], 2, "bogus"),
        (["--connect", "/dev/does-not-exist,57600"], ["balance"], 3, "/dev/does-not-exist"),
        ([], ["goto", "abc"], 2, "valid number"),
        ([], ["turn", "up"], 2, "up"),
        # A drive without a distance has no end to wait for; nothing is sent.
        ([], ["forward", "--wait"], 2, "--wait needs --distance"),
        ([], ["back", "--speed", "0.2", "--wait"], 2, "--wait needs --distance"),
        ([], ["record", "/nonexistent-folder/x.mcap"], 2, "/nonexistent-folder"),
        ([], ["param", "save", str(tmp_path)], 2, "is a folder"),
        ([], ["--key", str(tmp_path / "missing.key"), "balance"], 2, "missing.key"),
    ]
    for top, args, code, needle in cases:
        ran = gs(None, *top, *args)
        assert ran.code == code, (args, ran.err)
        assert needle in ran.one_error(), (args, ran.err)
