"""A list's plan id (MISSION_COUNT.opaque_id, MISSION_CURRENT's and MISSION_ACK's) computed
a second time, for the tests that check the robot's: CRC32 (binascii) of each item's
MISSION_ITEM_INT fields, packed as the id's definition lays them out."""

from __future__ import annotations

import binascii
import struct
from collections.abc import Iterable
from typing import Any


def crc_of(items: Iterable[Any]) -> int:
    """The plan id of ``items``: MissionItem values, or MISSION_ITEM_INT messages as they
    travelled (both have the fields by the same names)."""
    crc = 0
    for i in items:
        raw = struct.pack(
            "<HBB4fiifB",
            i.command,
            i.frame,
            i.autocontinue,
            i.param1,
            i.param2,
            i.param3,
            i.param4,
            i.x,
            i.y,
            i.z,
            0,
        )
        crc = binascii.crc32(raw, crc)
    return crc or 1
