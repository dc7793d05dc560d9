"""The checks of numbers on the command line, made as they are parsed, before any work.

- :func:`float32`: a value that travels in MAVLink, packed as a float32 (a command's
  param, a parameter's value). It must be finite and within float32's range, so that
  ``goto 1e308`` is a usage error before anything is sent, not a packing failure.
- :func:`finite`: any other number (a time, a noise, a scenario's setting), which must
  be finite.
- :func:`serial_baud`: a serial line's baud, one of the rates the serial layer takes.

Each is an option's or argument's ``callback=`` (``min``/``max`` keep working beside
it); a refusal is a usage error: one line, exit status 2.
"""

from __future__ import annotations

import math
import struct
from typing import Final, TypeVar

import typer

from protocol.errors import LinkError
from protocol.links.line import check_baud

_F32: Final = struct.Struct("<f")
#: The largest finite float32, what MAVLink's float fields carry at most.
FLOAT32_MAX: Final = 3.4028234663852886e38

F = TypeVar("F", float, float | None)


def fits_float32(value: float) -> bool:
    """Whether ``value`` packs as a finite float32 (what ``struct`` takes with ``f``)."""
    if not math.isfinite(value):
        return False
    try:
        _F32.pack(value)
    except OverflowError:  # beyond the largest float32 once rounded to one
        return False
    return True


def finite(value: F) -> F:
    """``value`` (None for an option not given), refused if NaN or infinite."""
    if value is not None and not math.isfinite(value):
        raise typer.BadParameter(f"{value} is not a finite number")
    return value


def float32(value: F) -> F:
    """``value`` (None for an option not given), refused unless MAVLink can carry it."""
    if value is not None and not fits_float32(finite(value)):
        raise typer.BadParameter(
            f"{value:g} is beyond what MAVLink carries (a float32, at most"
            f" {FLOAT32_MAX:.8g} in size)"
        )
    return value


def serial_baud(value: int | None) -> int | None:
    """``value`` (None for an option not given), refused unless the serial layer takes it."""
    if value is None:
        return None
    try:
        return check_baud(value)
    except LinkError as exc:
        raise typer.BadParameter(str(exc)) from None
