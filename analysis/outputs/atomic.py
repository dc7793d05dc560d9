"""Writing a file whole or not at all.

A file that is whole or useless (a figure, a Parquet table, a .parm, a re-filtered or
recovered log) is written beside its place under a hidden name and renamed over it when
complete, so that a failure (a full disk, Ctrl-C) leaves the old file or none, never a
part. A device (``/dev/null``, ``/dev/full``) is written through as it is: it is never
unlinked nor replaced, and a device that refuses the write (a full disk) is an OSError
naming it.
"""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path

from analysis.errors import OutputPathError
from analysis.outputs.check import check_writable
from analysis.outputs.lock import writer_of


def _is_device(path: Path) -> bool:
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return False
    return stat.S_ISCHR(mode) or stat.S_ISBLK(mode)


def _mode_for(target: Path) -> int:
    """The permissions ``target`` has, or a new file would get (0666 less the umask)."""
    try:
        return stat.S_IMODE(os.stat(target).st_mode)
    except OSError:
        pass
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return 0o666 & ~int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    return 0o644


def _naming(exc: OSError, target: Path) -> OSError:
    """``exc`` as an OSError that names ``target`` (not the hidden file beside it)."""
    if exc.errno is None:
        return OSError(f"{target}: {exc}")
    return OSError(exc.errno, exc.strerror or os.strerror(exc.errno), str(target))


@contextlib.contextmanager
def atomic_output(path: str | Path) -> Iterator[Path]:
    """A path to write ``path``'s contents to: a temporary file beside it with the same
    suffix (so that a writer that goes by the suffix writes the right format), renamed
    to ``path`` when the block succeeds and removed when it fails; for a device, the
    device itself. An OSError in the block names ``path``."""
    target = check_writable(path)
    if _is_device(target):
        try:
            yield target
        except OSError as exc:
            raise _naming(exc, target) from None
        return
    fd, tmp = tempfile.mkstemp(
        prefix=f".{target.name}.", suffix=f".part{target.suffix}", dir=target.resolve().parent
    )
    try:
        os.fchmod(fd, _mode_for(target))  # mkstemp's 0600 is for secrets, not outputs
    finally:
        os.close(fd)
    try:
        yield Path(tmp)
        holder = writer_of(target)  # one that began while this was written
        if holder is not None:
            raise OutputPathError(f"cannot write {target}: {holder} is writing it")
        os.replace(tmp, target)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(exc, OSError):
            raise _naming(exc, target) from None
        raise
