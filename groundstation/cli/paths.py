"""Checks of the files a command will write, made before anything is asked of the robot."""

from __future__ import annotations

import os
from pathlib import Path

from groundstation.errors import UsageError


def check_writable(path: Path) -> None:
    """Refuse (UsageError) an output path whose folder is missing or not writable, or
    that is a folder or a file that cannot be written."""
    folder = path.resolve().parent
    if not folder.is_dir():
        raise UsageError(f"cannot write {path}: no folder {path.parent}")
    if path.is_dir():
        raise UsageError(f"cannot write {path}: is a folder")
    if path.exists() and not os.access(path, os.W_OK):
        raise UsageError(f"cannot write {path}: permission denied")
    if not path.exists() and not os.access(folder, os.W_OK):
        raise UsageError(f"cannot write {path}: permission denied on {path.parent}")
