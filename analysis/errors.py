"""The analysis package's exceptions: one root, messages that say what was wrong."""

from __future__ import annotations


class AnalysisError(Exception):
    """Root of every error the analysis package raises (a log it cannot use, bad input)."""
