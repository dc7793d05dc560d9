"""The ground station's exceptions and the one place errors become an exit status.

Exit statuses, the same for every command (:data:`EXIT_CODES_HELP` says it in ``--help``):

- 0: done (a robot command accepted, and finished with ``--wait``);
- 1: refused (by the robot, with its reason; or by the ground station's own checks, a
  parameter file with a value out of range) or failed part way (a full disk);
- 2: usage error (an unknown option, a value that is not a finite number or beyond the
  float32 MAVLink carries, a malformed URL or scheduler address, an input missing or
  not a log, a file that cannot be read or written: an output that is one of the
  command's inputs or another of its outputs, a FIFO, or a file another command is
  writing, an input that is a FIFO where a file is needed; a bad line in a parameter
  file);
- 3: no answer or link error (nobody answers, a port in use, a missing device, a
  motion not finished within its timeout, a Dask scheduler that does not answer);
- 130: interrupted by Ctrl-C part way through a job (see below).

Ctrl-C (SIGINT) stops a command that does a job with status 130, saying on stderr what
it kept (:class:`Interrupted`); a command that runs until Ctrl-C (``record``, ``monitor``,
``drive``, ``status --watch``, ``sim serve``) stops that way normally, with status 0.
A Ctrl-C that comes while numba compiles or loads compiled code from its cache waits
until that is done (:func:`take_ctrl_c_outside_the_compiler`): numba calls back into
Python from native code, where an exception is printed and dropped, and the Ctrl-C with
it.

Output cut short by its reader (``groundstation param list | head``) ends the command
quietly with status 0, as the reader has what it asked for.
"""

from __future__ import annotations

import contextlib
import functools
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from types import FrameType
from typing import ClassVar, Final, ParamSpec, TypeVar

import typer

from analysis.errors import (
    AnalysisError,
    InputPathError,
    LogFileError,
    OutputPathError,
    SchedulerError,
    SchedulerUrlError,
)
from protocol.errors import CommandError, KeyFileError, LinkError, ProtocolError, UrlError
from sim_robot.errors import SimError

EXIT_REFUSED: Final = 1
EXIT_USAGE: Final = 2
EXIT_NO_ANSWER: Final = 3
#: Stopped by Ctrl-C (128 + SIGINT, as a shell reports it).
EXIT_INTERRUPTED: Final = 130

EXIT_CODES_HELP: Final = (
    "Exit status: 0 done (accepted, and finished with --wait); 1 refused (the robot's"
    " reason on stderr); 2 usage error; 3 no answer or link error."
)


class GroundstationError(Exception):
    """Root of the errors the ground station raises itself."""

    exit_code: ClassVar[int] = EXIT_REFUSED


class Refused(GroundstationError):
    """The robot (or the ground station's check of what would be sent) said no."""

    exit_code = EXIT_REFUSED


class UsageError(GroundstationError):
    """The command was called wrongly or given a file it cannot use; nothing was sent."""

    exit_code = EXIT_USAGE


class NoAnswer(GroundstationError):
    """Nobody answered in time, or the link failed."""

    exit_code = EXIT_NO_ANSWER


class Interrupted(GroundstationError):
    """Ctrl-C stopped a job part way; the message says what was kept."""

    exit_code = EXIT_INTERRUPTED

    def __init__(self, kept: str) -> None:
        super().__init__(f"interrupted; {kept}")


def kept_files(paths: Iterable[Path | None]) -> str:
    """What an interrupted command kept of its outputs: the files that exist."""
    there = [str(p) for p in paths if p is not None and p.exists()]
    return f"kept {', '.join(there)}" if there else "nothing was written"


@contextlib.contextmanager
def on_interrupt(kept: Callable[[], str]) -> Iterator[None]:
    """Ctrl-C in the block becomes :class:`Interrupted`, saying ``kept()``."""
    try:
        yield
    except KeyboardInterrupt:
        raise Interrupted(kept()) from None


#: Where a frame is numba's or llvmlite's (the compiler, its cache): no place for Ctrl-C.
_COMPILER: Final = (f"{os.sep}numba{os.sep}", f"{os.sep}llvmlite{os.sep}")
#: How soon a Ctrl-C that came inside the compiler is given again (s).
_AGAIN_S: Final = 0.02


def _in_compiler(frame: FrameType | None) -> bool:
    while frame is not None:
        if any(part in frame.f_code.co_filename for part in _COMPILER):
            return True
        frame = frame.f_back
    return False


def on_sigint(signum: int, frame: FrameType | None) -> None:
    """SIGINT as Python takes it (KeyboardInterrupt), but inside numba's compiler: there
    it is given again shortly, until it comes where it can be taken."""
    if _in_compiler(frame):
        again = threading.Timer(_AGAIN_S, os.kill, (os.getpid(), signal.SIGINT))
        again.daemon = True
        again.start()
        return
    signal.default_int_handler(signum, frame)


def take_ctrl_c_outside_the_compiler() -> None:
    """Install :func:`on_sigint` (the console script does, before any command)."""
    signal.signal(signal.SIGINT, on_sigint)


# The exception roots of the project's packages: their errors are the user's to read.
KNOWN_ERRORS: tuple[type[Exception], ...] = (
    GroundstationError,
    ProtocolError,
    SimError,
    AnalysisError,
)


def exit_code_of(exc: BaseException) -> int:
    """The exit status of a project error: its own; 2 for a malformed URL (a link's, a
    scheduler's) or key file, for an output that cannot be written (another command
    writing it too) and for an input that is missing, cannot be read as a file or is not
    a log; 3 for the link's and a scheduler that does not answer; else 1."""
    if isinstance(exc, GroundstationError):
        return exc.exit_code
    if isinstance(
        exc,
        UrlError
        | KeyFileError
        | OutputPathError
        | InputPathError
        | LogFileError
        | SchedulerUrlError,
    ):
        return EXIT_USAGE
    if isinstance(exc, LinkError | CommandError | SchedulerError):
        return EXIT_NO_ANSWER
    return EXIT_REFUSED


P = ParamSpec("P")
R = TypeVar("R")


def report_errors(fn: Callable[P, R]) -> Callable[P, R]:
    """Turn the project's errors into one line on stderr and their exit status (see the
    module docstring), never a traceback."""

    @functools.wraps(fn)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        try:
            return fn(*args, **kwargs)
        except Interrupted as exc:
            print(f"groundstation: {exc}", file=sys.stderr)
            raise typer.Exit(exc.exit_code) from None
        except KNOWN_ERRORS as exc:
            print(f"groundstation: error: {exc}", file=sys.stderr)
            raise typer.Exit(exit_code_of(exc)) from None
        except BrokenPipeError:
            # The reader went away (`| head`): what it wanted it has. Nothing more is
            # written, not even the flush at exit.
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
            os.close(devnull)
            raise typer.Exit(0) from None
        except OSError as exc:
            where = f"{exc.filename}: " if exc.filename else ""
            print(f"groundstation: error: {where}{exc.strerror or exc}", file=sys.stderr)
            raise typer.Exit(EXIT_REFUSED) from None
        except KeyboardInterrupt:
            print("groundstation: interrupted", file=sys.stderr)
            raise typer.Exit(EXIT_INTERRUPTED) from None

    return wrapper
