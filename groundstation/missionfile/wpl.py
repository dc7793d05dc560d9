"""The plain waypoint file MAVProxy's ``wp`` and QGroundControl read and write.

The first line is ``QGC WPL 110``; then one item a line, tab-separated (spaces are taken
too): index, current, frame, command, param1-4, x, y, z, autocontinue. x and y are
degrees in a global frame, metres in a local one. Item 0 is home (ArduPilot's
numbering): it is read as the file's home and not sent, and written from the robot's
start point; the items after it are the robot's 0, 1, ... (PX4's numbering).
"""

from __future__ import annotations

from pathlib import Path
from typing import Final

from groundstation.missionfile.common import (
    MissionFile,
    number,
    param_text,
    problem,
    read_text,
    xy_int,
    xy_text,
)
from protocol.services import MissionItem

HEADER: Final = "QGC WPL 110"
_FIELDS: Final = 12


def is_wpl(text: str) -> bool:
    return text.lstrip("\ufeff").startswith("QGC WPL")


def read_wpl(path: Path, text: str | None = None) -> MissionFile:
    """The items of a QGC WPL 110 file; UsageError naming the line of the first bad one."""
    text = read_text(path) if text is None else text
    rows = text.lstrip("\ufeff").splitlines()
    if not rows or rows[0].strip() != HEADER:
        first = rows[0] if rows else ""
        raise problem(path, 1, first, f"expected {HEADER!r} (a QGC WPL 110 waypoint file)")
    out = MissionFile([])
    expected = 0
    for line, raw in enumerate(rows[1:], start=2):
        if not raw.strip():
            continue
        fields = raw.split("\t") if "\t" in raw else raw.split()
        if len(fields) != _FIELDS:
            raise problem(
                path,
                line,
                raw,
                f"expected {_FIELDS} fields (index, current, frame, command, param1-4, x, y,"
                f" z, autocontinue), found {len(fields)}",
            )
        try:
            index, _current, frame, command = (int(f.strip()) for f in fields[:4])
            autocontinue = int(fields[11].strip())
        except ValueError:
            raise problem(
                path, line, raw, "index, current, frame, command and autocontinue are whole numbers"
            ) from None
        if index != expected:
            raise problem(path, line, raw, f"item {index} where item {expected} was expected")
        expected += 1
        try:
            p1, p2, p3, p4, x, y, z = (number(f) for f in fields[4:11])
        except ValueError as exc:
            raise problem(path, line, raw, f"{str(exc)!r} is not a number") from None
        if index == 0:
            out.home = (x, y, z)  # home, by the format's convention: the robot's own start
            continue
        try:
            item = MissionItem(
                command=command,
                frame=frame,
                x=xy_int(x, frame),
                y=xy_int(y, frame),
                z=z,
                param1=p1,
                param2=p2,
                param3=p3,
                param4=p4,
                autocontinue=autocontinue,
            )
        except (ValueError, OverflowError) as exc:
            raise problem(path, line, raw, str(exc)) from None
        out.mission.append(item)
        out.lines.append(line)
    return out


def render_wpl(items: list[MissionItem], home: tuple[float, float, float]) -> str:
    """The text of a QGC WPL 110 file: ``home`` (lat, lon deg, alt m) as item 0, then
    the items."""
    lat, lon, alt = home
    lines = [HEADER, f"0\t1\t0\t16\t0\t0\t0\t0\t{lat:.7f}\t{lon:.7f}\t{param_text(alt)}\t1"]
    for seq, item in enumerate(items, start=1):
        fields = [
            str(seq),
            "0",
            str(item.frame),
            str(item.command),
            *(param_text(p) for p in item.params),
            xy_text(item.x, item.frame),
            xy_text(item.y, item.frame),
            param_text(item.z),
            str(item.autocontinue),
        ]
        lines.append("\t".join(fields))
    return "\n".join(lines) + "\n"
