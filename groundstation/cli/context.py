"""What the top-level command hands its subcommands."""

from __future__ import annotations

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
