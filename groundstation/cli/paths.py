"""The check of the files a command will write and read, made before any work starts
(before anything is asked of the robot, a log is read or a simulation runs).

Every command that writes a file calls :func:`check_writable` (a file),
:func:`check_figure` (a figure: a file with a figure's suffix) or
:func:`check_writable_folder` (a folder it fills) on each output it was given, with its
inputs; the one check is :func:`analysis.outputs.check_writable`. An output that fails
it is a usage error: one line, ``cannot write PATH: no folder DIR`` (or why else: it is
an input, a FIFO, another command is writing it), exit status 2, and nothing written. A
command with two or more outputs calls :func:`check_distinct` on them all: two that are
the same file are refused the same way. The .rrd file of a ``--rerun`` mode (save's, or
spawn's without a display: :meth:`RerunMode.file`) is one of the command's outputs. A
command that streams to a file while it runs holds :func:`writing` on it.

Every command that reads a log calls :func:`check_readable` on it first: a FIFO, a
socket or a device is refused at once (exit status 2) instead of waited on.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from analysis import inputs as _inputs
from analysis import outputs
from analysis.outputs import InputFolder, writing
from analysis.outputs.check import Input

__all__ = [
    "InputFolder",
    "check_distinct",
    "check_figure",
    "check_readable",
    "check_writable",
    "check_writable_folder",
    "writing",
]


def check_writable(*paths: Path | None, inputs: Iterable[Input | None] = ()) -> None:
    """Refuse (OutputPathError, exit status 2) an output file whose folder is missing or
    not writable, that is a folder, a FIFO or a file that cannot be written, that is one
    of ``inputs`` or that another command is writing; None is no output (or input)."""
    given = [i for i in inputs if i is not None]
    for path in paths:
        if path is not None:
            outputs.check_writable(path, inputs=given)


def check_distinct(*named: tuple[str, Path | None]) -> None:
    """Refuse (OutputPathError, exit status 2) two of the outputs ``named`` ((option,
    path); None: not given) that are the same file, by identity or, for files not there
    yet, by path."""
    outputs.check_distinct(named)


def check_figure(*paths: Path | None, inputs: Iterable[Input | None] = ()) -> None:
    """:func:`check_writable`, and refuse a figure that is not PNG, PDF or SVG."""
    given = [i for i in inputs if i is not None]
    for path in paths:
        if path is not None:
            outputs.check_figure(path, inputs=given)


def check_writable_folder(
    path: Path, *, inputs: Iterable[Input] = (), suffix: str | None = None
) -> None:
    """Refuse an output folder that is a file, or that is missing and cannot be made
    (its parent is missing or not writable), or whose files named ``*suffix`` (those the
    command writes) include one of ``inputs``."""
    outputs.check_writable_folder(path, inputs=inputs, suffix=suffix)


def check_readable(*paths: Path, folder: bool = False) -> None:
    """Refuse (InputPathError, exit status 2) an input that is a FIFO, a socket or a
    device (or a folder, unless ``folder``), without opening it."""
    for path in paths:
        _inputs.check_readable(path, folder=folder)
