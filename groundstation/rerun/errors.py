"""The Rerun module's exceptions, each with the exit status of the command it stops.

The statuses are the command line's (spec): 1 refused or failed, 2 usage error (a bad
``--rerun`` value, a file it cannot use), 3 no answer (a viewer or server that does not
answer, a port in use).
"""

from __future__ import annotations

from typing import ClassVar

from groundstation.errors import GroundstationError


class RerunError(GroundstationError):
    """A bad ``--rerun`` value, a sink that cannot be opened, or a log with nothing to view."""

    exit_code: ClassVar[int] = 1


class RerunUsageError(RerunError):
    """A ``--rerun`` value, an output file or a log the command cannot use."""

    exit_code = 2


class ViewerNotAnswering(RerunError):
    """No viewer (or server) answers where the mode says, or its port is taken."""

    exit_code = 3
