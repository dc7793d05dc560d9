"""What the mission file formats share: the file's content, its errors, number texts."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Final

from analysis.inputs import read_whole
from groundstation.errors import UsageError
from groundstation.parmfile import format_value
from protocol.services import MissionItem
from protocol.services.mission_items import GLOBAL_FRAMES, GLOBAL_SCALE, LOCAL_FRAMES, LOCAL_SCALE

#: The largest mission file read (a thousand items are some 100 kB).
MAX_FILE_BYTES: Final = 4 << 20
#: How much of a bad line an error shows.
ECHOED_CHARS: Final = 80


@dataclass
class MissionFile:
    """A mission file's content.

    ``mission`` are the items as the robot numbers them (the first is 0, no home);
    ``lines`` the file line each came from (None where the format has no lines to
    name, a .plan). ``fence`` is None when the format carries none (QGC WPL, CSV), a
    list (maybe empty) when it does (a .plan's geoFence). ``home`` is the file's home
    (latitude, longitude deg, altitude m) if it names one.
    """

    mission: list[MissionItem]
    lines: list[int | None] = field(default_factory=list)
    fence: list[MissionItem] | None = None
    home: tuple[float, float, float] | None = None

    def line_of(self, seq: int) -> int | None:
        return self.lines[seq] if 0 <= seq < len(self.lines) else None


def read_text(path: Path) -> str:
    """The whole text of ``path``; UsageError (exit status 2) if it cannot be read."""
    try:
        return read_whole(path, limit_bytes=MAX_FILE_BYTES).decode("utf-8", errors="replace")
    except FileNotFoundError:
        raise UsageError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise UsageError(f"{path}: is a folder") from None
    except OSError as exc:
        raise UsageError(f"cannot read {path}: {exc.strerror}") from None


def problem(path: Path, line: int, raw: str, why: str) -> UsageError:
    """A bad line: ``FILE:LINE: 'the line': why``."""
    text = raw.strip()
    if len(text) > ECHOED_CHARS:
        text = text[:ECHOED_CHARS] + "..."
    return UsageError(f"{path}:{line}: {text!r}: {why}")


def number(text: str) -> float:
    """A number as mission files write it (``nan`` for an unused parameter); ValueError
    if it is not one."""
    t = text.strip()
    try:
        if "_" in t:  # Python's 1_0 (ten), which no file writes
            raise ValueError(t)
        value = float(t)
    except ValueError:
        raise ValueError(t) from None
    if math.isinf(value):
        raise ValueError(t)
    return value


def xy_int(value: float, frame: int) -> int:
    """A file's x or y (degrees in a global frame, metres in a local one, the raw value
    of a parameter otherwise) as MISSION_ITEM_INT's int32."""
    if not math.isfinite(value):
        return 0
    if frame in GLOBAL_FRAMES:
        scaled = value * GLOBAL_SCALE
    elif frame in LOCAL_FRAMES:
        scaled = value * LOCAL_SCALE
    else:
        scaled = value
    if not -(2**31) <= scaled < 2**31:
        raise ValueError(f"{value:g} is beyond what MISSION_ITEM_INT carries")
    return round(scaled)


def xy_text(value: int, frame: int) -> str:
    """MISSION_ITEM_INT's x or y as a file writes it (exactly: it reads back the same)."""
    if frame in GLOBAL_FRAMES:
        return f"{value / GLOBAL_SCALE:.7f}"
    if frame in LOCAL_FRAMES:
        return f"{value / LOCAL_SCALE:.4f}"
    return str(value)


def xy_value(value: int, frame: int) -> float:
    if frame in GLOBAL_FRAMES:
        return round(value / GLOBAL_SCALE, 7)
    if frame in LOCAL_FRAMES:
        return round(value / LOCAL_SCALE, 4)
    return float(value)


def metres(value: float) -> str:
    """Metres to a tenth of a millimetre (what MISSION_ITEM_INT holds), without trailing
    zeros."""
    text = f"{value:.4f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def param_text(value: float) -> str:
    """A float32 parameter with the fewest digits that give it back."""
    return "nan" if math.isnan(value) else format_value(value)
