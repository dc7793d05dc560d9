"""How a long-running command stops on a signal: the one place for SIGINT and SIGTERM.

Every command that runs until it is stopped (``record``, ``status --watch``, ``sim
serve``, a served ``log view``, the dashboard of ``monitor`` and ``drive``, netem) runs
inside :func:`stop_on_signals` or, to be called back, :func:`on_signals`. Conventions:

- The signals are SIGINT (Ctrl-C) and SIGTERM unless a caller names others (the
  dashboard adds SIGHUP, a closed terminal).
- The first signal asks the command to stop; it then finishes its work (a log, a
  recording, the robot's sticks centred) and exits with its own status. A signal while it
  is stopping is taken the same way and changes nothing: every stop is bounded.
- The handlers there were before come back when the block ends, however it ends.
- A handler runs in the main thread between two bytecodes of whatever was running there,
  so it takes no lock: :class:`Stop` is set without one (``threading.Event.set`` from a
  handler deadlocks if the signal lands while the main thread is inside that event's own
  ``wait``, holding its lock), and a callback must be as careful (set a flag, hand the
  work to an event loop with ``call_soon_threadsafe``).

Signal handlers can only be installed from the main thread (``signal.signal`` refuses
others with ValueError).
"""

from __future__ import annotations

import contextlib
import signal
import time
from collections.abc import Callable, Iterable, Iterator
from types import FrameType
from typing import Any, Final

#: What stops a long-running command: Ctrl-C and a polite kill.
STOP_SIGNALS: Final = (signal.SIGINT, signal.SIGTERM)
#: How often a waiter looks at the flag (s): how late at most it notices a stop.
POLL_S: Final = 0.05


class Stop:
    """A stop asked for, by a signal (:attr:`signal` names it) or by any thread.

    It answers ``is_set`` and ``wait`` as a ``threading.Event`` does. Setting it is one
    attribute write, safe in a signal handler; ``wait`` looks every :data:`POLL_S`
    (a signal wakes a sleeping main thread early, which then looks at once).
    """

    def __init__(self) -> None:
        self._set = False
        #: The signal that asked for the stop (the first one), None if none did.
        self.signal: signal.Signals | None = None
        #: Signals heard: a second one while stopping is taken as the first was.
        self.count = 0

    def set(self) -> None:
        self._set = True

    def is_set(self) -> bool:
        return self._set

    def wait(self, timeout: float | None = None) -> bool:
        """Until the stop is asked for, or ``timeout`` s (forever if None); whether it was."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while not self._set:
            left = POLL_S if deadline is None else min(POLL_S, deadline - time.monotonic())
            if left <= 0:
                break
            time.sleep(left)
        return self._set

    def on_signal(self, signum: int) -> None:
        """Set by ``signum`` (the first signal is the one kept)."""
        if self.signal is None:
            self.signal = signal.Signals(signum)
        self.count += 1
        self._set = True


@contextlib.contextmanager
def on_signals(
    handler: Callable[[int], object], signals: Iterable[signal.Signals] = STOP_SIGNALS
) -> Iterator[None]:
    """Call ``handler(signum)`` on each of ``signals`` while in the block; the handlers
    before it come back after. ``handler`` takes no lock (see the module docstring)."""

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        handler(signum)

    previous: dict[signal.Signals, Callable[[int, FrameType | None], Any] | int] = {}
    try:
        for sig in signals:
            old = signal.signal(sig, on_signal)
            # None: a handler not installed from Python; the default is what is left.
            previous[sig] = signal.SIG_DFL if old is None else old
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


@contextlib.contextmanager
def stop_on_signals(signals: Iterable[signal.Signals] = STOP_SIGNALS) -> Iterator[Stop]:
    """A :class:`Stop` set by any of ``signals`` while in the block (by default SIGINT
    and SIGTERM); the handlers before it come back after."""
    stop = Stop()
    with on_signals(stop.on_signal, signals):
        yield stop
