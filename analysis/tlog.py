"""`log import-tlog`: a MAVProxy / QGroundControl telemetry log into the project's MCAP.

A tlog is a sequence of (big-endian uint64 microseconds since the Unix epoch, one
MAVLink frame). pymavlink reads it with the balancebot dialect; every frame is written
decoded on its channel and raw on ``/raw/mavlink`` with its receive time as log time
(clock ``unix``), like a ground-station recording. The first value of each parameter
seen in the log becomes the ``params`` metadata (the parameters in force at the start,
as far as the log tells); every PARAM_VALUE is kept as a message.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from analysis.errors import LogFileError
from analysis.outputs import atomic_output


@dataclass(frozen=True)
class Imported:
    source: str
    out: str
    messages: int
    skipped: int
    params: int


def _frames(path: Path) -> Iterator[tuple[float, Any]]:
    os.environ.setdefault("MAVLINK20", "1")
    from protocol.messages import register_with_mavutil

    register_with_mavutil()
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(path), dialect="balancebot", notimestamps=False)
    try:
        while True:
            msg = conn.recv_msg()
            if msg is None:
                break
            yield float(getattr(msg, "_timestamp", 0.0)), msg
    finally:
        conn.close()


def import_tlog(
    path: str | Path, out: str | Path, *, progress: Callable[[int, int], None] | None = None
) -> Imported:
    """Convert the tlog at ``path`` into an MCAP log at ``out``."""
    from protocol.errors import LogError
    from protocol.log import LogWriter

    src = Path(path)
    if not src.is_file():
        raise LogFileError(f"{src}: no such file")
    params: dict[str, float] = {}
    count = 0
    for _t, msg in _frames(src):
        if msg.get_type() == "BAD_DATA":
            continue
        count += 1
        if msg.get_type() == "PARAM_VALUE":
            name = str(msg.param_id).rstrip("\0")
            params.setdefault(name, float(msg.param_value))
    if count == 0:
        raise LogFileError(f"{src}: no MAVLink frame found: not a tlog")
    written = skipped = 0
    size = src.stat().st_size
    with (
        atomic_output(out) as tmp,
        LogWriter(
            tmp,
            source="tlog import",
            clock="unix",
            params=params or None,
            metadata={"tlog": src.name},
        ) as log,
    ):
        for t, msg in _frames(src):
            name = msg.get_type()
            if name == "BAD_DATA":
                skipped += 1
                continue
            try:
                log.write(msg, round(t * 1e9), raw=bytes(msg.get_msgbuf()), peer="tlog")
            except LogError:  # a message of another dialect: count it, keep going
                skipped += 1
                continue
            written += 1
            if progress is not None and written % 2000 == 0:
                progress(min(size, written * 60), size)
        if written == 0:  # frames by chance in noise, or of another dialect: nothing kept
            raise LogFileError(
                f"{src}: no MAVLink message of this robot's dialect found ({skipped} frames"
                " skipped): not a tlog of it; nothing written"
            )
    return Imported(str(src), str(out), written, skipped, len(params))
