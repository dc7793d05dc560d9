"""Reductions over the selected rows of long columns, a block of rows at a time.

An hour's log has 720k rows a message type, and a float64 copy of one column is 5.8 MB:
a measure made of whole-column temporaries holds several times the log. The run's
measures (:func:`analysis.metrics.control_metrics`) are folds instead, over
:data:`BLOCK` rows at a time, each block's values made in float64 as the whole-column
code makes them, so each result is the same to the bit: a maximum, a first or a last row
does not depend on how the rows are cut, and a mean is taken once, over one array of
every selected row's value (:class:`Squares`, the one whole-length temporary).
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

BLOCK: Final = 65536
"""Rows a block: 0.5 MB a float64 temporary."""


def blocks(n: int, block: int = BLOCK) -> Iterator[slice]:
    """The rows ``0 .. n`` as consecutive slices of at most ``block`` rows."""
    for lo in range(0, n, block):
        yield slice(lo, min(n, lo + block))


def first_true(mask: NDArray[np.bool_]) -> int | None:
    """The first row where ``mask`` holds, None if none."""
    k = int(np.argmax(mask)) if mask.size else 0
    return k if mask.size and bool(mask[k]) else None


def last_true(mask: NDArray[np.bool_]) -> int | None:
    """The last row where ``mask`` holds, None if none."""
    k = first_true(mask[::-1])
    return None if k is None else mask.size - 1 - k


class Maximum:
    """The largest of the values folded in (NaN if any is NaN, as ``np.max``), None if
    none was."""

    def __init__(self) -> None:
        self.parts: list[float] = []

    def add(self, values: NDArray[Any]) -> None:
        if values.size:
            self.parts.append(float(np.max(values)))

    @property
    def value(self) -> float | None:
        return float(np.max(np.asarray(self.parts))) if self.parts else None


class LastRow:
    """The last row (of the whole column) where a block's condition held."""

    def __init__(self) -> None:
        self.row: int | None = None

    def add(self, rows: NDArray[np.intp], condition: NDArray[np.bool_]) -> None:
        k = last_true(condition)
        if k is not None:
            self.row = int(rows[k])


class Squares:
    """``mean(y * y)`` over every selected row, as ``np.mean`` takes it of the whole
    selection: the squares written block by block into one array, averaged once."""

    def __init__(self, n: int) -> None:
        self.out = np.empty(n, dtype=np.float64)
        self.k = 0

    def add(self, y: NDArray[np.float64]) -> None:
        np.multiply(y, y, out=self.out[self.k : self.k + y.size])
        self.k += y.size

    def mean(self) -> float:
        return float(np.mean(self.out[: self.k]))
