"""What the top-level command hands its subcommands."""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Final

from protocol.links import GCS_DEFAULT_URL, ROBOT_DEFAULT_URL

# The simulator listens on loopback by default (`sim serve`); the ground station's
# default reaches it there.
DEFAULT_LISTEN: Final = ROBOT_DEFAULT_URL
DEFAULT_CONNECT: Final = GCS_DEFAULT_URL


@dataclass(frozen=True)
class Options:
    """The top-level ``--connect`` and ``--key``, for the commands that reach a robot."""

    connect: str = DEFAULT_CONNECT
    key: Path | None = None


@contextlib.contextmanager
def stop_on_signals() -> Iterator[threading.Event]:
    """An event set by SIGINT or SIGTERM while in the block (the handlers before it come
    back after): long-running commands finish their work cleanly instead of dying."""
    stop = threading.Event()
    previous = {
        sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)
    }
    try:
        yield stop
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
