"""The straight-line tracker: how far a pose is from the line between two points, and the
yaw rate that brings it back onto that line.

Conventions as LOCAL_POSITION_NED's: north, east in metres from the start; yaw left
positive, 0 facing north (so a heading towards east is -pi/2). The cross-track error is
positive to the left of the line, looking along it.

The law is line-of-sight guidance (Fossen's lookahead): aim at the point on the line
:data:`LOOKAHEAD_M` ahead of the pose's projection, i.e. the line's heading less
atan(cross / lookahead), and move the yaw reference towards that heading with a first
order lag of :data:`STEER_TC_S`, never faster than TRN_RATE. Close to the end of a leg
(:data:`STEER_END_M`) the heading is held: at a crawl a heading change no longer moves
the robot sideways, only round.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

#: How far ahead on the line the tracker aims (m).
LOOKAHEAD_M: Final = 0.4
#: Time constant of the yaw reference towards the aimed heading (s).
STEER_TC_S: Final = 0.25
#: Within this of the leg's end (along the line, m) the heading is held.
STEER_END_M: Final = 0.08


@dataclass(frozen=True)
class LineErrors:
    """Where a pose is against the line from a leg's start to its end."""

    remaining_m: float
    """Along the line, from the pose's projection to the end (negative: past it)."""
    cross_m: float
    """Off the line, positive to the left (looking from the start to the end)."""
    line_yaw_rad: float
    """The line's heading (left positive, 0 north)."""


def line_errors(
    start_ne: tuple[float, float], end_ne: tuple[float, float], north_m: float, east_m: float
) -> LineErrors:
    """The pose (``north_m``, ``east_m``) against the line ``start_ne`` -> ``end_ne``."""
    dn, de = end_ne[0] - start_ne[0], end_ne[1] - start_ne[1]
    length = math.hypot(dn, de)
    if length < 1e-9:
        return LineErrors(math.hypot(end_ne[0] - north_m, end_ne[1] - east_m), 0.0, 0.0)
    un, ue = dn / length, de / length
    pn, pe = north_m - start_ne[0], east_m - start_ne[1]
    along = pn * un + pe * ue
    # Seen from above, east is to the right of north: the left normal is (ue, -un).
    cross = pn * ue - pe * un
    return LineErrors(length - along, cross, math.atan2(-de, dn))


def steer_rate(errors: LineErrors, yaw_ref_rad: float, turn_rate_rad_s: float) -> float:
    """The yaw reference's rate (rad/s, left positive) that brings the robot back onto
    the line, from the reference where it is (``yaw_ref_rad``, whole turns counted)."""
    if errors.remaining_m < STEER_END_M:
        return 0.0
    # To the left of the line: aim right of it (a smaller yaw).
    aim = errors.line_yaw_rad - math.atan(errors.cross_m / LOOKAHEAD_M)
    gap = math.remainder(aim - yaw_ref_rad, math.tau)
    return min(max(gap / STEER_TC_S, -turn_rate_rad_s), turn_rate_rad_s)
