"""Reading inputs: never a hang on a FIFO, a stream read once and whole.

- :func:`check_readable` is the check of a command's input file made before the reader
  opens it: a log is read with seeks, so a FIFO, a socket or a device is refused
  (:class:`~analysis.errors.InputPathError`, a usage error, exit status 2) rather than
  waited on for ever. A missing file is left to the reader, which says so its own way.
- :func:`read_whole` reads a small input that may be a stream (``/dev/stdin``, a shell's
  ``<(...)``, a FIFO): once, whole, with a bounded wait for a writer and a bound on its
  size.
"""

from __future__ import annotations

import contextlib
import os
import select
import stat
import time
from pathlib import Path
from typing import Final

from analysis.errors import InputPathError

#: How long a stream may stay silent (no writer yet, or nothing written) before it is
#: given up (s).
STREAM_WAIT_S: Final = 5.0


def _kind(mode: int) -> str:
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISSOCK(mode):
        return "a socket"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    return "not a regular file"


def check_readable(path: str | Path, *, folder: bool = False) -> Path:
    """``path`` as a Path; InputPathError when it is a FIFO, a socket or a device (or a
    folder, unless ``folder``). Does not open it, so it never waits."""
    p = Path(path)
    try:
        mode = os.stat(p).st_mode
    except OSError:
        return p  # missing or unreadable: the reader names it
    if stat.S_ISREG(mode) or (folder and stat.S_ISDIR(mode)):
        return p
    if stat.S_ISDIR(mode):
        return p  # the reader says "is a folder" its own way
    raise InputPathError(f"cannot read {p}: it is {_kind(mode)}, not a file")


def read_whole(path: str | Path, *, limit_bytes: int, wait_s: float = STREAM_WAIT_S) -> bytes:
    """The whole content of ``path``, read once: a file as it is; a FIFO, a pipe or a
    socket until its writer closes it, given up (InputPathError) after ``wait_s`` with
    no writer or nothing written; a terminal or another device until its end. More than
    ``limit_bytes`` is refused (InputPathError). FileNotFoundError, IsADirectoryError and
    other OSErrors are the caller's to word."""
    p = Path(path)
    fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    with contextlib.closing(_Fd(fd)):
        mode = os.fstat(fd).st_mode
        if stat.S_ISDIR(mode):
            raise IsADirectoryError(21, "Is a directory", str(p))
        stream = stat.S_ISFIFO(mode) or stat.S_ISSOCK(mode)
        if not stream:
            os.set_blocking(fd, True)  # a file, a terminal, /dev/zero: read to the end
        chunks: list[bytes] = []
        size = 0
        while True:
            if stream:
                ready, _, _ = select.select([fd], [], [], wait_s)
                if not ready:
                    what = "nothing written" if size == 0 else "no end"
                    raise InputPathError(
                        f"cannot read {p}: {_kind(mode)} with {what} within {wait_s:g} s"
                    )
            try:
                chunk = os.read(fd, 65536)
            except BlockingIOError:
                time.sleep(0.01)
                continue
            if not chunk:
                return b"".join(chunks)
            size += len(chunk)
            if size > limit_bytes:
                raise InputPathError(f"cannot read {p}: more than {limit_bytes:,} bytes")
            chunks.append(chunk)


class _Fd:
    def __init__(self, fd: int) -> None:
        self.fd = fd

    def close(self) -> None:
        os.close(self.fd)
