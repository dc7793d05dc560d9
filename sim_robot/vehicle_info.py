"""What the robot tells a standard ground station about itself.

MAVSDK and QGroundControl ask every vehicle at connect for AUTOPILOT_VERSION (by
MAV_CMD_REQUEST_MESSAGE 148 or MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES), HOME_POSITION
(242, re-asked until answered), EXTENDED_SYS_STATE (by SET_MESSAGE_INTERVAL 245) and
PING replies. These are the answers, as plain functions of the robot's state; the
real-time shell sends them.

Conventions: the robot has no GPS. Home is the local origin of LOCAL_POSITION_NED:
where the robot started, facing north (its initial heading); its latitude, longitude
and altitude are the start point's parameters (MIS_ORIGIN_LAT/LON/ALT, 0 unless set),
about which missions planned in a global frame are placed, and GPS_GLOBAL_ORIGIN says
the same. It is a ground vehicle: always ON_GROUND, no VTOL state.
"""

from __future__ import annotations

import importlib.metadata
import re
from typing import Final

from protocol import messages as m
from protocol.robot.mission import Origin

#: What the robot really implements: MAVLink 2 framing, the float parameter protocol
#: (every value travels as REAL32), the mission protocol with MISSION_ITEM_INT, and
#: fences carried by it. No COMMAND_INT, rally points, FTP or offboard setpoints: a
#: client must not try them.
CAPABILITIES: Final = (
    m.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | m.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | m.dialect.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | m.dialect.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
)
PACKAGE: Final = "balancebot"
_VERSION: Final = re.compile(r"(\d+)\.(\d+)\.(\d+)(.*)")
#: The identity quaternion (w, x, y, z): facing north, level.
_NORTH: Final = (1.0, 0.0, 0.0, 0.0)


def software_version() -> str:
    """The installed project's version ("0.1.0"), or "0.0.0" when run from a bare tree."""
    try:
        return importlib.metadata.version(PACKAGE)
    except importlib.metadata.PackageNotFoundError:
        return "0.0.0"


def encode_version(version: str) -> int:
    """A version string as AUTOPILOT_VERSION.flight_sw_version.

    Bytes, most significant first: major, minor, patch, FIRMWARE_VERSION_TYPE (OFFICIAL
    for a plain "X.Y.Z", DEV when anything follows it). Unparsable text gives 0.
    """
    match = _VERSION.fullmatch(version.strip())
    if match is None:
        return 0
    major, minor, patch = (min(int(g), 255) for g in match.groups()[:3])
    kind = m.FIRMWARE_VERSION_TYPE_DEV if match.group(4) else m.FIRMWARE_VERSION_TYPE_OFFICIAL
    return major << 24 | minor << 16 | patch << 8 | int(kind)


def autopilot_version(version: str | None = None) -> m.Message:
    """AUTOPILOT_VERSION: capabilities and the software version; no hardware ids."""
    zeros8 = [0] * 8
    return m.AutopilotVersion(
        CAPABILITIES,
        encode_version(software_version() if version is None else version),
        0,
        0,
        0,
        zeros8,
        zeros8,
        zeros8,
        0,
        0,
        0,
        [0] * 18,
    )


def home_position(time_usec: int, origin: Origin | None = None) -> m.Message:
    """HOME_POSITION: the start point, the origin of LOCAL_POSITION_NED (m), facing north,
    at ``origin``'s latitude, longitude (1e-7 deg) and altitude (mm)."""
    o = origin or Origin()
    return m.HomePosition(
        o.lat_e7,
        o.lon_e7,
        round(o.alt_m * 1000),
        0.0,
        0.0,
        0.0,
        list(_NORTH),
        0.0,
        0.0,
        0.0,
        time_usec,
    )


def gps_global_origin(time_usec: int, origin: Origin | None = None) -> m.Message:
    """GPS_GLOBAL_ORIGIN: where LOCAL_POSITION_NED's origin is on the earth."""
    o = origin or Origin()
    return m.GpsGlobalOrigin(o.lat_e7, o.lon_e7, round(o.alt_m * 1000), time_usec)


def extended_sys_state() -> m.Message:
    """EXTENDED_SYS_STATE of a ground vehicle: on the ground, no VTOL state."""
    return m.ExtendedSysState(m.MAV_VTOL_STATE_UNDEFINED, m.MAV_LANDED_STATE_ON_GROUND)


def ping_reply(msg: m.Message) -> m.Message | None:
    """The answer to a PING request (target 0/0), addressed to its sender; None for a
    PING that is itself an answer (the robot sends no requests of its own)."""
    if msg.target_system != 0 or msg.target_component != 0:
        return None
    return m.Ping(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent())
