"""The ground station end to end: `sim serve` and `groundstation` commands as processes.

Each robot is a `sim serve` subprocess on a port (or pty) the system chooses, stopped by
its own handle; each command is a `python -m groundstation.cli` process, as a user runs
it, with a deadline (bench/harness.py's processes, which the benchmarks share). Observers
in the test process reach the robot with the protocol's own Connection, a second
implementation of what the commands print.
"""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from bench.harness import Command, Serve, gs_command
from groundstation.session import Session
from protocol import messages as m

COMMAND_S = 90.0


@pytest.fixture
def robot(tmp_path: Path) -> Iterator[Callable[..., Serve]]:
    """Start `sim serve` robots (``listen=`` a URL, or ``pty=True``, with ``baud=`` a pty
    that carries what a serial line of that baud would); all are stopped."""
    started: list[Serve] = []

    def start(
        *args: str, listen: str = "udpin:127.0.0.1:0", pty: bool = False, baud: int | None = None
    ) -> Serve:
        errors = tmp_path / f"serve-{len(started)}.stderr"
        r = Serve(*args, listen=listen, pty=pty, baud=baud, errors=errors)
        started.append(r)
        return r

    yield start
    for r in started:
        r.stop()


@dataclass
class Ran:
    """A finished command: exit status, stdout, stderr, wall time."""

    code: int
    out: str
    err: str
    seconds: float

    def one_error(self) -> str:
        """The one line a refused or failed command printed on stderr (no traceback)."""
        assert "Traceback" not in self.err, self.err
        lines = [ln for ln in self.err.splitlines() if ln.strip()]
        assert len(lines) == 1, self.err
        assert lines[0].startswith("groundstation: error:"), lines[0]
        return lines[0]

    def ok(self) -> str:
        """stdout, once the command is known to have exited 0."""
        assert self.code == 0, f"exit {self.code}: {self.out}\n{self.err}"
        return self.out


def run_gs(url: str | None, *args: str, timeout: float = COMMAND_S, key: Path | None = None) -> Ran:
    """Run ``groundstation [--connect url] [--key key] args...`` to its end."""
    start = time.monotonic()
    proc = subprocess.run(
        gs_command(url, *args, key=key), capture_output=True, text=True, timeout=timeout
    )
    return Ran(proc.returncode, proc.stdout, proc.stderr, time.monotonic() - start)


@pytest.fixture
def gs() -> Callable[..., Ran]:
    """``gs(url, *args, key=None)``: run a groundstation command as a process."""
    return run_gs


@pytest.fixture
def spawn(tmp_path: Path) -> Iterator[Callable[..., Command]]:
    """``spawn(url, *args)``: start a groundstation command; each is stopped at the end."""
    started: list[Command] = []

    def start(url: str, *args: str, key: Path | None = None) -> Command:
        s = Command(url, *args, out=tmp_path / f"cmd-{len(started)}.out", key=key)
        started.append(s)
        return s

    yield start
    for s in started:
        s.close()


class Observer:
    """The test's own ground station on the robot's truth: a Session, so that on a serial
    line it holds the device and the commands under test share it through its relay."""

    def __init__(self, url: str):
        self.session = Session(url, command="test observer")
        self.conn = self.session.connection
        self.conn.wait_heartbeat(30)

    def latest(self, cls: type[Any], timeout: float = 5.0) -> Any:
        sub = self.conn.subscribe(cls)
        try:
            return sub.get(timeout).msg
        finally:
            self.conn.unsubscribe(sub)

    def truth(self) -> Any:
        return self.latest(m.BalanceTruth)

    def state(self) -> Any:
        return self.latest(m.BalanceState)

    def wait_state(self, pred: Callable[[Any], bool], timeout: float) -> Any:
        """The first BALANCE_STATE for which ``pred`` holds, or None after ``timeout`` s."""
        sub = self.conn.subscribe(m.BalanceState)
        try:
            end = time.monotonic() + timeout
            while time.monotonic() < end:
                state = sub.get(timeout).msg
                if pred(state):
                    return state
            return None
        finally:
            self.conn.unsubscribe(sub)

    def wait_robot_s(self, seconds: float, timeout: float | None = None) -> Any:
        """Wait until the robot's own clock has run ``seconds`` from its state now; the
        state then. Bounded (``timeout``, by default ten times ``seconds`` plus 10 s)."""
        t0 = self.state().time_usec
        due = t0 + round(seconds * 1e6)
        limit = 10.0 * seconds + 10.0 if timeout is None else timeout
        state = self.wait_state(lambda s: s.time_usec >= due, limit)
        assert state is not None, f"the robot's clock did not run {seconds} s in {limit} s"
        return state

    def wait_still(self, timeout: float, still_s: float = 1.0) -> Any:
        """The first BALANCE_STATE after the position reference has stayed where it is
        for ``still_s`` s of the robot's own time (braked to a stand), or None after
        ``timeout`` s: judged on the robot's clock, however fast this machine runs."""
        sub = self.conn.subscribe(m.BalanceState)
        try:
            end = time.monotonic() + timeout
            since: Any = None
            while time.monotonic() < end:
                state = sub.get(timeout).msg
                if since is None or state.x_ref != since.x_ref:
                    since = state
                elif (state.time_usec - since.time_usec) * 1e-6 >= still_s:
                    return state
            return None
        finally:
            self.conn.unsubscribe(sub)

    def close(self) -> None:
        self.session.close()


@pytest.fixture
def observe() -> Iterator[Callable[[str], Observer]]:
    made: list[Observer] = []

    def make(url: str) -> Observer:
        o = Observer(url)
        made.append(o)
        return o

    yield make
    for o in made:
        o.close()


class Netem:
    """A `python -m protocol.netem` process in front of a robot's udpin port."""

    def __init__(self, robot_url: str, *args: str):
        port = robot_url.rpartition(":")[2]
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "protocol.netem", "--to", f"127.0.0.1:{port}", *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()
        found = re.search(r" at (udpout:\S+) through", line)
        if not found:
            self.stop()
            raise AssertionError(f"netem did not start: {line}")
        self.url = found.group(1)
        self.summary = ""

    def stop(self) -> str:
        """Stop it; its closing counts."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            out, _ = self.proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, _ = self.proc.communicate(timeout=5)
        self.summary = out
        return out


@pytest.fixture
def netem() -> Iterator[Callable[..., Netem]]:
    started: list[Netem] = []

    def start(robot_url: str, *args: str) -> Netem:
        n = Netem(robot_url, *args)
        started.append(n)
        return n

    yield start
    for n in started:
        n.stop()
