"""Saving a figure: the format from the file's suffix, written whole or not at all."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Final

from analysis.errors import BadValueError
from analysis.outputs import atomic_output, check_folder

FORMATS: Final = (".png", ".pdf", ".svg")


def check_figure(path: str | Path) -> Path:
    """Refuse a figure path that is not PNG, PDF or SVG, or whose folder is missing."""
    p = check_folder(path)
    if p.suffix.lower() not in FORMATS:
        raise BadValueError(f"cannot write figure {p}: use one of {', '.join(FORMATS)}")
    return p


def save(fig: Any, out: str | Path, dpi: int = 100) -> Path:
    """Write matplotlib Figure ``fig`` to ``out``."""
    path = check_figure(out)
    with atomic_output(path) as tmp:
        fig.savefig(tmp, format=path.suffix.lower().lstrip("."), dpi=dpi)
    return path
