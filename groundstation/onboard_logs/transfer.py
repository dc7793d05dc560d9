"""List, download and erase the robot's on-board logs over a session.

The sans-I/O operations (:mod:`protocol.services.log_client`) are fed from a
subscription to LOG_ENTRY and LOG_DATA and ticked here; what they send goes out on the
session's link.

- The log being written is the newest one while the robot is armed (HEARTBEAT's
  SAFETY_ARMED): the robot starts a log when it arms and finishes it when it disarms.
  ``--latest`` takes the newest finished log; the one being written is downloaded only
  when asked (``unfinished``), as far as it was written when listed.
- A download while the robot is armed runs: the robot paces LOG_DATA to what its line
  and its control loop allow (its loop keeps its period), but its newest log is not
  finished, which is said.
- After :data:`CHECK_AFTER_S` without a new block the list is asked for again: a log
  erased (or removed to make room) while it downloads ends the download at once, the
  partial file kept.
"""

from __future__ import annotations

import queue
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Final

from groundstation.errors import GroundstationError, NoAnswer, Refused, UsageError
from groundstation.onboard_logs.partial import PartialFile, partial_paths
from groundstation.session import Session
from protocol import messages as m
from protocol.errors import LogError
from protocol.links import Peer
from protocol.log import read_log
from protocol.services import LogDownloadOp, LogInfo, LogListOp
from protocol.services.log_client import erase_message

#: A download that gets no new block for this long (s) checks the log is still there.
CHECK_AFTER_S: Final = 3.0
#: How long ``erase`` waits for the list to show the logs gone (s).
ERASE_WAIT_S: Final = 5.0

Progress = Callable[[int, int], None]


class DownloadError(GroundstationError):
    """A download that could not finish; the message says what of it was kept."""


@dataclass(frozen=True)
class Listing:
    """The robot's logs, oldest first, and whether the newest is being written."""

    entries: list[LogInfo]
    armed: bool

    @property
    def writing_id(self) -> int | None:
        """The id of the log being written (the newest, while armed), or None."""
        return self.entries[-1].id if self.armed and self.entries else None

    def finished(self) -> list[LogInfo]:
        return [e for e in self.entries if e.id != self.writing_id]


@dataclass(frozen=True)
class Downloaded:
    """What a download did: the file, the log, bytes fetched now (a resumed download
    fetched the rest), seconds, requests sent, blocks received twice, and the check of
    the result as a log (``messages`` read, ``truncated`` for an unfinished log)."""

    path: Path
    entry: LogInfo
    fetched_bytes: int
    seconds: float
    requests: int
    duplicates: int
    resumed_from: int
    messages: int
    truncated: bool
    moved_from: int | None

    @property
    def rate_bytes_s(self) -> float:
        return self.fetched_bytes / self.seconds if self.seconds > 0 else 0.0


def _target(session: Session) -> tuple[int, int]:
    return (session.target, m.ROBOT_COMPID)


def _send(session: Session) -> Callable[[m.Message, Peer | None], None]:
    def send(msg: m.Message, _peer: Peer | None) -> None:
        session.connection.send(msg)

    return send


def _armed(session: Session) -> bool:
    beat = session.wait_robot(5.0, m.Heartbeat).msg
    return bool(beat.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED)


def list_logs(session: Session) -> Listing:
    """Every log on the robot. NoAnswer if the list does not come."""
    armed = _armed(session)
    sub = session.subscribe(m.LogEntry)
    try:
        op = LogListOp(_send(session), time.monotonic(), target=_target(session))
        while not op.done and op.error is None:
            try:
                item = sub.get(0.05)
                op.on_message(item.peer, item.msg, time.monotonic())
            except queue.Empty:
                pass
            op.tick(time.monotonic())
    finally:
        session.unsubscribe(sub)
    if op.error is not None:
        raise NoAnswer(session.why_silent(op.error))
    return Listing(op.sorted_entries(), armed)


def default_name(entry: LogInfo) -> Path:
    """``log-YYYYmmdd-HHMMSS.mcap`` of the log's start (UTC): the same log keeps its
    name when its id shifts, so a second run finds its partial file."""
    stamp = datetime.fromtimestamp(entry.time_utc, UTC).strftime("%Y%m%d-%H%M%S")
    return Path(f"log-{stamp}.mcap")


def choose(listing: Listing, log_id: int | None, *, unfinished: bool) -> LogInfo:
    """The log to download: ``log_id``, or the newest finished one (None)."""
    if log_id is None:
        finished = listing.finished()
        if not finished:
            if listing.writing_id is not None:
                raise Refused(
                    f"the robot has no finished log: log {listing.writing_id} is being written"
                    " (the robot is armed); disarm it (`stop`) first, or download it as it"
                    " is with its id and --unfinished"
                )
            raise Refused("the robot has no logs (start it with `sim serve --log-dir DIR`)")
        return finished[-1]
    found = [e for e in listing.entries if e.id == log_id]
    if not found:
        have = f"it has logs 1-{len(listing.entries)}" if listing.entries else "it has no logs"
        raise Refused(f"no log {log_id} on the robot: {have} (see `log list`)")
    if log_id == listing.writing_id and not unfinished:
        raise Refused(
            f"log {log_id} is being written (the robot is armed): disarm it (`stop`) to"
            " finish it, or pass --unfinished for what it holds so far"
        )
    return found[0]


def resume_point(
    out: Path, entry: LogInfo, listing: Listing
) -> tuple[LogInfo, set[int], int | None]:
    """The log to fetch into ``out`` and the blocks its partial file already holds.

    A partial file of another log is refused (it is kept). The partial file's log is
    looked for by start time and size, since its id may have shifted: the id it has now
    is used, and the old one returned."""
    saved = PartialFile.saved(out)
    if saved is None:
        return entry, set(), None
    old, have = saved
    same = [e for e in listing.entries if (e.time_utc, e.size) == (old.time_utc, old.size)]
    if not same:
        part, _ = partial_paths(out)
        raise Refused(
            f"{part} holds part of a log of {old.size} bytes started"
            f" {_utc(old.time_utc)}, which the robot no longer has (erased, or removed to"
            f" make room): remove {part} to download into {out} afresh"
        )
    now = same[0]
    if (now.time_utc, now.size) != (entry.time_utc, entry.size):
        part, _ = partial_paths(out)
        raise UsageError(
            f"{part} holds part of log {now.id} (started {_utc(now.time_utc)}), not of log"
            f" {entry.id}: give another --out, or download log {now.id}"
        )
    return now, have, (old.id if old.id != now.id else None)


def _utc(t: int) -> str:
    return datetime.fromtimestamp(t, UTC).strftime("%Y-%m-%d %H:%M:%S UTC")


def download(
    session: Session,
    entry: LogInfo,
    out: Path,
    listing: Listing,
    *,
    progress: Progress | None = None,
    unfinished: bool = False,
) -> Downloaded:
    """Download ``entry`` into ``out`` through its partial file, resuming it if it is of
    the same log; check the result is complete and opens as a log, then rename it.

    Raises DownloadError (the partial file kept) if the robot stops sending or the log
    goes, PartialFileError for a full disk, Refused for a partial file of another log."""
    entry, have, moved_from = resume_point(out, entry, listing)
    partial = PartialFile(out, entry, have, resumed=bool(have))
    resumed_from = partial.held_bytes()
    op = LogDownloadOp(
        _send(session),
        time.monotonic(),
        entry,
        partial.write,
        target=_target(session),
        have=have,
    )
    partial.have = op.have
    sub = session.subscribe(m.LogData, m.LogEntry)
    start = time.monotonic()
    checked = start
    try:
        while not op.done:
            now = time.monotonic()
            try:
                item = sub.get(0.02)
            except queue.Empty:
                pass
            else:
                op.on_message(item.peer, item.msg, now)
                for item in sub.drain():
                    op.on_message(item.peer, item.msg, now)
            now = time.monotonic()
            op.tick(now)
            partial.checkpoint(now)
            if progress is not None:
                progress(op.received, entry.size)
            if op.error is not None:
                raise DownloadError(f"{op.error}; {_kept(partial)}")
            if now - op.last_new >= CHECK_AFTER_S and now - checked >= CHECK_AFTER_S:
                checked = now
                session.unsubscribe(sub)
                still = list_logs(session)
                sub = session.subscribe(m.LogData, m.LogEntry)
                if not any(
                    (e.time_utc, e.size) == (entry.time_utc, entry.size) for e in still.entries
                ):
                    raise DownloadError(
                        f"log {entry.id} is gone from the robot (erased, or removed to make"
                        f" room) part way; {_kept(partial)}, which cannot be finished"
                    )
        partial.checkpoint(force=True)
    except KeyboardInterrupt:
        op.cancel()
        partial.checkpoint(force=True)
        partial.close()
        raise
    except BaseException:
        op.cancel()
        try:
            partial.checkpoint(force=True)
        finally:
            partial.close()
        raise
    finally:
        session.unsubscribe(sub)
    seconds = time.monotonic() - start
    messages, truncated = _check_log(partial.path, entry, unfinished=unfinished, partial=partial)
    path = partial.finish()
    return Downloaded(
        path=path,
        entry=entry,
        fetched_bytes=entry.size - resumed_from,
        seconds=seconds,
        requests=op.requests,
        duplicates=op.duplicates,
        resumed_from=resumed_from,
        messages=messages,
        truncated=truncated,
        moved_from=moved_from,
    )


def _kept(partial: PartialFile) -> str:
    return (
        f"kept {partial.path} ({partial.held_bytes()} of {partial.entry.size} bytes):"
        " run the same command again to resume"
    )


def _check_log(
    path: Path, entry: LogInfo, *, unfinished: bool, partial: PartialFile
) -> tuple[int, bool]:
    """Open the downloaded bytes as a log: the messages it holds, whether truncated."""
    size = path.stat().st_size
    if size < entry.size:
        raise DownloadError(f"{path}: {size} of {entry.size} bytes on disk; {_kept(partial)}")
    try:
        log = read_log(path)
    except LogError as exc:
        raise DownloadError(f"the downloaded log does not open as a log: {exc}") from None
    if (log.truncated and not unfinished) or log.problems:
        damage = "; ".join(log.problems) or "it ends before its writer finished it"
        raise DownloadError(f"the downloaded log {path} is damaged: {damage}")
    return sum(len(t) for t in log.tables.values()), log.truncated


def erase(session: Session) -> tuple[int, int]:
    """LOG_ERASE, until the list shows every finished log gone: (erased, left). The log
    being written stays. NoAnswer if the list still shows them after ERASE_WAIT_S."""
    before = list_logs(session)
    deadline = time.monotonic() + ERASE_WAIT_S
    while True:
        session.connection.send(erase_message(_target(session)))
        after = list_logs(session)
        if not after.finished():
            return len(before.finished()), len(after.entries)
        if time.monotonic() > deadline:
            raise NoAnswer(
                f"log erase: the robot still lists {len(after.finished())} finished logs"
                f" after {ERASE_WAIT_S:g} s of LOG_ERASE"
            )
