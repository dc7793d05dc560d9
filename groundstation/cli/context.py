"""What the top-level command hands its subcommands."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Final

# The simulator listens here by default (`sim serve`), on loopback.
DEFAULT_LISTEN: Final = "udpin:127.0.0.1:14550"
DEFAULT_CONNECT: Final = "udpout:127.0.0.1:14550"


@dataclass(frozen=True)
class Options:
    """The top-level ``--connect`` and ``--key``."""

    connect: str = DEFAULT_CONNECT
    key: Path | None = None
