"""The protocol package's exceptions: one root, messages that say what and where."""

from __future__ import annotations


class ProtocolError(Exception):
    """Root of every error the protocol package raises."""


class LinkError(ProtocolError):
    """A link could not be opened or used (bad URL, missing device, port in use)."""


class UrlError(LinkError):
    """A link URL is malformed (nothing was opened)."""


class KeyFileError(ProtocolError):
    """A signing key file is missing, unreadable or not 32 bytes."""


class ParamError(ProtocolError):
    """A parameter is unknown, or a value is out of range or not finite."""


class CommandError(ProtocolError):
    """A command was refused by the peer or never acknowledged."""


class LogError(ProtocolError):
    """A log file is missing, unreadable or not in the project's layout."""


class LogDataError(LogError):
    """A log without the messages asked for (no BALANCE_STATE, say)."""


class MissionError(ProtocolError):
    """A mission or fence transfer was refused by the peer or never completed.

    ``result`` is the peer's MAV_MISSION_RESULT when it refused, None when it did not
    answer (or its answer said nothing of the kind, a text alone)."""

    def __init__(self, message: str, result: int | None = None):
        super().__init__(message)
        self.result = result
