"""The robot's on-board logs kept in a folder (``sim serve --log-dir``): one per arming.

Each arming starts a new log, ``NNNNNNNN-UNIXTIME.mcap`` (the number counts up across
runs, as ArduPilot's ``00000042.BIN``; the time is the log's start, which LOG_ENTRY
carries as ``time_utc``), in the on-board log's layout; disarming finishes it. The
folder is kept under its size cap by removing the oldest finished logs first, when a
log starts and while it grows; the log being written is never removed. The log
protocol's ids are the positions in the folder, oldest first (1..n): they shift when old
logs are removed. This is the :class:`protocol.services.log_server.LogStore` the robot
serves.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import IO, Final

from protocol.log import LogWriter
from protocol.services.log_server import LogInfo
from sim_robot.errors import SimError
from sim_robot.onboard_log import open_onboard_log
from sim_robot.params import RobotParams

_NAME: Final = re.compile(r"^(\d{8})-(\d+)\.mcap$")
#: The default cap of a log folder (bytes).
DEFAULT_MAX_BYTES: Final = 256 * 1024 * 1024


class LogFolderError(SimError):
    """The log folder cannot be used (not a folder, not writable)."""


class LogFolder:
    """The logs in ``folder``, at most ``max_bytes`` together (the log being written
    aside). ``clock`` gives Unix time for the logs' start times."""

    def __init__(
        self,
        folder: Path,
        max_bytes: int = DEFAULT_MAX_BYTES,
        clock: Callable[[], float] = time.time,
    ) -> None:
        if max_bytes <= 0:
            raise LogFolderError(f"log folder cap {max_bytes} bytes: want > 0")
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise LogFolderError(f"{folder}: cannot make the log folder ({exc.strerror})") from None
        if not folder.is_dir():
            raise LogFolderError(f"{folder}: not a folder")
        self.folder = folder
        self.max_bytes = max_bytes
        self._clock = clock
        self._writer: LogWriter | None = None
        self._current: Path | None = None
        # The log being read for a download, by id (ids shift when a log is removed:
        # every removal closes it).
        self._reading: tuple[int, IO[bytes]] | None = None
        self.removed: list[str] = []

    # -- writing ---------------------------------------------------------------------------

    @property
    def writing(self) -> LogWriter | None:
        """The writer of the log being written, or None between armings."""
        return self._writer

    def start(self, params: RobotParams, metadata: Mapping[str, str]) -> LogWriter:
        """A new log for an arming (the previous one finished first)."""
        self.finish()
        files = self._files()
        number = 1 + max((int(_NAME.match(f.name).group(1)) for f in files), default=0)  # type: ignore[union-attr]
        path = self.folder / f"{number:08d}-{int(self._clock())}.mcap"
        self._writer = open_onboard_log(path, params, metadata)
        self._current = path
        self.enforce_cap()
        return self._writer

    def finish(self) -> None:
        """Finish the log being written, if any."""
        if self._writer is not None:
            self._writer.close()
        self._writer = None
        self._current = None
        self.enforce_cap()

    def enforce_cap(self) -> None:
        """Remove the oldest finished logs while the folder is over its cap."""
        files = self._files()
        sizes = {f: _size(f) for f in files}
        total = sum(sizes.values())
        for f in files:
            if total <= self.max_bytes:
                break
            if f == self._current:
                continue
            self._close_reader()
            f.unlink(missing_ok=True)
            total -= sizes[f]
            self.removed.append(f.name)

    # -- the log protocol's store ------------------------------------------------------------

    def _files(self) -> list[Path]:
        found = [f for f in self.folder.iterdir() if _NAME.match(f.name)]
        return sorted(found, key=lambda f: int(_NAME.match(f.name).group(1)))  # type: ignore[union-attr]

    def entries(self) -> list[LogInfo]:
        out = []
        for i, f in enumerate(self._files(), start=1):
            m = _NAME.match(f.name)
            assert m is not None
            out.append(LogInfo(i, int(m.group(2)), _size(f), writing=f == self._current))
        return out

    def path_of(self, log_id: int) -> Path | None:
        files = self._files()
        return files[log_id - 1] if 1 <= log_id <= len(files) else None

    def read(self, log_id: int, ofs: int, count: int) -> bytes:
        if self._reading is None or self._reading[0] != log_id:
            self._close_reader()
            path = self.path_of(log_id)
            if path is None:
                return b""
            try:
                self._reading = (log_id, path.open("rb"))
            except OSError:
                return b""
        f = self._reading[1]
        f.seek(ofs)
        return f.read(count)

    def erase(self) -> int:
        self._close_reader()
        n = 0
        for f in self._files():
            if f != self._current:
                f.unlink(missing_ok=True)
                n += 1
        return n

    def _close_reader(self) -> None:
        if self._reading is not None:
            self._reading[1].close()
            self._reading = None

    def close(self) -> None:
        self.finish()
        self._close_reader()


def _size(path: Path) -> int:
    try:
        return path.stat().st_size
    except OSError:
        return 0
