"""The ground station's exceptions and the one place errors become an exit status."""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from typing import ParamSpec, TypeVar

import typer

from analysis.errors import AnalysisError
from protocol.errors import ProtocolError
from sim_robot.errors import SimError


class GroundstationError(Exception):
    """Root of the errors the ground station raises itself."""


# The exception roots of the project's packages: their errors are the user's to read.
KNOWN_ERRORS: tuple[type[Exception], ...] = (
    GroundstationError,
    ProtocolError,
    SimError,
    AnalysisError,
)


P = ParamSpec("P")
R = TypeVar("R")


def report_errors(fn: Callable[P, R]) -> Callable[P, R]:
    """Turn the project's errors into one line on stderr and exit status 1, no traceback."""

    @functools.wraps(fn)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        try:
            return fn(*args, **kwargs)
        except KNOWN_ERRORS as exc:
            print(f"groundstation: error: {exc}", file=sys.stderr)
            raise typer.Exit(1) from None
        except OSError as exc:
            where = f"{exc.filename}: " if exc.filename else ""
            print(f"groundstation: error: {where}{exc.strerror or exc}", file=sys.stderr)
            raise typer.Exit(1) from None
        except KeyboardInterrupt:
            raise typer.Exit(130) from None

    return wrapper
