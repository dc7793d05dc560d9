"""The ground station's exceptions and the one place errors become an exit status."""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from typing import ParamSpec, TypeVar

import typer

from protocol.errors import ProtocolError


class GroundstationError(Exception):
    """Root of the errors the ground station raises itself."""


def _known_roots() -> tuple[type[BaseException], ...]:
    roots: list[type[BaseException]] = [GroundstationError, ProtocolError]
    try:
        from sim_robot.errors import SimError

        roots.append(SimError)
    except ImportError:  # pragma: no cover - sim_robot is part of this distribution
        pass
    return tuple(roots)


P = ParamSpec("P")
R = TypeVar("R")


def report_errors(fn: Callable[P, R]) -> Callable[P, R]:
    """Turn the project's errors into one line on stderr and exit status 1, no traceback."""

    @functools.wraps(fn)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        try:
            return fn(*args, **kwargs)
        except _known_roots() as exc:
            print(f"groundstation: error: {exc}", file=sys.stderr)
            raise typer.Exit(1) from None
        except OSError as exc:
            where = f"{exc.filename}: " if exc.filename else ""
            print(f"groundstation: error: {where}{exc.strerror or exc}", file=sys.stderr)
            raise typer.Exit(1) from None
        except KeyboardInterrupt:
            raise typer.Exit(130) from None

    return wrapper
