"""The fence kept while the robot moves: how far it may go along its heading.

The fence's zones (:class:`protocol.robot.mission.Fence`: circles, polygons; the robot
keeps inside all of them) are held in the state record (:func:`store_fence`). Each tick,
before the references are shaped, :func:`update_fence` measures on the estimate's pose
(the dead-reckoned north and east, the encoders' yaw):

- ``fn_ahead``, ``fn_behind``: the room (m) along the heading, forwards and backwards,
  before the robot comes within FENCE_MARGIN of the fence (while it turns, the least
  over the headings it turns through until it could stand). The margin makes the *edge*
  the robot stops at: a circle's radius less the margin, a polygon's sides widened by it
  (the robot keeps the margin from every side). A robot already within the margin of a
  zone's boundary, or outside the zone, has room only along directions that take it
  inwards (none outwards);
- ``fn_clear``: how far inside the edge it is (m; negative in the margin or beyond);
- ``fn_out``: 1 when it is outside the fence itself (pushed out, or a failure).

The robot drives only along its heading, so the room along it is what its position
reference may use (:func:`sim_robot.modes.shape_position`): the reference's speed
towards the edge is at most the speed that still stops it there braking at the fence's
deceleration (:func:`fence_brake_m_s2`), and the robot follows the reference. What the
robot needs to stop, from speed v, is then :func:`stopping_distance`: the reference's
braking v^2 / 2a, plus what the speed-aware loop's smoothing of the reference puts the
reference ahead of the robot (v POS_REF_TC). The robot goes past where its reference
stops by the loop's overshoot and the dead reckoning's error: FENCE_MARGIN covers them
(measured in ``bench/fence.py``, docs/fence.md).

Conventions as LOCAL_POSITION_NED's: north, east in metres from the start; yaw left
positive, 0 facing north (so the heading's unit vector is (cos yaw, -sin yaw)).
"""

from __future__ import annotations

import math
from typing import Any, Final

import numpy as np

from protocol.robot.mission import Fence
from sim_robot._jit import njit
from sim_robot.errors import SettingError
from sim_robot.layout import FENCE_CIRCLES, FENCE_EDGES
from sim_robot.params import RobotParams
from sim_robot.position_design import position_design

#: Room (m) where no zone limits the robot.
NO_LIMIT: Final = math.inf
#: How far back inside the edge (m) a robot held at it goes before the next hold there
#: raises an event and an action again (so that sticks held towards the fence, or a
#: robot settling at the edge, do not raise one at every tick).
REARM_M: Final = 0.1
#: Headings sampled over a turn under way beyond the present one (:func:`update_fence`).
TURN_SAMPLES: Final = 4


def fence_brake_m_s2(params: RobotParams) -> float:
    """The deceleration (m/s^2) the fence's speed limit plans with: DRV_ACCEL, the
    reference's own, no more than the speed-aware loop plans to brake at (POS_BRAKE)."""
    if params.pos_mode == 2:
        return min(params.drv_accel_m_s2, position_design(params).brake_m_s2)
    return params.drv_accel_m_s2


def stopping_distance(params: RobotParams, speed_m_s: float) -> float:
    """How far (m) the robot goes from ``speed_m_s`` until it stands, once its reference
    brakes: v^2 / 2a at the fence's deceleration, plus the reference's lead on the robot
    (v POS_REF_TC of the speed-aware loop). The overshoot beyond it is the margin's."""
    v = abs(speed_m_s)
    lead = position_design(params).reference_tc_s if params.pos_mode == 2 else 0.0
    return v * lead + v * v / (2.0 * fence_brake_m_s2(params))


def check_capacity(fence: Fence) -> None:
    """Raise SettingError for a fence of more zones than the state record holds."""
    edges = sum(len(poly.vertices) for poly in fence.polygons)
    if len(fence.circles) > FENCE_CIRCLES or edges > FENCE_EDGES:
        raise SettingError(
            f"fence of {len(fence.circles)} circles and {edges} polygon vertices: the robot"
            f" keeps at most {FENCE_CIRCLES} circles and {FENCE_EDGES} vertices"
        )


def store_fence(st: Any, fence: Fence) -> None:
    """Put ``fence`` into state record ``st`` (replacing the one held; an empty fence
    clears it). Raises SettingError for a fence beyond what the record holds."""
    check_capacity(fence)
    fc = np.zeros((FENCE_CIRCLES, 3))
    for i, c in enumerate(fence.circles):
        fc[i] = (c.north_m, c.east_m, c.radius_m)
    fe = np.zeros((FENCE_EDGES, 4))
    poly = np.zeros(FENCE_EDGES, dtype=np.int64)
    k = 0
    for j, polygon in enumerate(fence.polygons):
        pts = polygon.vertices
        for i, (n1, e1) in enumerate(pts):
            n2, e2 = pts[(i + 1) % len(pts)]
            fe[k] = (n1, e1, n2, e2)
            poly[k] = j
            k += 1
    st["fc"] = fc
    st["fc_n"] = len(fence.circles)
    st["fe"] = fe
    st["fe_poly"] = poly
    st["fe_n"] = k
    st["fp_n"] = len(fence.polygons)
    st["fn_held"] = 0.0
    st["fn_breach"] = 0.0


# ---------------------------------------------------------------- compiled geometry
@njit
def _circle_room(pn: float, pe: float, un: float, ue: float, r: float) -> float:
    """Room along (un, ue) from (pn, pe), relative to a circle's centre, before its edge
    of radius ``r``; from outside it, the room inwards only (to the far side)."""
    b = pn * un + pe * ue
    c = pn * pn + pe * pe - r * r
    disc = b * b - c
    if c < 0.0:
        return -b + math.sqrt(disc)
    if b >= 0.0:
        return 0.0  # on or beyond the edge, and not heading in
    return -b + math.sqrt(disc) if disc > 0.0 else -b


@njit
def _segment_distance(
    pn: float, pe: float, an: float, ae: float, bn: float, be: float
) -> tuple[float, float, float]:
    """Distance (m) of (pn, pe) from segment a-b, and the segment's nearest point."""
    dn, de = bn - an, be - ae
    length2 = dn * dn + de * de
    t = 0.0
    if length2 > 0.0:
        t = min(max(((pn - an) * dn + (pe - ae) * de) / length2, 0.0), 1.0)
    qn, qe = an + t * dn, ae + t * de
    return math.hypot(pn - qn, pe - qe), qn, qe


@njit
def _disc_entry(
    pn: float, pe: float, un: float, ue: float, cn: float, ce: float, r: float
) -> float:
    """Along (un, ue) from (pn, pe), outside the disc about (cn, ce) of radius ``r``:
    where the ray enters it (inf if it does not)."""
    qn, qe = pn - cn, pe - ce
    b = qn * un + qe * ue
    c = qn * qn + qe * qe - r * r
    disc = b * b - c
    if b >= 0.0 or disc < 0.0:
        return math.inf
    return max(-b - math.sqrt(disc), 0.0)


@njit
def _side_room(
    pn: float,
    pe: float,
    un: float,
    ue: float,
    an: float,
    ae: float,
    bn: float,
    be: float,
    m: float,
) -> float:
    """Room along (un, ue) before coming within ``m`` of the side a-b (the capsule about
    it); from within ``m`` of it, none towards it and no limit away from it."""
    d, qn, qe = _segment_distance(pn, pe, an, ae, bn, be)
    if d <= m:
        if d < 1e-12:
            return 0.0
        return 0.0 if (pn - qn) * un + (pe - qe) * ue < 0.0 else math.inf
    room = math.inf
    dn, de = bn - an, be - ae
    length = math.hypot(dn, de)
    if length > 0.0:
        wn, we = dn / length, de / length
        # The side's normal: the distance from its line changes linearly along the ray.
        s0 = (pn - an) * we - (pe - ae) * wn
        sv = un * we - ue * wn
        if abs(s0) > m and s0 * sv < 0.0:
            t = (math.copysign(m, s0) - s0) / sv
            along = (pn - an) * wn + (pe - ae) * we + t * (un * wn + ue * we)
            if 0.0 <= along <= length:
                room = t
    room = min(room, _disc_entry(pn, pe, un, ue, an, ae, m))
    return min(room, _disc_entry(pn, pe, un, ue, bn, be, m))


@njit
def _inside_polygon(s: Any, k: int, pn: float, pe: float) -> bool:
    """Whether (pn, pe) is inside polygon ``k`` of the record (ray casting)."""
    inside = False
    for i in range(s.fe_n):
        if s.fe_poly[i] != k:
            continue
        n1, e1, n2, e2 = s.fe[i, 0], s.fe[i, 1], s.fe[i, 2], s.fe[i, 3]
        if (e1 > pe) != (e2 > pe):
            n_cross = n1 + (pe - e1) * (n2 - n1) / (e2 - e1)
            if pn < n_cross:
                inside = not inside
    return inside


@njit
def _polygon_distance(s: Any, k: int, pn: float, pe: float) -> float:
    """Distance (m) of (pn, pe) from the nearest side of polygon ``k``."""
    best = math.inf
    for i in range(s.fe_n):
        if s.fe_poly[i] == k:
            d, _, _ = _segment_distance(pn, pe, s.fe[i, 0], s.fe[i, 1], s.fe[i, 2], s.fe[i, 3])
            best = min(best, d)
    return best


@njit
def fence_room(s: Any, margin: float, pn: float, pe: float, un: float, ue: float) -> float:
    """Room (m) along the unit vector (un, ue) from (pn, pe) before the fence's edge, the
    fence less ``margin`` (the module docstring); inf without a fence."""
    room = math.inf
    for i in range(s.fc_n):
        r = max(s.fc[i, 2] - margin, 0.0)
        room = min(room, _circle_room(pn - s.fc[i, 0], pe - s.fc[i, 1], un, ue, r))
    for k in range(s.fp_n):
        if _inside_polygon(s, k, pn, pe):
            for i in range(s.fe_n):
                if s.fe_poly[i] == k:
                    side = _side_room(
                        pn, pe, un, ue, s.fe[i, 0], s.fe[i, 1], s.fe[i, 2], s.fe[i, 3], margin
                    )
                    room = min(room, side)
        else:
            # Outside the polygon: only a move that brings its nearest side closer.
            here = _polygon_distance(s, k, pn, pe)
            step = 1e-3
            ahead = _polygon_distance(s, k, pn + step * un, pe + step * ue)
            if ahead >= here:
                room = 0.0
    return room


@njit
def fence_clearance(s: Any, margin: float, pn: float, pe: float) -> tuple[float, bool]:
    """How far (m) (pn, pe) is inside the fence's edge (negative within the margin or
    beyond; inf without a fence), and whether it is outside the fence itself."""
    clear = math.inf
    out = False
    for i in range(s.fc_n):
        d = math.hypot(pn - s.fc[i, 0], pe - s.fc[i, 1])
        clear = min(clear, s.fc[i, 2] - margin - d)
        out = out or d > s.fc[i, 2]
    for k in range(s.fp_n):
        d = _polygon_distance(s, k, pn, pe)
        if _inside_polygon(s, k, pn, pe):
            clear = min(clear, d - margin)
        else:
            clear = min(clear, -d - margin)
            out = out or d > 0.0
    return clear, out


@njit
def fenced(s: Any) -> bool:
    """Whether the robot holds a fence."""
    held: bool = s.fc_n + s.fp_n > 0
    return held


@njit
def update_fence(s: Any, p: Any) -> None:
    """This tick's room ahead and behind, clearance and outside flag, on the estimate."""
    if not fenced(s):
        s.fn_ahead = math.inf
        s.fn_behind = math.inf
        s.fn_clear = math.inf
        s.fn_out = 0.0
        return
    m = p.fence_margin
    # A turn while it moves bends the track: the room is the least along the headings
    # the robot passes through until it could stand, which for a convex fence bounds
    # every arc within them (the arc lies inside the cone of those rays).
    lead = p.pos_ref_tc if p.pos_mode > 1.5 else 0.0
    turned = s.yaw_v * (abs(s.v_h) / p.fence_brake + lead)
    turned = min(max(turned, -0.5 * math.pi), 0.5 * math.pi)
    ahead = math.inf
    behind = math.inf
    for k in range(TURN_SAMPLES + 1):
        yaw = s.yaw_h + turned * k / TURN_SAMPLES
        un, ue = math.cos(yaw), -math.sin(yaw)
        ahead = min(ahead, fence_room(s, m, s.pn_h, s.pe_h, un, ue))
        behind = min(behind, fence_room(s, m, s.pn_h, s.pe_h, -un, -ue))
        if turned == 0.0:
            break
    s.fn_ahead = ahead
    s.fn_behind = behind
    clear, out = fence_clearance(s, m, s.pn_h, s.pe_h)
    s.fn_clear = clear
    s.fn_out = 1.0 if out else 0.0


@njit
def stop_speed(d: float, a: float, dt: float) -> float:
    """The speed (m/s) from which a reference braking at ``a`` in steps of ``dt`` stops
    within ``d`` m (the discrete form of sqrt(2 a d), as the shaper's own)."""
    dv = a * dt
    return 0.5 * (math.sqrt(dv * dv + 8.0 * a * max(d, 0.0)) - dv)


@njit
def stop_distance(v: float, p: Any) -> float:
    """:func:`stopping_distance` in the compiled core (``p`` a parameter record)."""
    v = abs(v)
    lead = p.pos_ref_tc if p.pos_mode > 1.5 else 0.0
    d: float = v * lead + v * v / (2.0 * p.fence_brake)
    return d
