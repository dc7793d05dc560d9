"""Writing outputs so that a failure leaves nothing half-written behind."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from analysis.errors import BadValueError


def check_folder(path: str | Path) -> Path:
    """``path`` as a Path, refused (BadValueError) when its folder does not exist."""
    p = Path(path)
    if not p.resolve().parent.is_dir():
        raise BadValueError(f"cannot write {p}: no folder {p.parent}")
    return p


@contextlib.contextmanager
def atomic_output(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path``, renamed to it when the block succeeds and
    removed when it fails."""
    target = check_folder(path)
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
