"""The lock of a file being written: one writer at a time.

A command that streams to a file for as long as it runs (``record``, ``monitor
--record``, ``sim serve --log``) holds :func:`writing` on it: an exclusive ``flock`` on
the file itself, taken before the file is truncated, so that a second writer is refused
with the first's data intact. The lock goes with the process (a killed writer holds
nothing), and leaves nothing beside the file. :func:`writer_of` names the process that
holds it (from ``/proc/locks``, where the system has one).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import stat
from collections.abc import Iterator
from pathlib import Path

from analysis.errors import OutputPathError

#: The longest command line a refusal quotes.
_SHOWN_CHARS = 120


def _locked_by_other(fd: int) -> bool:
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    fcntl.flock(fd, fcntl.LOCK_UN)
    return False


def _holder(st: os.stat_result) -> str:
    """ "pid N (COMMAND)" of the process holding a flock on the file of ``st``, from
    /proc/locks; "another process" where that cannot be told."""
    try:
        with open("/proc/locks") as f:
            lines = f.read().splitlines()
    except OSError:
        return "another process"
    inode = str(st.st_ino)
    device = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}"
    found: list[tuple[bool, int]] = []
    for line in lines:
        fields = line.split()
        if len(fields) < 6 or "->" in fields or fields[1] != "FLOCK":
            continue
        maj, _, rest = fields[5].partition(":")
        mnr, _, ino = rest.partition(":")
        if ino == inode and fields[4].isdigit():
            found.append((f"{maj}:{mnr}" == device, int(fields[4])))
    if not found:
        return "another process"
    pid = max(found)[1]  # the one on the same device first
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            argv = [a.decode(errors="replace") for a in f.read().split(b"\0") if a]
    except OSError:
        return f"pid {pid}"
    if argv:
        argv[0] = os.path.basename(argv[0])
    command = " ".join(" ".join(argv).split())  # one line, whatever the arguments hold
    if len(command) > _SHOWN_CHARS:
        command = command[: _SHOWN_CHARS - 3] + "..."
    return f"pid {pid} ({command})"


def writer_of(path: str | Path) -> str | None:
    """Who is writing ``path`` (``pid N (COMMAND)``), or None when nobody holds its lock
    (or it is missing, or not a regular file)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError:
        return None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode) or not _locked_by_other(fd):
            return None
        return _holder(st)
    finally:
        os.close(fd)


@contextlib.contextmanager
def writing(path: str | Path) -> Iterator[None]:
    """Hold the writer's lock on ``path`` while the block runs; OutputPathError, naming
    the holder, when another process holds it. Creates the file (empty) if missing, and
    removes it again if the block wrote nothing to it. A device is not locked: two
    commands may write /dev/null."""
    p = Path(path)
    existed = p.exists()
    try:
        fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_NONBLOCK | os.O_CLOEXEC, 0o666)
    except OSError as exc:
        raise OutputPathError(f"cannot write {p}: {exc.strerror}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            os.close(fd)
            fd = -1
            yield
            return
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise OutputPathError(f"cannot write {p}: {_holder(st)} is writing it") from None
        try:
            yield
        finally:
            if not existed:
                with contextlib.suppress(OSError):
                    now = os.stat(p)
                    if (now.st_dev, now.st_ino) == (st.st_dev, st.st_ino) and now.st_size == 0:
                        p.unlink()
    finally:
        if fd >= 0:
            os.close(fd)
