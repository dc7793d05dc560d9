"""The check of the files a command will write, made before any work starts (before
anything is asked of the robot, a log is read or a simulation runs).

Every command that writes a file calls :func:`check_writable` (a file),
:func:`check_figure` (a figure: a file with a figure's suffix) or
:func:`check_writable_folder` (a folder it fills) on each output it was given; the one
check is :func:`analysis.outputs.check_writable`. An output that fails it is a usage
error: one line, ``cannot write PATH: no folder DIR`` (or why else), exit status 2, and
nothing written.
"""

from __future__ import annotations

from pathlib import Path

from analysis import outputs


def check_writable(*paths: Path | None) -> None:
    """Refuse (OutputPathError, exit status 2) an output file whose folder is missing or
    not writable, or that is a folder or a file that cannot be written; None is no
    output."""
    for path in paths:
        if path is not None:
            outputs.check_writable(path)


def check_figure(*paths: Path | None) -> None:
    """:func:`check_writable`, and refuse a figure that is not PNG, PDF or SVG."""
    for path in paths:
        if path is not None:
            outputs.check_figure(path)


def check_writable_folder(path: Path) -> None:
    """Refuse an output folder that is a file, or that is missing and cannot be made
    (its parent is missing or not writable)."""
    outputs.check_writable_folder(path)
