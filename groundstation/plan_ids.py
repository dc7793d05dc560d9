"""Which mission and fence a robot holds, as MAVLink's plan identities tell it: what the
dashboard and the recording compare to know when to download the lists again.

MISSION_CURRENT carries the mission's item count and the opaque ids of the mission and
the fence (mission_id, fence_id); a download's MISSION_COUNT the id of the list it reads.
A list downloaded is the robot's while MISSION_CURRENT says the same count and ids: a
changed fence, or another mission of the same count, changes an id. A robot without plan
ids sends 0 for each, in MISSION_CURRENT and MISSION_COUNT alike, so the ids compare
equal and the count alone tells a change, as before.
"""

from __future__ import annotations

from dataclasses import dataclass

from protocol import messages as m


@dataclass(frozen=True)
class PlanIds:
    """The mission's item count (speed changes included) and the robot's opaque ids of
    its mission and fence (0: none, or a robot without plan ids)."""

    items: int
    mission_id: int = 0
    fence_id: int = 0

    @classmethod
    def of_current(cls, msg: m.Message) -> PlanIds:
        """What a MISSION_CURRENT says the robot holds."""
        return cls(int(msg.total), int(msg.mission_id), int(msg.fence_id))

    def describe(self) -> str:
        """The ids as ``mission status`` prints them, in hexadecimal (0x00000000: no list,
        or a robot without plan ids)."""
        return f"mission id {self.mission_id:#010x}, fence id {self.fence_id:#010x}"
