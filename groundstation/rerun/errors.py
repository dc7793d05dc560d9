"""The Rerun module's exceptions."""

from __future__ import annotations

from groundstation.errors import GroundstationError


class RerunError(GroundstationError):
    """A bad ``--rerun`` value, a sink that cannot be opened, or a log with nothing to view."""
