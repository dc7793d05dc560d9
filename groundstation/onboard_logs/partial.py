"""A download's partial file: ``OUT.part`` (the bytes, at their offsets) and
``OUT.part.json`` (which log it is and which 90-byte blocks it holds).

The blocks are written where they belong as they come (in any order, gaps re-requested
later); every :data:`CHECKPOINT_S` the data is synced and only then the state file
rewritten (atomically), so after a kill -9 the state never claims a block the disk does
not hold: at most the last checkpoint's worth is fetched again. A second run resumes
only if the robot still has a log of the same start time and size (its id may have
changed: ids shift when old logs are removed).
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
from pathlib import Path
from typing import Final

from groundstation.errors import GroundstationError
from protocol.services import LogInfo

#: How often the partial file's data is synced and its state written (s).
CHECKPOINT_S: Final = 0.5
_FULL: Final = {errno.ENOSPC, errno.EFBIG, errno.EDQUOT}


class PartialFileError(GroundstationError):
    """The partial file cannot be written (a full disk) or read."""


def partial_paths(out: Path) -> tuple[Path, Path]:
    """The partial file of ``out`` and its state file."""
    return out.with_name(out.name + ".part"), out.with_name(out.name + ".part.json")


class PartialFile:
    """The partial download of ``entry`` into ``out`` (opened fresh or resumed)."""

    def __init__(self, out: Path, entry: LogInfo, have: set[int], resumed: bool) -> None:
        self.out = out
        self.path, self.state_path = partial_paths(out)
        self.entry = entry
        self.have = have
        self.resumed = resumed
        self._synced: set[int] = set(have)
        self._fd: int | None = None
        self._last_checkpoint: float | None = None
        try:
            self._fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise PartialFileError(f"{self.path}: cannot open ({exc.strerror})") from None

    @staticmethod
    def saved(out: Path) -> tuple[LogInfo, set[int]] | None:
        """What a partial file of ``out`` holds: its log and blocks, or None if there is
        none (or its state cannot be read: then it starts afresh)."""
        path, state_path = partial_paths(out)
        if not (path.exists() and state_path.exists()):
            return None
        try:
            state = json.loads(state_path.read_text())
            entry = LogInfo(int(state["id"]), int(state["time_utc"]), int(state["size"]))
            have = {b for lo, hi in state["blocks"] for b in range(int(lo), int(hi) + 1)}
        except (OSError, ValueError, KeyError, TypeError):
            return None
        return entry, have

    def write(self, ofs: int, data: bytes) -> None:
        assert self._fd is not None
        view = memoryview(data)
        try:
            while view:
                # A short write (a disk filling up) is written on until it fails.
                done = os.pwrite(self._fd, view, ofs)
                if done <= 0:
                    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
                view, ofs = view[done:], ofs + done
        except OSError as exc:
            raise self._write_error(exc) from None

    def _write_error(self, exc: OSError) -> PartialFileError:
        held = len(self._synced)
        what = "the disk is full" if exc.errno in _FULL else exc.strerror
        return PartialFileError(
            f"{self.path}: {what} after {held} of {-(-self.entry.size // 90)} blocks;"
            " the partial file is kept: free some space and run the same command to resume"
        )

    def checkpoint(self, now: float | None = None, *, force: bool = False) -> None:
        """Sync the data, then record the blocks held (every CHECKPOINT_S, or now)."""
        if self._fd is None:
            return
        recent = self._last_checkpoint is not None and now is not None
        if recent and not force and now - self._last_checkpoint < CHECKPOINT_S:  # type: ignore[operator]
            return
        self._last_checkpoint = now
        try:
            os.fsync(self._fd)
            self._synced = set(self.have)
            state = {
                "id": self.entry.id,
                "time_utc": self.entry.time_utc,
                "size": self.entry.size,
                "blocks": _runs(sorted(self._synced)),
            }
            tmp = self.state_path.with_name(self.state_path.name + ".tmp")
            tmp.write_text(json.dumps(state))
            os.replace(tmp, self.state_path)
        except OSError as exc:
            raise self._write_error(exc) from None

    def held_bytes(self) -> int:
        return min(self.entry.size, len(self._synced) * 90)

    def finish(self) -> Path:
        """The complete file: synced, cut to the log's size, renamed to ``out``."""
        assert self._fd is not None
        try:
            os.ftruncate(self._fd, self.entry.size)
            os.fsync(self._fd)
        except OSError as exc:
            raise self._write_error(exc) from None
        self.close()
        os.replace(self.path, self.out)
        with contextlib.suppress(OSError):
            self.state_path.unlink()
        return self.out

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def _runs(blocks: list[int]) -> list[list[int]]:
    out: list[list[int]] = []
    for b in blocks:
        if out and b == out[-1][1] + 1:
            out[-1][1] = b
        else:
            out.append([b, b])
    return out
