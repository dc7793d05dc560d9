"""The recorder: what a session receives, written to MCAP in the project's log layout.

A :class:`Recorder` is a consumer (see :class:`groundstation.session.Consumer`): fed
every decoded message with its receive time and peer, it writes the decoded message and
the frame exactly as received (``msg.get_msgbuf()``, signature included) through
:class:`protocol.log.LogWriter`, with ``log_time`` the receive time (Unix ns). It
flushes a chunk at least every ``flush_interval_s`` of receive time, and, when the link
goes quiet, from :meth:`Recorder.tick`, so that a recording killed at any moment loses at
most that much.

Besides the layout's ``log`` and ``params`` metadata, a recording has:

- a ``segment`` metadata record each time the robot restarts (its boot clock goes back):
  ``index`` (1, 2, ...), ``log_time_ns`` of the first message of the new segment,
  ``boot_s`` and ``previous_boot_s``; the parameters of the new segment follow as
  PARAM_VALUE messages when the recording command lists them again;
- a ``recorder`` metadata record when it is closed: ``messages`` written, ``dropped``
  (messages the recorder's queue could not keep, 0 unless the disk stalled for minutes),
  ``segments`` (the first included, as ``log info`` counts them), and ``by_type``
  (JSON: messages written per MAVLink message name).
"""

from __future__ import annotations

import errno
import json
import math
from collections import Counter
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Final

from groundstation.errors import GroundstationError
from groundstation.telemetry import BootClock, boot_time_s
from protocol import messages as m
from protocol.client import Received
from protocol.errors import LogError
from protocol.log import LogWriter

FLUSH_INTERVAL_S: Final = 0.5


class RecordingError(GroundstationError):
    """The recording could not go on (a full disk, a file that cannot be written)."""


def open_recording(
    path: Path,
    *,
    source: str,
    params: Mapping[str, float] | None,
    metadata: Mapping[str, str] | None = None,
    flush_interval_s: float = FLUSH_INTERVAL_S,
) -> LogWriter:
    """A LogWriter for a recording at ``path`` (receive-time clock). RecordingError if
    it cannot be created."""
    try:
        return LogWriter(
            path,
            source=source,
            clock="unix",
            params=params,
            metadata=metadata,
            flush_interval_ns=int(flush_interval_s * 1e9),
        )
    except LogError as exc:
        raise RecordingError(str(exc)) from None
    except OSError as exc:
        raise RecordingError(f"cannot write {path}: {exc.strerror}") from None


class Recorder:
    """Writes every message it is fed to ``writer``; notices robot restarts.

    ``on_segment(index)`` is called (on the feeding thread) when a new segment starts.
    A write that fails (a full disk) raises RecordingError; the file is then closed
    unfinished, readable up to its last complete chunk, and further messages are refused.
    """

    def __init__(
        self,
        writer: LogWriter,
        *,
        robot_system: int = m.ROBOT_SYSID,
        on_segment: Callable[[int], None] | None = None,
        path: Path | None = None,
    ):
        self.writer = writer
        self.robot_system = robot_system
        self.on_segment = on_segment
        self.path = path
        self.clock = BootClock()
        self.by_type: Counter[str] = Counter()
        self.messages = 0
        self.first_ns: int | None = None
        self.last_ns: int | None = None
        self.failed: str | None = None
        self._closed = False

    @property
    def restarts(self) -> int:
        """Robot restarts seen (segments after the first)."""
        return self.clock.restarts

    @property
    def segments(self) -> int:
        """Segments recorded, the first included (as ``log info`` counts them)."""
        return self.clock.restarts + 1

    def feed(self, item: Received) -> None:
        if self.failed is not None:
            raise RecordingError(self.failed)
        msg = item.msg
        t_ns = int(item.time * 1e9)
        new_segment = False
        if msg.get_srcSystem() == self.robot_system:
            boot = boot_time_s(msg)
            if boot is not None:
                previous = self.clock.latest
                if self.clock.observe(boot):
                    new_segment = True
                    self._write_meta(
                        "segment",
                        {
                            "index": str(self.clock.restarts),
                            "log_time_ns": str(t_ns),
                            "boot_s": repr(boot),
                            "previous_boot_s": repr(previous),
                        },
                    )
        try:
            self.writer.write(msg, t_ns, raw=bytes(msg.get_msgbuf()), peer=str(item.peer))
        except OSError as exc:
            self._fail(exc)
        self.messages += 1
        self.by_type[msg.get_type()] += 1
        if self.first_ns is None:
            self.first_ns = t_ns
        self.last_ns = t_ns
        if new_segment and self.on_segment is not None:
            self.on_segment(self.clock.restarts)

    def tick(self, now: float) -> None:
        if self.failed is not None or self._closed:
            return
        try:
            self.writer.flush_if_due(int(now * 1e9))
        except OSError as exc:
            self._fail(exc)

    def _write_meta(self, name: str, data: Mapping[str, str]) -> None:
        try:
            self.writer.add_metadata(name, data)
        except OSError as exc:
            self._fail(exc)

    def _fail(self, exc: OSError) -> None:
        where = self.path if self.path is not None else "the recording"
        why = "disk full" if exc.errno == errno.ENOSPC else (exc.strerror or str(exc)).lower()
        self.failed = (
            f"cannot write {where}: {why}; recording stopped after {self.messages} messages"
            " (what was written reads back up to its last complete chunk)"
        )
        self.writer.abandon()
        raise RecordingError(self.failed) from None

    def close(self, dropped: int = 0) -> None:
        """Write the ``recorder`` record and finish the file (unless it failed)."""
        if self._closed:
            return
        self._closed = True
        if self.failed is not None:
            return
        try:
            self.writer.add_metadata(
                "recorder",
                {
                    "messages": str(self.messages),
                    "dropped": str(dropped),
                    "segments": str(self.segments),
                    "by_type": json.dumps(dict(sorted(self.by_type.items()))),
                },
            )
            self.writer.close()
        except OSError as exc:
            self._closed = False
            self._fail(exc)

    def duration_s(self) -> float:
        if self.first_ns is None or self.last_ns is None:
            return 0.0
        return (self.last_ns - self.first_ns) * 1e-9

    def summary(self, dropped: int = 0) -> str:
        rate = self.messages / self.duration_s() if self.duration_s() > 0 else math.nan
        segs = f", {self.segments} segments (robot restarted)" if self.restarts else ""
        return (
            f"{self.messages} messages in {self.duration_s():.1f} s ({rate:.0f}/s),"
            f" {dropped} dropped{segs}"
        )
