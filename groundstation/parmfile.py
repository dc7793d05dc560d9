"""Parameter files as MAVProxy and QGroundControl write them, read and written.

- MAVProxy's ``.parm`` (also Mission Planner's): one ``NAME VALUE`` a line (a comma may
  stand for the space), ``#`` starts a comment. Written with the name padded to 16
  characters, as MAVProxy's ``param save`` does.
- QGroundControl's ``.params``: ``#`` comment lines, then one tab-separated line per
  parameter: vehicle id, component id, name, value, MAV_PARAM_TYPE.

Both are read by :func:`read_param_file`, whatever the file's name; :func:`write_param_file`
chooses by the extension (``.params``: QGroundControl, anything else: MAVProxy). Values
are written with the fewest digits that give the float32 back exactly (what the robot
holds), so a file saved and loaded again changes nothing.
"""

from __future__ import annotations

import math
import re
import struct
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Final

from analysis.inputs import read_whole
from analysis.outputs import atomic_output
from groundstation.errors import UsageError

MAX_NAME_LEN: Final = 16
#: The largest parameter file read (a robot's whole table is a few kB).
MAX_FILE_BYTES: Final = 1 << 20
_NAME: Final = re.compile(r"[A-Za-z0-9_]+")
_F32: Final = struct.Struct("<f")
MAV_PARAM_TYPE_REAL32: Final = 9
#: A value as a parameter file writes it (digits, a point, an exponent). float() alone
#: also takes Python's ``1_0`` (ten), which no ground station writes.
_NUMBER: Final = re.compile(
    r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|[+-]?(?:nan|inf)", re.I
)
#: QGroundControl's type column, MAV_PARAM_TYPE: the whole numbers each integer type holds
#: (UINT8 .. INT64), None for REAL32 and REAL64.
_PARAM_TYPES: Final[dict[str, tuple[int, int] | None]] = {
    "1": (0, 2**8 - 1), "2": (-(2**7), 2**7 - 1),
    "3": (0, 2**16 - 1), "4": (-(2**15), 2**15 - 1),
    "5": (0, 2**32 - 1), "6": (-(2**31), 2**31 - 1),
    "7": (0, 2**64 - 1), "8": (-(2**63), 2**63 - 1),
    "9": None, "10": None,
}  # fmt: skip
#: How much of a bad line an error shows.
ECHOED_CHARS: Final = 80


@dataclass(frozen=True)
class ParamLine:
    """One parameter of a file and the line (1-based) it is on."""

    name: str
    value: float
    line: int
    vehicle: int | None = None
    """The vehicle (MAVLink system) id of a QGroundControl line; None in a .parm."""


def format_value(value: float) -> str:
    """The shortest decimal text that reads back as the same float32 as ``value``, with
    its digits written out as Python writes a float (300, not 3e+02; 1e-05 and 1e+20
    stay short)."""
    if not math.isfinite(value):
        return repr(value)
    target = _F32.pack(value)
    for digits in range(1, 10):
        text = f"{value:.{digits}g}"
        try:
            if _F32.pack(float(text)) == target:
                break
        except OverflowError:  # rounded up past the largest float32
            continue
    else:
        text = f"{value:.9g}"
    # repr gives the same digits (it is the shortest text of that float64), in positional
    # notation wherever Python uses it.
    shown = repr(float(text))
    return shown[:-2] if shown.endswith(".0") else shown


def _problem(path: Path, line: int, raw: str, why: str) -> UsageError:
    text = raw.strip()
    if len(text) > ECHOED_CHARS:  # a line of megabytes is named, not echoed whole
        text = text[:ECHOED_CHARS] + "..."
    return UsageError(f"{path}:{line}: {text!r}: {why}")


def read_param_file(path: Path) -> list[ParamLine]:
    """The parameters of a .parm or .params file, in file order.

    Raises UsageError naming the file, the line number and what is wrong with it (the
    line shown cut to :data:`ECHOED_CHARS`): a line that is not NAME VALUE (or
    QGroundControl's five fields), a value that is not a finite number as files write
    them, a name that is not a parameter name, a name given twice; in QGroundControl's
    lines, ids other than the first line's, a type that is not a MAV_PARAM_TYPE or a
    value its integer type cannot hold.
    """
    try:
        # Once, whole: /dev/stdin, a shell's <(...) or a FIFO is read as a file is.
        text = read_whole(path, limit_bytes=MAX_FILE_BYTES).decode("utf-8", errors="replace")
    except FileNotFoundError:
        raise UsageError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise UsageError(f"{path}: is a folder") from None
    except OSError as exc:
        raise UsageError(f"cannot read {path}: {exc.strerror}") from None
    out: list[ParamLine] = []
    seen: dict[str, int] = {}
    vehicle: tuple[str, str] | None = None  # QGroundControl's ids, from the first line
    for number, raw in enumerate(text.splitlines(), start=1):
        body = raw.split("#", 1)[0].strip()
        if not body:
            continue
        fields = body.split("\t")
        type_text, line_vehicle = "", None  # QGroundControl's columns; a .parm has none
        if len(fields) == 5:  # QGroundControl: vehicle, component, name, value, type
            vehicle_text, component_text = fields[0].strip(), fields[1].strip()
            name, value_text = fields[2].strip(), fields[3].strip()
            ids = (vehicle_text, component_text)
            if not (vehicle_text.isascii() and vehicle_text.isdigit()):
                raise _problem(path, number, raw, f"vehicle id {vehicle_text!r} is not a number")
            if vehicle is None:
                vehicle = ids
            elif ids != vehicle:
                raise _problem(
                    path,
                    number,
                    raw,
                    f"vehicle {vehicle_text}, component {component_text}: the file's first"
                    f" parameter is for vehicle {vehicle[0]}, component {vehicle[1]}",
                )
            line_vehicle = int(vehicle_text)
            type_text = fields[4].strip()
            if type_text not in _PARAM_TYPES:
                raise _problem(
                    path, number, raw, f"type {type_text!r} is not a MAV_PARAM_TYPE (1 to 10)"
                )
        else:
            fields = body.replace(",", " ").split()
            if len(fields) != 2:
                raise _problem(
                    path, number, raw, "expected NAME VALUE (or QGroundControl's 5 fields)"
                )
            name, value_text = fields
        if not _NAME.fullmatch(name) or len(name) > MAX_NAME_LEN:
            raise _problem(path, number, raw, f"{name!r} is not a parameter name")
        if not _NUMBER.fullmatch(value_text):
            shown = value_text if len(value_text) <= ECHOED_CHARS else value_text[:20] + "..."
            raise _problem(path, number, raw, f"{shown!r} is not a number")
        value = float(value_text)
        if not math.isfinite(value):
            raise _problem(path, number, raw, f"{value_text} is not a finite number")
        bounds = _PARAM_TYPES.get(type_text)
        if bounds is not None and not (value.is_integer() and bounds[0] <= value <= bounds[1]):
            raise _problem(
                path,
                number,
                raw,
                f"{value_text} is not what its type {type_text} holds (whole numbers"
                f" {bounds[0]} to {bounds[1]})",
            )
        if name in seen:
            raise _problem(path, number, raw, f"{name} is given twice (line {seen[name]} too)")
        seen[name] = number
        out.append(ParamLine(name, value, number, line_vehicle))
    return out


def render_param_file(
    path: Path,
    values: Mapping[str, float],
    *,
    source: str = "",
    system: int = 1,
    component: int = 1,
) -> str:
    """The text of a parameter file for ``values``, in the format ``path`` names."""
    stamp = time.strftime("%Y-%m-%d %H:%M:%S")
    names = sorted(values)
    if path.suffix.lower() == ".params":
        lines = [
            f"# Onboard parameters for Vehicle {system}",
            "#",
            f"# balancebot, saved {stamp}" + (f" from {source}" if source else ""),
            "#",
            "# Vehicle-Id Component-Id Name Value Type",
        ]
        lines += [
            f"{system}\t{component}\t{n}\t{format_value(values[n])}\t{MAV_PARAM_TYPE_REAL32}"
            for n in names
        ]
    else:
        lines = [f"# balancebot parameters, saved {stamp}" + (f" from {source}" if source else "")]
        lines += [f"{n:<16} {format_value(values[n])}" for n in names]
    return "\n".join(lines) + "\n"


def write_param_file(path: Path, values: Mapping[str, float], *, source: str = "") -> None:
    """Write ``values`` to ``path`` (see :func:`render_param_file`), whole or not at all:
    an OSError naming ``path`` if it cannot be written (a full disk)."""
    text = render_param_file(path, values, source=source)
    with atomic_output(path) as tmp:  # whole or not at all; a device is written through
        tmp.write_text(text)
