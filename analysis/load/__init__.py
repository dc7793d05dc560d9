"""The analysis' view of a log: the protocol's one reader, with the analysis' errors.

:func:`load_log` is :func:`protocol.log.read_log` returning a :class:`Log` whose missing
tables raise :class:`~analysis.errors.MissingDataError`, and whose file errors are
:class:`~analysis.errors.LogFileError`, so a ``log`` command reports them as the
analysis' own.
"""

from __future__ import annotations

from pathlib import Path
from typing import ClassVar

from analysis.errors import LogFileError, MissingDataError
from protocol.errors import LogError
from protocol.log import reader
from protocol.log.reader import ChannelInfo, ParamChange, Progress, Text, Wanted
from protocol.log.table import Table

__all__ = ["ChannelInfo", "Log", "ParamChange", "Table", "Text", "load_log"]


class Log(reader.Log):
    """A log read for the analysis (see :class:`protocol.log.reader.Log`)."""

    missing_error: ClassVar[type[Exception]] = MissingDataError


def load_log(path: str | Path, messages: Wanted = None, *, progress: Progress | None = None) -> Log:
    """Read the log at ``path`` (see :func:`protocol.log.read_log`); raises LogFileError
    for a file that is missing, not MCAP or without a readable message."""
    try:
        return reader.read_log(path, messages, progress=progress, cls=Log)
    except LogError as exc:
        raise LogFileError(str(exc)) from None
