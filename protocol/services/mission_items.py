"""Mission items as MISSION_ITEM_INT carries them, apart from their place in a list.

An item is what a ground station plans and a vehicle stores: command, frame, the four
float parameters, x and y as MISSION_ITEM_INT's int32 (degrees x 1e7 in a global frame,
metres x 1e4 in a local one, the raw param5/param6 of a command that is not a position),
z, autocontinue. Its ``seq`` is its index in the list (PX4's numbering: the first item is
0, no home item), its ``current`` flag the list's: neither belongs to the item.

Items compare by their bits: the float fields are float32 as they travel (set when an item
is made), and NaN (an unused parameter, as PX4 and QGroundControl send it) equals NaN, so
a list uploaded and read back compares equal to what was sent.
"""

from __future__ import annotations

import math
import struct
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

from protocol.messages import Message, dialect
from protocol.services.fields import float32

_gen = dialect

MAV_MISSION_TYPE_MISSION: Final = _gen.MAV_MISSION_TYPE_MISSION
MAV_MISSION_TYPE_FENCE: Final = _gen.MAV_MISSION_TYPE_FENCE
MAV_MISSION_TYPE_RALLY: Final = _gen.MAV_MISSION_TYPE_RALLY
MAV_MISSION_TYPE_ALL: Final = _gen.MAV_MISSION_TYPE_ALL
MAV_MISSION_ACCEPTED: Final = _gen.MAV_MISSION_ACCEPTED

MAV_FRAME_GLOBAL: Final = _gen.MAV_FRAME_GLOBAL
MAV_FRAME_LOCAL_NED: Final = _gen.MAV_FRAME_LOCAL_NED
MAV_FRAME_MISSION: Final = _gen.MAV_FRAME_MISSION
MAV_FRAME_GLOBAL_RELATIVE_ALT: Final = _gen.MAV_FRAME_GLOBAL_RELATIVE_ALT
MAV_FRAME_GLOBAL_INT: Final = _gen.MAV_FRAME_GLOBAL_INT
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: Final = _gen.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
#: The frames whose x and y are latitude and longitude.
GLOBAL_FRAMES: Final = frozenset(
    {
        MAV_FRAME_GLOBAL,
        MAV_FRAME_GLOBAL_RELATIVE_ALT,
        MAV_FRAME_GLOBAL_INT,
        MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    }
)
#: The frames whose x and y are metres north and east of the local origin.
LOCAL_FRAMES: Final = frozenset({MAV_FRAME_LOCAL_NED})
#: MISSION_ITEM_INT's scale of x and y in a local frame (m x 1e4) and a global one (deg x 1e7).
LOCAL_SCALE: Final = 1e4
GLOBAL_SCALE: Final = 1e7

_KEY: Final = struct.Struct("<HBB4fiifB")


def mission_type_name(mission_type: int) -> str:
    """ "mission", "fence", "rally" or "mission type N", for texts."""
    return {
        MAV_MISSION_TYPE_MISSION: "mission",
        MAV_MISSION_TYPE_FENCE: "fence",
        MAV_MISSION_TYPE_RALLY: "rally",
    }.get(int(mission_type), f"mission type {mission_type}")


def result_name(result: int) -> str:
    """The MAV_MISSION_RESULT name ("MAV_MISSION_UNSUPPORTED"), for texts."""
    entry = _gen.enums["MAV_MISSION_RESULT"].get(int(result))
    return entry.name if entry is not None else f"result {result}"


def command_name(command: int) -> str:
    """The MAV_CMD name ("MAV_CMD_NAV_WAYPOINT"), for texts."""
    entry = _gen.enums["MAV_CMD"].get(int(command))
    return entry.name if entry is not None else f"command {command}"


def frame_name(frame: int) -> str:
    entry = _gen.enums["MAV_FRAME"].get(int(frame))
    return entry.name if entry is not None else f"frame {frame}"


@dataclass(frozen=True, eq=False)
class MissionItem:
    """One mission (or fence) item; see the module docstring for its fields' units."""

    command: int
    frame: int
    x: int = 0
    y: int = 0
    z: float = 0.0
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    autocontinue: int = 1

    def __post_init__(self) -> None:
        for name in ("z", "param1", "param2", "param3", "param4"):
            object.__setattr__(self, name, float32(float(getattr(self, name))))
        for name in ("x", "y"):
            value = int(getattr(self, name))
            if not -(2**31) <= value < 2**31:
                raise ValueError(f"{name} {value} does not fit MISSION_ITEM_INT's int32")
            object.__setattr__(self, name, value)

    def key(self) -> bytes:
        """The item's bits, as it travels: what equality and hashing compare."""
        return _KEY.pack(
            self.command,
            self.frame,
            self.autocontinue,
            self.param1,
            self.param2,
            self.param3,
            self.param4,
            self.x,
            self.y,
            self.z,
            0,
        )

    def __eq__(self, other: object) -> bool:
        return isinstance(other, MissionItem) and self.key() == other.key()

    def __hash__(self) -> int:
        return hash(self.key())

    @property
    def params(self) -> tuple[float, float, float, float]:
        return (self.param1, self.param2, self.param3, self.param4)

    def position_m(self) -> tuple[float, float] | None:
        """(north, east) m of an item in a local frame; None in any other frame."""
        if self.frame not in LOCAL_FRAMES:
            return None
        return self.x / LOCAL_SCALE, self.y / LOCAL_SCALE

    def position_deg(self) -> tuple[float, float] | None:
        """(latitude, longitude) deg of an item in a global frame; None in any other."""
        if self.frame not in GLOBAL_FRAMES:
            return None
        return self.x / GLOBAL_SCALE, self.y / GLOBAL_SCALE

    def describe(self) -> str:
        """The command's name without its prefix, and where: for texts."""
        name = command_name(self.command).removeprefix("MAV_CMD_")
        local, world = self.position_m(), self.position_deg()
        if local is not None:
            return f"{name} N {local[0]:g} E {local[1]:g} m"
        if world is not None:
            return f"{name} lat {world[0]:.7f} lon {world[1]:.7f}"
        return name


def _float_xy(value: float, frame: int) -> int:
    """MISSION_ITEM's float x or y as MISSION_ITEM_INT's int32 (scaled in a position frame)."""
    if not math.isfinite(value):
        return 0
    if frame in GLOBAL_FRAMES:
        return round(value * GLOBAL_SCALE)
    if frame in LOCAL_FRAMES:
        return round(value * LOCAL_SCALE)
    return round(value)


def _int_xy(value: int, frame: int) -> float:
    if frame in GLOBAL_FRAMES:
        return value / GLOBAL_SCALE
    if frame in LOCAL_FRAMES:
        return value / LOCAL_SCALE
    return float(value)


def plan_id(items: Sequence[MissionItem]) -> int:
    """The opaque id of a stored list, as MAVLink's plan identities carry it
    (MISSION_CURRENT.mission_id and fence_id, the opaque_id of MISSION_ACK and
    MISSION_COUNT): the CRC32 of its items' bits in order, as PX4 keeps a CRC32 of its
    stored items. It changes with any change of the list and is the same for the same
    list; 0 for an empty one (MAVLink's "no plan loaded"), 1 for a list whose CRC is 0."""
    if not items:
        return 0
    crc = 0
    for item in items:
        crc = zlib.crc32(item.key(), crc)
    return crc or 1


def item_int_message(
    item: MissionItem,
    seq: int,
    mission_type: int,
    target_system: int,
    target_component: int,
    current: bool = False,
) -> Message:
    """MISSION_ITEM_INT for ``item`` at ``seq`` of a list of ``mission_type``."""
    return _gen.MAVLink_mission_item_int_message(
        target_system,
        target_component,
        seq,
        item.frame,
        item.command,
        int(current),
        item.autocontinue,
        item.param1,
        item.param2,
        item.param3,
        item.param4,
        item.x,
        item.y,
        item.z,
        mission_type,
    )


def item_float_message(
    item: MissionItem,
    seq: int,
    mission_type: int,
    target_system: int,
    target_component: int,
    current: bool = False,
) -> Message:
    """MISSION_ITEM (the float form, deprecated but still asked for by MISSION_REQUEST)."""
    return _gen.MAVLink_mission_item_message(
        target_system,
        target_component,
        seq,
        item.frame,
        item.command,
        int(current),
        item.autocontinue,
        item.param1,
        item.param2,
        item.param3,
        item.param4,
        _int_xy(item.x, item.frame),
        _int_xy(item.y, item.frame),
        item.z,
        mission_type,
    )


def item_of(msg: Message) -> MissionItem:
    """The item a MISSION_ITEM_INT or MISSION_ITEM carries (the float form's x and y
    scaled as MISSION_ITEM_INT has them)."""
    frame = int(msg.frame)
    if isinstance(msg, _gen.MAVLink_mission_item_int_message):
        x, y = int(msg.x), int(msg.y)
    else:
        x, y = _float_xy(float(msg.x), frame), _float_xy(float(msg.y), frame)
    return MissionItem(
        command=int(msg.command),
        frame=frame,
        x=x,
        y=y,
        z=float(msg.z),
        param1=float(msg.param1),
        param2=float(msg.param2),
        param3=float(msg.param3),
        param4=float(msg.param4),
        autocontinue=int(msg.autocontinue),
    )
