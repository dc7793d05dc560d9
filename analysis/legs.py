"""A mission's legs, from its log: how long each took, how far the robot strayed from its
line, how far it went past its point.

What the log holds (the robot's on-board log, a lockstep scenario's, or a recording):
the mission's items (MISSION_ITEM_INT, mission_type 0, written when a run starts; the
last row of each ``seq`` is the item run), MISSION_CURRENT and MISSION_ITEM_REACHED on
the robot's clock, and the pose in the plane (BALANCE_TRUTH's ``north``, ``east``, the
plant's truth, where the log has it; else BALANCE_STATE's dead-reckoned ones).

A leg ends when its item is reached (MISSION_ITEM_REACHED) and begins when the item
before was reached (the first leg: when the run entered MISSION, BALANCE_STATE.mode).
Its line runs from the point before (the first leg: where the robot stood at its start)
to its point, as the robot's own tracker holds it (:mod:`sim_robot.path_tracker`):

- cross-track error: each pose's distance from the line (perpendicular), RMS and max
  over the leg's rows;
- overshoot: how far past its point, along the line, the robot went during the leg (0
  if it never passed it);
- miss: the distance from the point when the item was reached.

Items are placed in the plane as the robot places them (:func:`protocol.robot.mission.plan_of`,
about the origin in the log's parameters); speed changes and returns to launch are the
waypoints they make.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from analysis.load import Log
from protocol.log.segments import match_rows
from protocol.messages import BalanceMode
from protocol.robot.mission import Waypoint, origin_of, plan_of
from protocol.services import MissionItem, MissionRefused
from protocol.services.mission_items import MAV_MISSION_TYPE_MISSION

#: What the legs read of a log (merged into the summary's own).
LEG_MESSAGES: Final = {
    "BALANCE_STATE": ("time_usec", "north", "east", "mode"),
    "BALANCE_TRUTH": ("time_usec", "north", "east"),
    "MISSION_ITEM_INT": None,
    "MISSION_ITEM_REACHED": None,
    "MISSION_CURRENT": None,
}


@dataclass(frozen=True)
class Leg:
    """One leg of a mission: to item ``seq`` (times in s of robot time, lengths in m)."""

    seq: int
    from_north_m: float
    from_east_m: float
    to_north_m: float
    to_east_m: float
    start_s: float
    end_s: float
    duration_s: float
    cross_track_rms_m: float
    cross_track_max_m: float
    overshoot_m: float
    miss_m: float

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class MissionLegs:
    """The legs a log's mission run went, in order; ``signals`` says where the poses came
    from ("truth" or "estimate"); ``note`` why there are none, when there are none."""

    legs: tuple[Leg, ...] = ()
    signals: str | None = None
    note: str | None = None

    def as_dict(self) -> dict[str, Any]:
        return {
            "signals": self.signals,
            "note": self.note,
            "legs": [leg.as_dict() for leg in self.legs],
        }


def line_figures(
    north: NDArray[np.float64],
    east: NDArray[np.float64],
    start: tuple[float, float],
    end: tuple[float, float],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Each pose's (``north``, ``east``, shape (n,), m) distance along the line ``start`` ->
    ``end`` beyond ``end`` (negative short of it) and perpendicular distance from it (m).
    A line of no length: the distance from ``end`` both."""
    dn, de = end[0] - start[0], end[1] - start[1]
    length = math.hypot(dn, de)
    pn, pe = north - start[0], east - start[1]
    if length < 1e-9:
        d = np.hypot(north - end[0], east - end[1])
        return -d, d
    un, ue = dn / length, de / length
    along = pn * un + pe * ue
    return along - length, np.abs(pn * ue - pe * un)


def _poses(log: Log) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64], str]:
    """Robot time (ns) and the pose (north, east m) of every BALANCE_STATE row, from the
    truth where the log has it for all of them."""
    state = log.tables["BALANCE_STATE"]
    t_us = np.asarray(state.columns["time_usec"], dtype=np.int64)
    truth = log.tables.get("BALANCE_TRUTH")
    if truth is not None and len(truth) and "north" in truth.columns:
        at = match_rows(t_us, np.asarray(truth.columns["time_usec"], dtype=np.int64))
        if np.all(at >= 0):
            north = np.asarray(truth.columns["north"], dtype=np.float64)[at]
            east = np.asarray(truth.columns["east"], dtype=np.float64)[at]
            return t_us * 1000, north, east, "truth"
    north = np.asarray(state.columns["north"], dtype=np.float64)
    east = np.asarray(state.columns["east"], dtype=np.float64)
    return t_us * 1000, north, east, "estimate"


def _items(log: Log) -> list[MissionItem]:
    """The mission's items as the log last holds each (seq 0 up to the first gap)."""
    table = log.tables.get("MISSION_ITEM_INT")
    if table is None or not len(table):
        return []
    c = table.columns
    by_seq: dict[int, MissionItem] = {}
    for k in range(len(table)):
        if int(c["mission_type"][k]) != MAV_MISSION_TYPE_MISSION:
            continue
        by_seq[int(c["seq"][k])] = MissionItem(
            int(c["command"][k]),
            int(c["frame"][k]),
            x=int(c["x"][k]),
            y=int(c["y"][k]),
            z=float(c["z"][k]),
            param1=float(c["param1"][k]),
            param2=float(c["param2"][k]),
            param3=float(c["param3"][k]),
            param4=float(c["param4"][k]),
            autocontinue=int(c["autocontinue"][k]),
        )
    out: list[MissionItem] = []
    while len(out) in by_seq:
        out.append(by_seq[len(out)])
    return out


def _plan(log: Log) -> list[Waypoint] | str:
    items = _items(log)
    if not items:
        return "no mission items in the log (MISSION_ITEM_INT): no legs"
    p = log.params
    origin = origin_of(
        p.get("MIS_ORIGIN_LAT", 0.0), p.get("MIS_ORIGIN_LON", 0.0), p.get("MIS_ORIGIN_ALT", 0.0)
    )
    try:
        return plan_of(items, origin)
    except MissionRefused as exc:
        return f"the logged mission cannot be placed: {exc}"


def mission_legs(log: Log) -> MissionLegs:
    """The legs of the mission run in ``log`` (see the module docstring)."""
    # Asked first: a reader that knows no item was reached reads no pose in the plane.
    reached = log.tables.get("MISSION_ITEM_REACHED")
    if reached is None or not len(reached):
        return MissionLegs(note="no item reached (MISSION_ITEM_REACHED): no legs")
    state = log.tables.get("BALANCE_STATE")
    if state is None or not len(state) or "north" not in state.columns:
        return MissionLegs(note="no BALANCE_STATE with the pose in the plane: no legs")
    reached_ns = reached.robot_ns
    if reached_ns is None:
        return MissionLegs(note="MISSION_ITEM_REACHED without robot time: no legs")
    plan = _plan(log)
    if isinstance(plan, str):
        return MissionLegs(note=plan)
    points = {w.seq: w for w in plan}
    t_ns, north, east, signals = _poses(log)
    mode = np.asarray(state.columns["mode"], dtype=np.int64)
    legs: list[Leg] = []
    prev_end_ns: int | None = None
    prev_point: tuple[float, float] | None = None
    for seq, end_ns in zip(
        np.asarray(reached.columns["seq"], dtype=np.int64).tolist(),
        np.asarray(reached_ns, dtype=np.int64).tolist(),
        strict=True,
    ):
        w = points.get(int(seq))
        if w is None:
            prev_end_ns, prev_point = None, None
            continue
        if prev_end_ns is None:
            # A run's first leg: from the start of the stretch of MISSION rows it ends in.
            k = int(np.searchsorted(t_ns, end_ns, side="right"))
            rows = np.flatnonzero(mode[:k] == int(BalanceMode.MISSION))
            if not rows.size:
                continue
            other = np.flatnonzero(mode[: int(rows[-1]) + 1] != int(BalanceMode.MISSION))
            first = int(other[-1]) + 1 if other.size else 0
            start_ns = int(t_ns[first])
            start = (float(north[first]), float(east[first]))
        else:
            start_ns = prev_end_ns
            assert prev_point is not None
            start = prev_point
        a = int(np.searchsorted(t_ns, start_ns, side="left"))
        b = int(np.searchsorted(t_ns, end_ns, side="right"))
        if b <= a:
            continue
        end = (w.north_m, w.east_m)
        past, cross = line_figures(north[a:b], east[a:b], start, end)
        last = b - 1
        legs.append(
            Leg(
                seq=int(seq),
                from_north_m=start[0],
                from_east_m=start[1],
                to_north_m=end[0],
                to_east_m=end[1],
                start_s=round(start_ns * 1e-9, 6),
                end_s=round(end_ns * 1e-9, 6),
                duration_s=round((end_ns - start_ns) * 1e-9, 6),
                cross_track_rms_m=float(np.sqrt(np.mean(cross * cross))),
                cross_track_max_m=float(cross.max()),
                overshoot_m=max(0.0, float(past.max())),
                miss_m=math.hypot(float(north[last]) - end[0], float(east[last]) - end[1]),
            )
        )
        prev_end_ns, prev_point = int(end_ns), end
    if not legs:
        return MissionLegs(signals=signals, note="no leg of the mission in the log's poses")
    return MissionLegs(tuple(legs), signals)


def describe_legs(legs: MissionLegs) -> list[str]:
    """The legs as lines for the terminal (indented as the summary's)."""
    if not legs.legs:
        return [f"  mission legs: {legs.note}"] if legs.note else []
    out = [f"  mission legs ({len(legs.legs)}, poses from the {legs.signals}):"]
    for leg in legs.legs:
        out.append(
            f"    item {leg.seq}: N {leg.from_north_m:.2f} E {leg.from_east_m:.2f} ->"
            f" N {leg.to_north_m:.2f} E {leg.to_east_m:.2f} m in {leg.duration_s:.2f} s"
            f" ({leg.start_s:.2f}-{leg.end_s:.2f} s), cross-track RMS"
            f" {100 * leg.cross_track_rms_m:.2f} cm, max {100 * leg.cross_track_max_m:.2f} cm,"
            f" overshoot {100 * leg.overshoot_m:.2f} cm, ended {100 * leg.miss_m:.2f} cm"
            " from it"
        )
    return out
