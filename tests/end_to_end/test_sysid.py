"""`groundstation sysid` against `sim serve`: refused when not balancing, run to its end
and logged, aborted by a command, by the tilt margin and by a key on its terminal.

Checked against the robot itself (the test's own ground station reads its state) and
its on-board log, read back with the log reader: what it injected is the chirp's closed
form (sim_robot.chirp) at the times it logged.
"""

from __future__ import annotations

import math
import termios
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from bench.harness import Terminal
from protocol import messages as m
from protocol.log import read_log
from sim_robot.chirp import chirp

Fixture = Callable[..., Any]
#: A short chirp: 0.5 s fade-in, a 2 s sweep from 0.5 to 4 Hz, 0.5 s fade-out.
SHORT = ("--axis", "pitch", "--magnitude", "2", "--from", "0.5", "--to", "4", "--duration", "2")
FADES = ("--fade-in", "0.5", "--fade-out", "0.5")


def test_sysid_runs_to_its_end_and_the_log_holds_what_it_injected(
    robot: Fixture, observe: Fixture, gs: Fixture, spawn: Fixture, tmp_path: Path
) -> None:
    log = tmp_path / "onboard.mcap"
    r = robot("--log", str(log))
    obs = observe(r.url)

    refused = gs(r.url, "sysid", *SHORT)
    assert refused.code == 1
    assert "not balancing (mode IDLE): send balance first" in refused.one_error()

    gs(r.url, "balance", "--wait").ok()
    out = gs(r.url, "sysid", *SHORT, *FADES, "--wait").ok()
    assert "sysid: done: chirp done after 3.0 s, holding balance" in out
    assert obs.state().mode == m.BalanceMode.BALANCE

    # Aborted by a command from another ground station: the chirp ends there, the robot
    # holds balance, the command runs.
    waiting = spawn(r.url, "sysid", *SHORT, "--duration", "30", "--wait")
    assert obs.wait_state(lambda s: s.mode == m.BalanceMode.SYSID, 30.0) is not None
    gs(r.url, "balance").ok()
    assert waiting.proc.wait(60) == 1
    assert "aborted after" in waiting.text() and "sysid: aborted by balance" in waiting.text()
    r.stop()

    logged = read_log(log, ("BALANCE_SYSID", "BALANCE_STATE"))
    sid = logged.table("BALANCE_SYSID").columns
    # The first chirp's rows: up to where the elapsed time starts again (the second).
    restarts = np.flatnonzero(np.diff(sid["elapsed"]) < 0)
    first = slice(0, int(restarts[0]) + 1)
    elapsed = sid["elapsed"][first]
    assert len(elapsed) == 3 * 200  # one a tick at 200 Hz, the fades included
    expected = [math.radians(2.0) * chirp(t, 0.5, 4.0, 0.5, 2.0, 0.5)[0] for t in elapsed]
    np.testing.assert_allclose(sid["injected"][first], expected, atol=1e-6)  # float32 wire
    assert set(sid["axis"]) == {int(m.SysidAxis.PITCH)}
    texts = [t.text for t in logged.texts]
    assert any(t.startswith("sysid: pitch chirp 2 deg, 0.5 .. 4 Hz over 2 s") for t in texts)
    assert "sysid: done after 3.0 s, holding balance" in texts
    assert any(t.startswith("sysid: aborted by balance after") for t in texts)
    # The demand beside the torque applied, on every state.
    state = logged.table("BALANCE_STATE").columns
    assert np.any(state["torque_demand_left"] != 0.0)


def test_the_tilt_margin_aborts_sysid(robot: Fixture, observe: Fixture, gs: Fixture) -> None:
    r = robot("--set", "SID_TILT_MAX=3")
    obs = observe(r.url)
    gs(r.url, "balance", "--wait").ok()
    hard = ("--axis", "position", "--magnitude", "0.3", "--from", "1", "--to", "1")
    failed = gs(r.url, "sysid", *hard, "--duration", "5", "--fade-in", "0", "--wait")
    assert failed.code == 1
    line = failed.one_error()
    assert "aborted after" in line and "SID_TILT_MAX 3" in line
    assert obs.state().mode == m.BalanceMode.BALANCE


def test_a_key_aborts_sysid_wait_and_gives_the_terminal_back(
    robot: Fixture, observe: Fixture, gs: Fixture
) -> None:
    r = robot()
    obs = observe(r.url)
    gs(r.url, "balance", "--wait").ok()
    t = Terminal("--connect", r.url, "sysid", *SHORT, "--duration", "30", "--wait")
    try:
        t.wait_for("chirp ", timeout=60.0)
        t.type(b"x")
        assert t.wait(60.0) == 1
        assert "sysid: aborted (a key)" in t.output
        assert "sysid: aborted by balance after" in t.output  # the robot's own word
        assert termios.tcgetattr(t.slave) == t.modes_before
    finally:
        t.close()
    assert obs.state().mode == m.BalanceMode.BALANCE
