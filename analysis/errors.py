"""The analysis package's exceptions: one root, messages that say what was wrong."""

from __future__ import annotations


class AnalysisError(Exception):
    """Root of every error the analysis package raises (a log it cannot use, bad input)."""


class LogFileError(AnalysisError):
    """A file that is missing, not MCAP (or tlog), or not readable at all."""


class MissingDataError(AnalysisError):
    """A log without what the analysis asked for (a channel, the filter's inputs)."""


class BadValueError(AnalysisError):
    """A value the caller gave that cannot be used (a negative noise, an empty folder)."""


class SchedulerUrlError(BadValueError):
    """A Dask scheduler address that is not ``tcp://HOST:PORT`` (or ``tls://``)."""


class SchedulerError(AnalysisError):
    """A Dask scheduler that does not answer at its address."""


class OutputPathError(BadValueError):
    """An output that cannot be written: its folder is missing or not writable, it is a
    folder (or, for a folder, a file), or its suffix is not a format that is written."""


class InputPathError(LogFileError):
    """An input that cannot be read as the command needs it: a FIFO, a socket or a
    device where a file is needed, or a stream that never comes or does not end."""
