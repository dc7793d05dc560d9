"""How well a run followed a path in the plane (``sim scenario``, ``sim sweep``): each
waypoint's closest approach and the cross-track error, measured on a position trace (the
plant's truth where the log has it).

The path is the polyline from the start through the waypoints in order. A waypoint's
miss is the closest the trace comes to it on its first visit after the previous
waypoint's (the first stretch within half the leg's length of it; the closest after the
previous one's if it never comes that near), so a path that returns to the start, or
crosses itself, is judged on the visit its order means. The cross-track error of a
sample is its distance from the nearest segment of the path.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim_robot.errors import SettingError


@dataclass(frozen=True)
class PathMetrics:
    """A path's figures (metres)."""

    waypoint_miss_m: tuple[float, ...]
    """Each waypoint's closest approach, in the path's order."""
    max_waypoint_miss_m: float
    cross_track_rms_m: float
    cross_track_max_m: float

    def as_dict(self) -> dict[str, Any]:
        return {
            "waypoint_miss_m": list(self.waypoint_miss_m),
            "max_waypoint_miss_m": self.max_waypoint_miss_m,
            "cross_track_rms_m": self.cross_track_rms_m,
            "cross_track_max_m": self.cross_track_max_m,
        }


def segment_distance(
    north: NDArray[np.float64],
    east: NDArray[np.float64],
    a: tuple[float, float],
    b: tuple[float, float],
) -> NDArray[np.float64]:
    """Distance (m) of each point (``north``, ``east``, shape (n,)) from segment a-b."""
    dn, de = b[0] - a[0], b[1] - a[1]
    length2 = dn * dn + de * de
    if length2 <= 0.0:
        return np.hypot(north - a[0], east - a[1])
    t = np.clip(((north - a[0]) * dn + (east - a[1]) * de) / length2, 0.0, 1.0)
    return np.hypot(north - a[0] - t * dn, east - a[1] - t * de)


def path_metrics(
    north: ArrayLike,
    east: ArrayLike,
    waypoints: Sequence[tuple[float, float]],
    start: tuple[float, float] = (0.0, 0.0),
) -> PathMetrics:
    """The figures of a trace (``north``, ``east``: m, shape (n,), n >= 1) against the
    path from ``start`` through ``waypoints`` (north, east m; at least one)."""
    n = np.asarray(north, dtype=np.float64)
    e = np.asarray(east, dtype=np.float64)
    if n.shape != e.shape or n.ndim != 1 or not n.size:
        raise SettingError(f"north and east must be one non-empty shape, not {n.shape}, {e.shape}")
    if not waypoints:
        raise SettingError("a path needs at least one waypoint")
    points = [start, *waypoints]
    misses: list[float] = []
    i0 = 0
    for k, (wn, we) in enumerate(waypoints):
        d = np.hypot(n[i0:] - wn, e[i0:] - we)
        # The first visit: the first stretch within half the leg of the waypoint.
        leg = float(np.hypot(wn - points[k][0], we - points[k][1]))
        inside = d < 0.5 * leg
        if inside.any():
            first = int(np.argmax(inside))
            out = np.flatnonzero(~inside[first:])
            stop = first + int(out[0]) if out.size else d.size
            j = first + int(np.argmin(d[first:stop]))
        else:
            j = int(np.argmin(d))
        misses.append(float(d[j]))
        i0 += j
    cross = np.min(
        [segment_distance(n, e, points[k], points[k + 1]) for k in range(len(points) - 1)],
        axis=0,
    )
    return PathMetrics(
        waypoint_miss_m=tuple(misses),
        max_waypoint_miss_m=max(misses),
        cross_track_rms_m=float(np.sqrt(np.mean(cross**2))),
        cross_track_max_m=float(cross.max()),
    )
