"""The project's own commands as processes, for the benchmarks and the end-to-end tests.

A `sim serve` robot on a port (or pty) the system chooses (:class:`Serve`), a
groundstation command left running with its output in a file (:class:`Command`), and
one on a pseudo-terminal of its own, as a person runs it (:class:`Terminal`). Each is
stopped by its own handle within bounded time. What was waited for and did not come is
a :class:`Failed`, an AssertionError, so that in a test it reads as the failure it is.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import pty
import re
import select
import signal
import struct
import subprocess
import sys
import termios
import threading
import time
from pathlib import Path

from protocol.links import reaching_url

#: How long a process may take to start (s): a loaded machine imports slowly.
START_S = 60.0


class Failed(AssertionError):
    """A process did not do what it was waited for: it exited, or the time ran out."""


def gs_command(url: str | None, *args: str, key: Path | None = None) -> list[str]:
    """``groundstation [--connect url] [--key key] args...`` as this interpreter runs it."""
    cmd = [sys.executable, "-m", "groundstation.cli"]
    if url is not None:
        cmd += ["--connect", url]
    if key is not None:
        cmd += ["--key", str(key)]
    return [*cmd, *args]


class Serve:
    """A `sim serve` process (on ``listen``, or on a new pty, carrying what a line of
    ``baud`` would when that is given); ``url`` reaches it.

    Its stderr goes to ``errors`` if given (and is then shown when it does not start).
    """

    def __init__(
        self,
        *args: str,
        listen: str = "udpin:127.0.0.1:0",
        pty: bool = False,
        baud: int | None = None,
        errors: Path | None = None,
        start_s: float = START_S,
    ):
        pty = pty or baud is not None
        where = ["--pty"] if pty else ["--listen", listen]
        if baud is not None:
            where += ["--baud", str(baud)]
        self.errors = errors
        with contextlib.ExitStack() as stack:
            err = stack.enter_context(open(errors, "w")) if errors else subprocess.DEVNULL
            self.proc = subprocess.Popen(
                gs_command(None, "sim", "serve", *where, *args),
                stdout=subprocess.PIPE,
                stderr=err,
                text=True,
            )
        assert self.proc.stdout is not None
        ready, _, _ = select.select([self.proc.stdout], [], [], start_s)
        line = self.proc.stdout.readline() if ready else ""
        # Port 0 lets the system choose; the banner names what was bound.
        found = re.search(r"serving on (\S+)", line)
        if not found:
            self.stop()
            raise Failed(f"sim serve did not start: {line!r} {self.error_text()}")
        self.where = found.group(1)
        self.url = self.where if pty else reaching_url(self.where)
        if baud is not None:
            self.url = f"{self.where},{baud}"

    def error_text(self) -> str:
        """What it wrote on stderr so far ("" when that was not kept)."""
        return self.errors.read_text() if self.errors else ""

    def kill(self) -> float:
        """SIGKILL; the wall-clock time of the kill."""
        at = time.time()
        self.proc.kill()
        self.proc.wait(10)
        return at

    def stop(self) -> None:
        """SIGTERM, then SIGKILL if it has not ended within 20 s."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.communicate(timeout=5)


class Command:
    """A long-running groundstation command (record, status --watch), output to ``out``."""

    def __init__(self, url: str, *args: str, out: Path, key: Path | None = None):
        self.out = out
        with open(out, "w") as sink:
            self.proc = subprocess.Popen(
                gs_command(url, *args, key=key), stdout=sink, stderr=subprocess.STDOUT, text=True
            )

    def text(self) -> str:
        return self.out.read_text()

    def wait_for(self, needle: str, timeout: float = START_S) -> None:
        """Until ``needle`` shows in its output; Failed if it exits or the time runs out."""
        end = time.monotonic() + timeout
        while needle not in self.text():
            if self.proc.poll() is not None or time.monotonic() > end:
                raise Failed(f"{needle!r} never came: {self.text()}")
            time.sleep(0.02)

    def kill(self) -> float:
        """SIGKILL; the wall-clock time of the kill."""
        at = time.time()
        self.proc.kill()
        self.proc.wait(10)
        return at

    def close(self) -> None:
        """Killed if still running (the end of a run that failed midway)."""
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)

    def finish(self, sig: int = signal.SIGINT, timeout: float = 30.0) -> int:
        """Stop it with ``sig``; its exit status. Failed (and killed) if it does not stop."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(5)
            raise Failed(f"it did not stop: {self.text()}") from None


class Terminal:
    """``groundstation args...`` on a new pty of ``cols`` x ``rows``, its controlling
    terminal (closing the master end hangs it up, as closing a terminal window does);
    what it drew is kept, and the terminal's modes before it started."""

    def __init__(self, *args: str, cols: int = 120, rows: int = 36):
        self.master, self.slave = pty.openpty()
        fcntl.ioctl(self.slave, termios.TIOCSWINSZ, struct.pack("HHHH", rows, cols, 0, 0))
        self.modes_before = termios.tcgetattr(self.slave)
        self.proc = subprocess.Popen(
            gs_command(None, *args),
            stdin=self.slave,
            stdout=self.slave,
            stderr=self.slave,
            start_new_session=True,
            # The pty becomes the controlling terminal, as in a terminal window.
            preexec_fn=lambda: fcntl.ioctl(0, termios.TIOCSCTTY, 0),
        )
        self._out = bytearray()
        self._lock = threading.Lock()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        while True:
            try:
                data = os.read(self.master, 65536)
            except OSError:
                return
            if not data:
                return
            with self._lock:
                self._out += data

    @property
    def output(self) -> str:
        with self._lock:
            return self._out.decode(errors="replace")

    def wait_for(self, needle: str, timeout: float = START_S) -> None:
        """Until ``needle`` shows on the terminal; Failed if it exits or the time runs out."""
        end = time.monotonic() + timeout
        while needle not in self.output:
            if self.proc.poll() is not None or time.monotonic() > end:
                raise Failed(f"{needle!r} never showed:\n{self.output[-3000:]}")
            time.sleep(0.05)

    def type(self, keys: bytes, seconds: float = 0.0, every: float = 1 / 30) -> None:
        """Type ``keys`` once, or repeated every ``every`` s for ``seconds`` (a held key)."""
        end = time.monotonic() + seconds
        while True:
            os.write(self.master, keys)
            if time.monotonic() >= end:
                return
            time.sleep(every)

    def hang_up(self) -> None:
        """Close the terminal: the kernel sends SIGHUP to the process."""
        os.close(self.master)
        self.master = -1

    def wait(self, timeout: float = 30.0) -> int:
        return self.proc.wait(timeout)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)
        for fd in (self.master, self.slave):
            if fd >= 0:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self.master = self.slave = -1
        self._reader.join(5)
