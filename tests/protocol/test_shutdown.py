"""The one place long-running commands take their signals, in real processes sent real
signals: the stop is asked for by the first, a second while stopping changes nothing,
a thread waiting sees it, the handlers before come back after, and a callback hands the
signal to an event loop as the dashboard's does. Checked against what each process
prints, and its exit status."""

from __future__ import annotations

import select
import signal
import subprocess
import sys
import textwrap
import threading
import time
from collections.abc import Callable, Iterator

import pytest

from protocol.shutdown import Stop

#: How long a process may take to start, or to answer a signal (s): a loaded machine.
WAIT_S = 60.0

STOPPED = textwrap.dedent(
    """
    import signal, sys, threading
    from protocol.shutdown import stop_on_signals

    def before(signum, frame):
        print("the handler before", flush=True)

    # Python's own, whatever disposition this process was started with (a parent that
    # ignores SIGINT passes that on): the block must give back what it found.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, before)
    with stop_on_signals() as stop:
        seen = []
        waiter = threading.Thread(target=lambda: seen.append(stop.wait(60.0)))
        waiter.start()
        print("ready", flush=True)
        stop.wait()
        waiter.join(60.0)
        print(f"stopping on {stop.signal.name}; a thread saw it: {seen == [True]}", flush=True)
        while stop.count < 2:  # stopping takes a while: a second signal comes meanwhile
            stop.wait(0.01)
        print(f"still stopping on {stop.signal.name}", flush=True)
    print(f"SIGINT: {signal.getsignal(signal.SIGINT) is signal.default_int_handler}", flush=True)
    print(f"SIGTERM: {signal.getsignal(signal.SIGTERM) is before}", flush=True)
    sys.exit(0)
    """
)

HANDED_TO_A_LOOP = textwrap.dedent(
    """
    import asyncio, signal
    from protocol.shutdown import on_signals

    async def main():
        loop = asyncio.get_running_loop()
        got = asyncio.Event()
        names = []

        def on_signal(sig):
            names.append(signal.Signals(sig).name)
            got.set()

        with on_signals(lambda sig: loop.call_soon_threadsafe(on_signal, sig),
                        (signal.SIGHUP, signal.SIGTERM, signal.SIGINT)):
            print("ready", flush=True)
            await asyncio.wait_for(got.wait(), 60.0)
        print(f"the loop got {names[0]}", flush=True)

    asyncio.run(main())
    """
)


class Child:
    """A Python process running ``script``, its stdout read line by line with deadlines."""

    def __init__(self, script: str):
        self.proc = subprocess.Popen(
            [sys.executable, "-c", script],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )

    def line(self) -> str:
        assert self.proc.stdout is not None
        ready, _, _ = select.select([self.proc.stdout], [], [], WAIT_S)
        assert ready, "no line within the deadline"
        return self.proc.stdout.readline().strip()

    def finish(self) -> tuple[int, str, str]:
        out, err = self.proc.communicate(timeout=WAIT_S)
        return self.proc.returncode, out, err

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.communicate(timeout=WAIT_S)


@pytest.fixture
def child() -> Iterator[Callable[[str], Child]]:
    """``child(script)``: a Child; each is killed at the end if it is still running."""
    made: list[Child] = []

    def start(script: str) -> Child:
        made.append(Child(script))
        return made[-1]

    yield start
    for c in made:
        c.close()


@pytest.mark.parametrize(
    ("first", "second"),
    [(signal.SIGINT, signal.SIGINT), (signal.SIGTERM, signal.SIGINT)],
    ids=["ctrl-c-twice", "term-then-ctrl-c"],
)
def test_the_first_signal_stops_a_second_changes_nothing_and_the_old_handlers_come_back(
    child: Callable[[str], Child], first: signal.Signals, second: signal.Signals
) -> None:
    c = child(STOPPED)
    assert c.line() == "ready"
    c.proc.send_signal(first)
    assert c.line() == f"stopping on {first.name}; a thread saw it: True"
    c.proc.send_signal(second)
    code, out, err = c.finish()
    assert code == 0, err
    assert "Traceback" not in err and "the handler before" not in out
    assert out.splitlines() == [f"still stopping on {first.name}", "SIGINT: True", "SIGTERM: True"]


@pytest.mark.parametrize("sig", [signal.SIGHUP, signal.SIGTERM, signal.SIGINT])
def test_a_callback_hands_the_signal_to_an_event_loop(
    child: Callable[[str], Child], sig: signal.Signals
) -> None:
    c = child(HANDED_TO_A_LOOP)
    assert c.line() == "ready"
    c.proc.send_signal(sig)
    code, out, err = c.finish()
    assert code == 0, err
    assert out.splitlines() == [f"the loop got {sig.name}"]


def test_a_stop_set_by_another_thread_wakes_its_waiter_and_a_timeout_says_not_set() -> None:
    stop = Stop()
    start = time.monotonic()
    assert stop.wait(0.1) is False and time.monotonic() - start >= 0.1
    threading.Timer(0.05, stop.set).start()
    assert stop.wait(60.0) is True and stop.is_set()
    assert stop.signal is None and stop.count == 0
