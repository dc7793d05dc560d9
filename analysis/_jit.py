"""Typed front of numba's decorators for the analysis kernels.

The kernels run on worker threads and Dask workers while other threads read files, so
they release the GIL (``nogil``); they are cached on disk next to the sources like the
robot's core. The wrappers keep the signatures visible to mypy.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba

F = TypeVar("F", bound=Callable[..., Any])


def njit(fn: F) -> F:
    """Compile ``fn`` in nopython mode, GIL released, cached on disk."""
    return cast(F, numba.njit(cache=True, nogil=True)(fn))


def njit_parallel(fn: F) -> F:
    """Compile ``fn`` with its ``prange`` loops spread over all cores, cached on disk."""
    return cast(F, numba.njit(cache=True, nogil=True, parallel=True)(fn))
