"""Writing outputs: the one check of an output path, and writing so that a failure
leaves nothing half-written behind.

:func:`check_writable` is the check every command that writes a file makes before it
starts any work (the ground station's CLI calls it through ``groundstation.cli.paths``);
its :class:`~analysis.errors.OutputPathError` is a usage error (exit status 2).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Final

from analysis.errors import OutputPathError

#: The figure formats matplotlib writes here, by suffix.
FIGURE_FORMATS: Final = (".png", ".pdf", ".svg")


def check_writable(path: str | Path) -> Path:
    """``path`` as a Path, refused (OutputPathError) when its folder is missing or not
    writable, or when it is a folder or a file that cannot be written."""
    p = Path(path)
    folder = p.resolve().parent
    if not folder.is_dir():
        raise OutputPathError(f"cannot write {p}: no folder {p.parent}")
    if p.is_dir():
        raise OutputPathError(f"cannot write {p}: is a folder")
    if p.exists() and not os.access(p, os.W_OK):
        raise OutputPathError(f"cannot write {p}: permission denied")
    if not p.exists() and not os.access(folder, os.W_OK):
        raise OutputPathError(f"cannot write {p}: permission denied on {p.parent}")
    return p


def check_figure(path: str | Path) -> Path:
    """:func:`check_writable`, and refuse (OutputPathError) a figure that is not PNG, PDF
    or SVG."""
    p = check_writable(path)
    if p.suffix.lower() not in FIGURE_FORMATS:
        raise OutputPathError(f"cannot write figure {p}: use one of {', '.join(FIGURE_FORMATS)}")
    return p


def check_writable_folder(path: str | Path) -> Path:
    """``path`` as a Path, for a folder that a command fills (and creates if missing):
    refused (OutputPathError) when it is a file, or when it does not exist and its
    parent folder is missing or not writable."""
    p = Path(path)
    if p.is_dir():
        if not os.access(p, os.W_OK):
            raise OutputPathError(f"cannot write into {p}: permission denied")
        return p
    if p.exists():
        raise OutputPathError(f"cannot write into {p}: it is a file, not a folder")
    check_writable(p)
    return p


@contextlib.contextmanager
def atomic_output(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path``, renamed to it when the block succeeds and
    removed when it fails."""
    target = check_writable(path)
    fd, tmp = tempfile.mkstemp(
        prefix=f".{target.name}.", suffix=".part", dir=target.resolve().parent
    )
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
