"""The ground station end to end: `sim serve` and `groundstation` commands as processes.

Each robot is a `sim serve` subprocess on a port (or pty) the system chooses, stopped by
its own handle; each command is a `python -m groundstation.cli` process, as a user runs
it, with a deadline. Observers in the test process reach the robot with the protocol's
own Connection, a second implementation of what the commands print.
"""

from __future__ import annotations

import re
import select
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from groundstation.session import Session
from protocol import messages as m
from protocol.links import reaching_url

START_S = 60.0
COMMAND_S = 90.0


class Robot:
    """A `sim serve` process; ``url`` is what a ground station opens to reach it."""

    def __init__(self, args: list[str], tmp: Path, *, pty: bool = False):
        self.errors = tmp / f"serve-{len(list(tmp.glob('serve-*')))}.stderr"
        cmd = [sys.executable, "-m", "groundstation.cli", "sim", "serve", *args]
        if pty:
            cmd.append("--pty")
        with open(self.errors, "w") as err:
            self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err, text=True)
        assert self.proc.stdout is not None
        ready, _, _ = select.select([self.proc.stdout], [], [], START_S)
        line = self.proc.stdout.readline() if ready else ""
        if not line:
            self.stop()
            raise AssertionError(f"sim serve did not start: {self.errors.read_text()}")
        where = re.search(r"serving on (\S+)", line)
        assert where, line
        self.where = where.group(1)
        self.url = self.where if pty else reaching_url(self.where)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.communicate(timeout=5)


@pytest.fixture
def robot(tmp_path: Path) -> Iterator[Callable[..., Robot]]:
    """Start `sim serve` robots (``listen=`` a URL, or ``pty=True``); all are stopped."""
    started: list[Robot] = []

    def start(*args: str, listen: str = "udpin:127.0.0.1:0", pty: bool = False) -> Robot:
        extra = [] if pty else ["--listen", listen]
        r = Robot([*extra, *args], tmp_path, pty=pty)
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


def _command(url: str | None, key: Path | None, args: tuple[str, ...]) -> list[str]:
    cmd = [sys.executable, "-m", "groundstation.cli"]
    if url is not None:
        cmd += ["--connect", url]
    if key is not None:
        cmd += ["--key", str(key)]
    return [*cmd, *args]


def run_gs(url: str | None, *args: str, timeout: float = COMMAND_S, key: Path | None = None) -> Ran:
    """Run ``groundstation [--connect url] [--key key] args...`` to its end."""
    start = time.monotonic()
    proc = subprocess.run(_command(url, key, args), capture_output=True, text=True, timeout=timeout)
    return Ran(proc.returncode, proc.stdout, proc.stderr, time.monotonic() - start)


@pytest.fixture
def gs() -> Callable[..., Ran]:
    """``gs(url, *args, key=None)``: run a groundstation command as a process."""
    return run_gs


class Started:
    """A long-running groundstation command (record, status --watch), output to a file."""

    def __init__(self, url: str, args: tuple[str, ...], out: Path, key: Path | None = None):
        self.out = out
        with open(out, "w") as sink:
            self.proc = subprocess.Popen(
                _command(url, key, args), stdout=sink, stderr=subprocess.STDOUT, text=True
            )

    def text(self) -> str:
        return self.out.read_text()

    def wait_for(self, needle: str, timeout: float = START_S) -> None:
        """Until ``needle`` shows in its output (or it exits)."""
        end = time.monotonic() + timeout
        while needle not in self.text():
            if self.proc.poll() is not None or time.monotonic() > end:
                raise AssertionError(f"{needle!r} never came: {self.text()}")
            time.sleep(0.05)

    def finish(self, sig: int = signal.SIGINT, timeout: float = 30.0) -> int:
        """Stop it with ``sig``; its exit status."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(5)
            raise AssertionError(f"it did not stop: {self.text()}") from None


@pytest.fixture
def spawn(tmp_path: Path) -> Iterator[Callable[..., Started]]:
    """``spawn(url, *args)``: start a groundstation command; each is stopped at the end."""
    started: list[Started] = []

    def start(url: str, *args: str, key: Path | None = None) -> Started:
        s = Started(url, args, tmp_path / f"cmd-{len(started)}.out", key)
        started.append(s)
        return s

    yield start
    for s in started:
        if s.proc.poll() is None:
            s.proc.kill()
            s.proc.wait(10)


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
