"""The robot's modes: which drive the motors, and how BALANCE_MODE travels in HEARTBEAT.

The modes and the state flags themselves are the dialect's (BALANCE_MODE and
BALANCE_STATE_FLAGS: :class:`protocol.messages.BalanceMode`,
:class:`protocol.messages.StateFlags`).
The motors are driven in :data:`MOTOR_MODES` (the balance loop holds the body up); in
IDLE, STARTUP and FALLEN they are off. The robot's mode machine, the analysis of its
logs and the ground station's watch of a motion all read this one set
(:data:`MOTOR_MODE_VALUES` is its form for compiled code and numpy).

The robot is ``MAV_AUTOPILOT_GENERIC``: no ground station knows its modes. MAVSDK (and
pymavlink for a PX4 autopilot) read a generic autopilot's ``custom_mode`` as PX4 does:
main mode in bits 16-23, sub mode in bits 24-31, the low 16 bits unused. So the robot
sends both at once:

- bits 0-7: the BALANCE_MODE itself (what this project's ground station reads);
- bits 16-31: the PX4 mode that says the same to a stranger (MAVSDK shows it as
  ``FlightMode``), from :data:`PX4_MODES`. A motion commanded from outside (DRIVE,
  GOTO, SYSID) is OFFBOARD; AUTO.MISSION is the mission (MISSION) and AUTO.RTL the
  return to the start (RTL), the robot's modes made of those motions. While one runs,
  HEARTBEAT and BALANCE_STATE.mode both carry it (the motion under way, a turn or a
  drive, is the robot's own business), so the two never disagree.

``base_mode`` carries MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, SAFETY_ARMED while the robot
is armed (every mode but IDLE and FALLEN), and the generic flags a client can read
without knowing the autopilot: STABILIZE in the motor modes (the balance loop holds the
body up), GUIDED while it follows a commanded motion, MANUAL_INPUT while the sticks
drive it.

MAV_CMD_DO_SET_MODE takes the PX4 form back (param2 main mode, param3 sub mode), as
MAVSDK sends it: see :func:`mode_request`.
"""

from __future__ import annotations

import math
from typing import Final

from protocol.messages import (
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_MODE_FLAG_GUIDED_ENABLED,
    MAV_MODE_FLAG_MANUAL_INPUT_ENABLED,
    MAV_MODE_FLAG_SAFETY_ARMED,
    MAV_MODE_FLAG_STABILIZE_ENABLED,
    MAV_STATE_ACTIVE,
    MAV_STATE_CRITICAL,
    MAV_STATE_STANDBY,
    BalanceMode,
)

# PX4's px4_custom_mode.h: main modes and the AUTO sub modes used here.
PX4_MANUAL: Final = 1
PX4_POSCTL: Final = 3
PX4_AUTO: Final = 4
PX4_OFFBOARD: Final = 6
PX4_STABILIZED: Final = 7
PX4_AUTO_READY: Final = 1
PX4_AUTO_TAKEOFF: Final = 2
PX4_AUTO_LOITER: Final = 3
PX4_AUTO_MISSION: Final = 4
PX4_AUTO_RTL: Final = 5
PX4_AUTO_LAND: Final = 6

#: BALANCE_MODE -> (PX4 main mode, sub mode); MAVSDK's name in the comment.
PX4_MODES: Final[dict[BalanceMode, tuple[int, int]]] = {
    BalanceMode.IDLE: (PX4_AUTO, PX4_AUTO_READY),  # READY: motors off, ready to stand up
    BalanceMode.STARTUP: (PX4_AUTO, PX4_AUTO_TAKEOFF),  # TAKEOFF: getting up
    BalanceMode.BALANCE: (PX4_AUTO, PX4_AUTO_LOITER),  # HOLD: holding its position
    BalanceMode.DRIVE: (PX4_OFFBOARD, 0),  # OFFBOARD: a motion commanded from outside
    BalanceMode.GOTO: (PX4_OFFBOARD, 0),  # OFFBOARD
    BalanceMode.PITCH: (PX4_STABILIZED, 0),  # STABILIZED: attitude only, no position hold
    BalanceMode.MANUAL: (PX4_POSCTL, 0),  # POSCTL: sticks give speed, centred holds
    BalanceMode.FALLEN: (PX4_AUTO, PX4_AUTO_LAND),  # LAND: on the floor, motors cut
    BalanceMode.SYSID: (PX4_OFFBOARD, 0),  # OFFBOARD: an excitation commanded from outside
    BalanceMode.MISSION: (PX4_AUTO, PX4_AUTO_MISSION),  # MISSION: following the mission
    BalanceMode.RTL: (PX4_AUTO, PX4_AUTO_RTL),  # RETURN_TO_LAUNCH: back to the start
}

#: The modes in which the motors are driven: the balance loop holds the body up.
MOTOR_MODES: Final[frozenset[BalanceMode]] = frozenset(
    {
        BalanceMode.BALANCE,
        BalanceMode.DRIVE,
        BalanceMode.GOTO,
        BalanceMode.PITCH,
        BalanceMode.MANUAL,
        BalanceMode.SYSID,
        BalanceMode.MISSION,
        BalanceMode.RTL,
    }
)
#: :data:`MOTOR_MODES` as BALANCE_MODE values, ascending: for compiled code and numpy.
MOTOR_MODE_VALUES: Final[tuple[int, ...]] = tuple(sorted(int(mode) for mode in MOTOR_MODES))

_UNARMED: Final = frozenset({BalanceMode.IDLE, BalanceMode.FALLEN})
_GUIDED: Final = frozenset(
    {BalanceMode.DRIVE, BalanceMode.GOTO, BalanceMode.SYSID, BalanceMode.MISSION, BalanceMode.RTL}
)


def custom_mode(mode: BalanceMode) -> int:
    """HEARTBEAT.custom_mode for ``mode``: the BALANCE_MODE and its PX4 equivalent."""
    main, sub = PX4_MODES[mode]
    return int(mode) | main << 16 | sub << 24


def armed(mode: BalanceMode) -> bool:
    """Whether the robot is armed in ``mode`` (every mode but IDLE and FALLEN): HEARTBEAT's
    SAFETY_ARMED, and the span of one on-board log in a log folder."""
    return mode not in _UNARMED


def base_mode(mode: BalanceMode) -> int:
    """HEARTBEAT.base_mode flags for ``mode``."""
    flags = int(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    if armed(mode):
        flags |= MAV_MODE_FLAG_SAFETY_ARMED
    if mode in MOTOR_MODES:
        flags |= MAV_MODE_FLAG_STABILIZE_ENABLED
    if mode in _GUIDED:
        flags |= MAV_MODE_FLAG_GUIDED_ENABLED
    if mode == BalanceMode.MANUAL:
        flags |= MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    return flags


def system_status(mode: BalanceMode) -> int:
    """HEARTBEAT.system_status: standby while idle, critical when fallen, else active."""
    if mode == BalanceMode.IDLE:
        return int(MAV_STATE_STANDBY)
    if mode == BalanceMode.FALLEN:
        return int(MAV_STATE_CRITICAL)
    return int(MAV_STATE_ACTIVE)


def balance_mode_of(custom: int) -> int:
    """The BALANCE_MODE value inside a HEARTBEAT.custom_mode (its low byte)."""
    return int(custom) & 0xFF


def mode_request(main: float, sub: float) -> BalanceMode | None:
    """The mode a DO_SET_MODE asks for in the PX4 form (param2, param3), or None.

    Only the modes a mode change can enter by itself are answered: HOLD (balance where
    it stands), READY (motors off), POSCTL (the sticks drive it), MISSION (follow the
    stored mission, what MAVSDK's ``start_mission`` asks) and RETURN_TO_LAUNCH. The motions need
    their parameters, so they have their own commands. NaN (an unused parameter) is 0.
    """
    key = tuple(int(v) if math.isfinite(v) else 0 for v in (main, sub))
    return {
        (PX4_AUTO, PX4_AUTO_LOITER): BalanceMode.BALANCE,
        (PX4_AUTO, PX4_AUTO_READY): BalanceMode.IDLE,
        (PX4_POSCTL, 0): BalanceMode.MANUAL,
        (PX4_AUTO, PX4_AUTO_MISSION): BalanceMode.MISSION,
        (PX4_AUTO, PX4_AUTO_RTL): BalanceMode.RTL,
    }.get((key[0], key[1]))
