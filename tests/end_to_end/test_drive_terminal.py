"""``groundstation drive`` and ``monitor`` as a person runs them: a process on a real
pseudo-terminal, keys typed into it, the terminal closed under it.

The pty is the process's controlling terminal, so closing its master end hangs it up as
closing a terminal window does (SIGHUP). Checked on the robot (the test's observer) and
on the terminal itself (its modes before and after).
"""

from __future__ import annotations

import base64
import json
import re
import termios
import time
from collections.abc import Callable, Iterator
from itertools import pairwise
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader

from bench.harness import Terminal
from protocol import messages as m
from protocol.log import RAW_TOPIC, log_records, read_log

Fixture = Callable[..., Any]


@pytest.fixture
def terminal() -> Iterator[Callable[..., Terminal]]:
    made: list[Terminal] = []

    def make(*args: str, cols: int = 120, rows: int = 36) -> Terminal:
        t = Terminal(*args, cols=cols, rows=rows)
        made.append(t)
        return t

    yield make
    for t in made:
        t.close()


def _balance(obs: Any) -> None:
    obs.session.command(m.Cmd.BALANCE)
    assert obs.wait_state(lambda s: s.mode == m.BalanceMode.BALANCE, 30.0) is not None


def _arrived(obs: Any, x_m: float) -> Any:
    """The robot's state once it has driven to ``x_m`` and stands (bounded wait)."""
    state = obs.wait_state(lambda s: abs(s.x - x_m) < 0.02 and abs(s.velocity) < 0.02, 30.0)
    assert state is not None, f"the robot never stood at x = {x_m} m"
    return state


def _every_tick(time_usec: Any, seen: Any) -> None:
    """A recording holds every tick the robot sent from its first to its last, and began
    before the robot arrived: the counts are the robot's, however fast this machine drew
    the screen."""
    t = [int(v) for v in time_usec]
    assert t, "no BALANCE_STATE recorded"
    assert {b - a for a, b in pairwise(t)} == {1_000_000 // 200}  # LOOP_RATE 200 Hz
    assert t[0] < seen.time_usec


def test_drive_in_a_terminal_quits_and_hangs_up_safely(
    robot: Fixture, observe: Fixture, terminal: Fixture
) -> None:
    r = robot()
    obs = observe(r.url)
    _balance(obs)

    # q: the robot holds, the terminal is given back as it was, one line says where.
    t = terminal("--connect", r.url, "drive")
    t.wait_for("HOLDING")
    x0 = obs.truth().x
    t.type(b"w", seconds=1.5)
    t.wait_for("DRIVING")
    assert obs.wait_state(lambda s: s.velocity > 0.05, 5.0) is not None
    t.type(b"q")
    assert t.wait() == 0
    assert termios.tcgetattr(t.slave) == t.modes_before
    assert "drive: sticks centred; the robot is at x" in t.output and "BALANCE" in t.output
    state = obs.wait_state(lambda s: s.mode == m.BalanceMode.BALANCE, 5.0)
    assert state is not None and obs.truth().x > x0 + 0.05

    # The terminal closed while driving: the robot stops and holds all the same.
    t = terminal("--connect", r.url, "drive")
    t.wait_for("HOLDING")
    t.type(b"\x1b[A", seconds=1.0)  # the up arrow, held
    assert obs.wait_state(lambda s: s.mode == m.BalanceMode.MANUAL and s.velocity > 0.05, 5.0)
    t.hang_up()
    code = t.wait()
    assert code == 0  # a clean end: it heard the hang-up and stopped the robot
    assert obs.wait_state(lambda s: s.mode == m.BalanceMode.BALANCE, 5.0) is not None
    # Braked to a stand: the reference still for a second of the robot's time.
    still = obs.wait_still(10.0)
    assert still is not None and still.mode == m.BalanceMode.BALANCE


def test_monitor_records_every_frame_while_it_draws(
    robot: Fixture, observe: Fixture, terminal: Fixture, tmp_path: Path
) -> None:
    r = robot()
    obs = observe(r.url)
    _balance(obs)
    path = tmp_path / "monitor.mcap"
    t = terminal("--connect", r.url, "monitor", "--record", str(path))
    t.wait_for("link up")
    obs.session.command(m.Cmd.GOTO, 0.3, 0.0)  # the plots move while it records
    arrived = _arrived(obs, 0.3)
    t.wait_for("goto: arrived")  # the screen has drawn the goto to its end
    t.type(b"q")
    assert t.wait() == 0
    assert re.search(r"recorded \d+ messages in [\d.]+ s \(\d+/s\), 0 dropped", t.output)
    contents = read_log(path)
    records = log_records(contents)
    assert not contents.truncated and contents.params["KF_R"] == pytest.approx(0.15)
    (recorder,) = [d for name, d in contents.metadata if name == "recorder"]
    assert recorder["dropped"] == "0" and int(recorder["messages"]) == len(records)
    _every_tick(contents.tables["BALANCE_STATE"].columns["time_usec"], arrived)
    # Every frame the robot sent is in the file, however the display kept up: the
    # robot's frames carry sequence numbers, and none is missing.
    parser = m.MAVLink(None)
    seqs = []
    with open(path, "rb") as f:
        for _, _, message in make_reader(f).iter_messages(topics=[RAW_TOPIC]):
            msg = parser.decode(bytearray(base64.b64decode(json.loads(message.data)["frame"])))
            if msg.get_srcSystem() == m.ROBOT_SYSID:
                seqs.append(msg.get_seq())
    assert contents.raw_frames == len(records) and seqs
    assert sum((b - a - 1) % 256 for a, b in pairwise(seqs)) == 0


def test_without_a_terminal_or_a_robot_one_line_and_the_exit_status(
    robot: Fixture, gs: Fixture, terminal: Fixture
) -> None:
    r = robot()
    ran = gs(r.url, "monitor")  # stdin and stderr are pipes here
    assert ran.code == 2 and "needs a terminal" in ran.one_error()
    r.stop()
    t = terminal("--connect", r.url, "drive")
    assert t.wait(60) == 3
    lines = [ln for ln in t.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("groundstation: error: no answer"), t.output
    assert "sim serve" in lines[0]


def test_monitor_streams_to_rerun_what_it_records(
    robot: Fixture, observe: Fixture, terminal: Fixture, tmp_path: Path
) -> None:
    from groundstation.rerun import blueprint as bp
    from groundstation.rerun import entities as e
    from groundstation.rerun.readback import summarize

    r = robot()
    obs = observe(r.url)
    _balance(obs)
    path, rrd = tmp_path / "monitor.mcap", tmp_path / "monitor.rrd"
    t = terminal("--connect", r.url, "monitor", "--record", str(path), "--rerun", f"save={rrd}")
    t.wait_for("link up")
    assert f"rerun: saving to {rrd}" in t.output
    obs.session.command(m.Cmd.GOTO, 0.3, 0.0)
    arrived = _arrived(obs, 0.3)
    obs.close()
    r.stop()  # nothing more comes: the recorder and the feed have seen the same messages
    time.sleep(0.3)
    t.type(b"q")
    assert t.wait() == 0
    found = re.search(r"rerun: ([\d,]+) messages sent, 0 dropped", t.output)
    assert found is not None, t.output[-2000:]
    contents = read_log(path)
    t_us = contents.tables["BALANCE_STATE"].columns["time_usec"]
    _every_tick(t_us, arrived)
    n_state = len(t_us)
    got = summarize(rrd)
    for entity in (e.PITCH.path, e.POSITION.path, e.TORQUE_RIGHT.path, "/world/robot"):
        assert got.rows[entity] == n_state, entity
    assert got.rows[e.MODE] >= 1 and bp.ROBOT_VIEW in {name for _cls, name in got.views}
