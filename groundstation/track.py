"""The robot's track in the plane as the displays draw it: a point each time it has
moved :data:`TRACK_STEP_M` from the last one kept, so that a robot standing still adds
nothing and a drive costs a hundred points a metre, however long it lasts. The
dashboard's view from above and the Rerun feed keep the same points.
"""

from __future__ import annotations

import math
from typing import Final

import numpy as np
import numpy.typing as npt

#: How far the robot moves between two points of its track (m).
TRACK_STEP_M: Final = 0.01


class TrackThinner:
    """Which poses of a stream start a new point of the track (state: the last kept)."""

    def __init__(self, step_m: float = TRACK_STEP_M):
        self.step_m = step_m
        self.last: tuple[float, float] | None = None

    def reset(self) -> None:
        """Start afresh (the robot restarted: a new start, a new plane)."""
        self.last = None

    def keep(self, north: npt.ArrayLike, east: npt.ArrayLike) -> npt.NDArray[np.intp]:
        """The rows of (``north``, ``east``, m, shape (n,)) kept, in order; non-finite
        rows are skipped."""
        n = np.asarray(north, dtype=np.float64)
        e = np.asarray(east, dtype=np.float64)
        kept: list[int] = []
        last = self.last
        step = self.step_m
        for k, (pn, pe) in enumerate(zip(n.tolist(), e.tolist(), strict=True)):
            if not (math.isfinite(pn) and math.isfinite(pe)):
                continue
            if last is None or math.hypot(pn - last[0], pe - last[1]) >= step:
                kept.append(k)
                last = (pn, pe)
        self.last = last
        return np.asarray(kept, dtype=np.intp)
