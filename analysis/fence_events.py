"""The fence's events in a log: where the robot's fence stopped it, or found it outside.

The robot reports each as a STATUSTEXT beginning :data:`protocol.robot.mission.FENCE_TEXT`
(``fence: edge at N 2.67 E 0.00 m, hold``: held at the fence's edge, or ``outside at``:
found outside the fence; then FENCE_ACTION's ``hold`` or ``return``), which the on-board
log and a recording both carry. `log summary` lists them (:class:`FenceEvents`).
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, Final

from protocol.log.reader import Text
from protocol.robot.mission import FENCE_TEXT

_EVENT: Final = re.compile(
    re.escape(FENCE_TEXT)
    + r"(?P<where>edge|outside) at N (?P<n>-?[\d.]+) E (?P<e>-?[\d.]+) m, (?P<then>hold|return)"
)


@dataclass(frozen=True)
class FenceEvent:
    """One: when (s, log time), ``edge`` or ``outside``, the action (``hold`` or
    ``return``), where the robot was (m north and east of its start)."""

    t_s: float
    where: str
    action: str
    north_m: float
    east_m: float


@dataclass(frozen=True)
class FenceEvents:
    """Every fence event of a log, in time order."""

    events: tuple[FenceEvent, ...] = ()

    @property
    def at_edge(self) -> int:
        return sum(e.where == "edge" for e in self.events)

    @property
    def outside(self) -> int:
        return sum(e.where == "outside" for e in self.events)

    def as_dict(self) -> dict[str, Any]:
        return {
            "count": len(self.events),
            "at_edge": self.at_edge,
            "outside": self.outside,
            "events": [
                {
                    "t_s": e.t_s,
                    "where": e.where,
                    "action": e.action,
                    "north_m": e.north_m,
                    "east_m": e.east_m,
                }
                for e in self.events
            ],
        }

    def describe(self) -> list[str]:
        """Lines for the terminal: a count, then each event (none without events)."""
        if not self.events:
            return []
        lines = [
            f"  fence: {len(self.events)} events ({self.at_edge} held at the edge,"
            f" {self.outside} outside it)"
        ]
        for e in self.events:
            what = "held at the edge" if e.where == "edge" else "outside the fence"
            then = "holding" if e.action == "hold" else "returning to the start"
            lines.append(
                f"    {e.t_s:.2f} s: {what} at N {e.north_m:.2f} E {e.east_m:.2f} m, {then}"
            )
        return lines


def fence_events(texts: Iterable[Text]) -> FenceEvents:
    """The fence events among a log's STATUSTEXTs (those of another form are left out)."""
    out: list[FenceEvent] = []
    for t in texts:
        found = _EVENT.match(t.text)
        if found is None:
            continue
        out.append(
            FenceEvent(
                round(t.log_time_ns * 1e-9, 3),
                found["where"],
                found["then"],
                float(found["n"]),
                float(found["e"]),
            )
        )
    return FenceEvents(tuple(sorted(out, key=lambda e: e.t_s)))
