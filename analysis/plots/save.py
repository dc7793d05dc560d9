"""Saving a figure: the format from the file's suffix, written whole or not at all."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from analysis.outputs import atomic_output, check_figure


def save(fig: Any, out: str | Path, dpi: int = 100) -> Path:
    """Write matplotlib Figure ``fig`` to ``out``."""
    path = check_figure(out)
    with atomic_output(path) as tmp:
        fig.savefig(tmp, format=path.suffix.lower().lstrip("."), dpi=dpi)
    return path
