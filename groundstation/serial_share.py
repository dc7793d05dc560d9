"""Which ground-station process owns which serial device, so that others share it.

The process that opens a serial device first holds it (an exclusive lock) and relays it
on loopback UDP (:class:`protocol.relay.SharedSerialLink`); it says so in small files in
the user's runtime folder (``$XDG_RUNTIME_DIR/balancebot/serial``, else
``/tmp/balancebot-UID/serial``, mode 0700): one under the path it was given and one under
the node that path resolves to. A later process given the same path (or another name of
the node) finds a file and reaches the robot through the relay instead; so does one given
a symlink re-pointed at a new node after a replug, which the holder has reopened. A file
whose process is gone is stale and ignored.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from groundstation.errors import GroundstationError


@dataclass(frozen=True)
class Owner:
    """The process that holds a device: its pid, relay URL and what it runs."""

    device: str
    pid: int
    relay_url: str
    command: str
    since: float
    """Unix seconds."""


def runtime_dir() -> Path:
    """The folder of the ownership files (created, mode 0700)."""
    base = os.environ.get("XDG_RUNTIME_DIR")
    root = (
        Path(base) / "balancebot"
        if base
        else Path(tempfile.gettempdir()) / (f"balancebot-{os.getuid()}")
    )
    folder = root / "serial"
    try:
        folder.mkdir(parents=True, exist_ok=True, mode=0o700)
    except OSError as exc:
        raise GroundstationError(f"cannot create {folder}: {exc.strerror}") from None
    return folder


def _file_for(path: str) -> Path:
    return runtime_dir() / (path.strip("/").replace("/", "-") + ".json")


def _files_of(device: str) -> list[Path]:
    """The ownership files of ``device``: under the path as given (a symlink such as
    /dev/serial/by-id/... stays that device when it is re-pointed at a new node after a
    replug) and under the node it resolves to now (so that two names of one node meet)."""
    given, real = os.path.abspath(device), os.path.realpath(device)
    return [_file_for(given)] if given == real else [_file_for(given), _file_for(real)]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # someone else's process, alive
    return True


def find_owner(device: str) -> Owner | None:
    """The live process that holds ``device``, if any (a stale file is removed)."""
    for path in _files_of(device):
        try:
            data = json.loads(path.read_text())
            owner = Owner(**data)
        except (OSError, ValueError, TypeError):
            continue
        if owner.pid == os.getpid() or not _alive(owner.pid):
            with contextlib.suppress(OSError):
                path.unlink()
            continue
        return owner
    return None


def wait_for_owner(device: str, timeout: float) -> Owner | None:
    """The owner of ``device``, waiting up to ``timeout`` s for one that is starting."""
    deadline = time.monotonic() + timeout
    while True:
        owner = find_owner(device)
        if owner is not None or time.monotonic() >= deadline:
            return owner
        time.sleep(0.05)


class Registration:
    """This process's claim on a device, removed by :meth:`release` (or at exit)."""

    def __init__(self, device: str, relay_url: str, command: str):
        self.owner = Owner(os.path.realpath(device), os.getpid(), relay_url, command, time.time())
        self.paths = _files_of(device)
        for path in self.paths:
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            try:
                tmp.write_text(json.dumps(asdict(self.owner)))
                os.replace(tmp, path)  # atomic: a reader sees the old file or the new
            except OSError as exc:
                raise GroundstationError(f"cannot write {path}: {exc.strerror}") from None

    def release(self) -> None:
        for path in self.paths:
            try:
                data = json.loads(path.read_text())
            except (OSError, ValueError):
                continue
            if data.get("pid") == os.getpid():
                with contextlib.suppress(OSError):
                    path.unlink()
