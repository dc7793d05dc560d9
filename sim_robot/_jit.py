"""Typed front of numba's decorators.

The compiled core is cached next to the sources (``cache=True``), so a second process
starts in well under a second. numba decorators are untyped; these wrappers keep the
decorated functions' signatures visible to mypy.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba

F = TypeVar("F", bound=Callable[..., Any])


def njit(fn: F) -> F:
    """Compile ``fn`` in nopython mode, cached on disk."""
    return cast(F, numba.njit(cache=True)(fn))


def njit_parallel(fn: F) -> F:
    """Compile ``fn`` in nopython mode with ``prange`` loops run on all cores, cached."""
    return cast(F, numba.njit(cache=True, parallel=True)(fn))
