"""Typed front of the generated balancebot dialect.

Everything outside ``protocol/generated`` imports messages, enums and the codec from
here, and dispatches on the message classes below (``isinstance(msg, BalanceState)``),
never on type-name strings.
"""

from __future__ import annotations

import enum
import sys
from types import ModuleType
from typing import Final, TypeAlias

from protocol.generated import balancebot as _gen

dialect: Final[ModuleType] = _gen
DIALECT_NAME: Final = "balancebot"

MAVLink = _gen.MAVLink
MAVLinkSigning = _gen.MAVLinkSigning
# The generated module is untyped: its classes are Any to mypy.
Message: TypeAlias = _gen.MAVLink_message
BadData = _gen.MAVLink_bad_data
UnknownMessage = _gen.MAVLink_unknown

# The dialect's own messages.
BalanceState = _gen.MAVLink_balance_state_message
BalanceTruth = _gen.MAVLink_balance_truth_message  # a simulator extension (protocol.robot)
BalanceSensors = _gen.MAVLink_balance_sensors_message
BalanceLoop = _gen.MAVLink_balance_loop_message
BalanceSysid = _gen.MAVLink_balance_sysid_message
BalanceLink = _gen.MAVLink_balance_link_message
# What the filter consumed, tick by tick, in batches (for replay when BALANCE_STATE is slower).
BalanceFilterInputs = _gen.MAVLink_balance_filter_inputs_message
#: Ticks per BALANCE_FILTER_INPUTS (the length of its arrays).
FILTER_BATCH: Final = 10

# The common messages both sides use.
Heartbeat = _gen.MAVLink_heartbeat_message
SysStatus = _gen.MAVLink_sys_status_message
Attitude = _gen.MAVLink_attitude_message
LocalPositionNed = _gen.MAVLink_local_position_ned_message
Statustext = _gen.MAVLink_statustext_message
ParamValue = _gen.MAVLink_param_value_message
ParamSet = _gen.MAVLink_param_set_message
ParamRequestList = _gen.MAVLink_param_request_list_message
ParamRequestRead = _gen.MAVLink_param_request_read_message
CommandLong = _gen.MAVLink_command_long_message
CommandAck = _gen.MAVLink_command_ack_message
ManualControl = _gen.MAVLink_manual_control_message
# What standard clients ask a vehicle for at connect.
Ping = _gen.MAVLink_ping_message
AutopilotVersion = _gen.MAVLink_autopilot_version_message
HomePosition = _gen.MAVLink_home_position_message
ExtendedSysState = _gen.MAVLink_extended_sys_state_message
# What a line carries: a telemetry radio's report, and a stream's granted rate.
RadioStatus = _gen.MAVLink_radio_status_message
MessageInterval = _gen.MAVLink_message_interval_message
GpsGlobalOrigin = _gen.MAVLink_gps_global_origin_message
# The mission protocol (missions and fences; protocol.services.mission_*).
MissionCount = _gen.MAVLink_mission_count_message
MissionRequestList = _gen.MAVLink_mission_request_list_message
MissionRequestInt = _gen.MAVLink_mission_request_int_message
MissionRequest = _gen.MAVLink_mission_request_message  # deprecated: answered with MISSION_ITEM
MissionItemInt = _gen.MAVLink_mission_item_int_message
MissionItemFloat = _gen.MAVLink_mission_item_message  # MISSION_ITEM, the deprecated float form
MissionAck = _gen.MAVLink_mission_ack_message
MissionClearAll = _gen.MAVLink_mission_clear_all_message
MissionSetCurrent = _gen.MAVLink_mission_set_current_message
MissionCurrent = _gen.MAVLink_mission_current_message
MissionItemReached = _gen.MAVLink_mission_item_reached_message
# MAVLink's log protocol (the on-board logs, downloaded).
LogRequestList = _gen.MAVLink_log_request_list_message
LogEntry = _gen.MAVLink_log_entry_message
LogRequestData = _gen.MAVLink_log_request_data_message
LogData = _gen.MAVLink_log_data_message
LogRequestEnd = _gen.MAVLink_log_request_end_message
LogErase = _gen.MAVLink_log_erase_message
#: Bytes of log in one LOG_DATA.
LOG_BLOCK: Final = 90

ROBOT_SYSID: Final = 1
ROBOT_COMPID: Final = _gen.MAV_COMP_ID_AUTOPILOT1
GCS_SYSID: Final = 255
GCS_COMPID: Final = _gen.MAV_COMP_ID_MISSIONPLANNER
#: A SiK telemetry radio's own system and component ids, in the RADIO_STATUS it inserts.
RADIO_SYSID: Final = 51
RADIO_COMPID: Final = _gen.MAV_COMP_ID_TELEMETRY_RADIO


class BalanceMode(enum.IntEnum):
    """BALANCE_MODE of the dialect."""

    IDLE = _gen.BALANCE_MODE_IDLE
    STARTUP = _gen.BALANCE_MODE_STARTUP
    BALANCE = _gen.BALANCE_MODE_BALANCE
    DRIVE = _gen.BALANCE_MODE_DRIVE
    GOTO = _gen.BALANCE_MODE_GOTO
    PITCH = _gen.BALANCE_MODE_PITCH
    MANUAL = _gen.BALANCE_MODE_MANUAL
    FALLEN = _gen.BALANCE_MODE_FALLEN
    SYSID = _gen.BALANCE_MODE_SYSID
    # The real-time robot's own modes, made of the motions above (HEARTBEAT only).
    MISSION = _gen.BALANCE_MODE_MISSION
    RTL = _gen.BALANCE_MODE_RTL


class SysidAxis(enum.IntEnum):
    """BALANCE_SYSID_AXIS of the dialect: the reference a SYSID chirp is added to."""

    PITCH = _gen.BALANCE_SYSID_AXIS_PITCH
    POSITION = _gen.BALANCE_SYSID_AXIS_POSITION
    YAW = _gen.BALANCE_SYSID_AXIS_YAW


class StateFlags(enum.IntFlag):
    """BALANCE_STATE_FLAGS of the dialect."""

    MOTORS_ON = _gen.BALANCE_STATE_FLAGS_MOTORS_ON
    SATURATED = _gen.BALANCE_STATE_FLAGS_SATURATED
    ACCEL_COMPENSATED = _gen.BALANCE_STATE_FLAGS_ACCEL_COMPENSATED
    TURNING = _gen.BALANCE_STATE_FLAGS_TURNING
    GCS_LOST = _gen.BALANCE_STATE_FLAGS_GCS_LOST


class LineSource(enum.IntEnum):
    """BALANCE_LINE_SOURCE of the dialect: where the robot knows its line's rate from."""

    NONE = _gen.BALANCE_LINE_SOURCE_NONE
    BAUD = _gen.BALANCE_LINE_SOURCE_BAUD
    PARAM = _gen.BALANCE_LINE_SOURCE_PARAM


class Cmd(enum.IntEnum):
    """The MAV_CMD values the robot accepts."""

    COMPONENT_ARM_DISARM = _gen.MAV_CMD_COMPONENT_ARM_DISARM
    DO_SET_MODE = _gen.MAV_CMD_DO_SET_MODE
    SET_MESSAGE_INTERVAL = _gen.MAV_CMD_SET_MESSAGE_INTERVAL
    REQUEST_MESSAGE = _gen.MAV_CMD_REQUEST_MESSAGE
    REQUEST_AUTOPILOT_CAPABILITIES = _gen.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES
    GET_HOME_POSITION = _gen.MAV_CMD_GET_HOME_POSITION
    MISSION_START = _gen.MAV_CMD_MISSION_START
    DO_PAUSE_CONTINUE = _gen.MAV_CMD_DO_PAUSE_CONTINUE
    NAV_RETURN_TO_LAUNCH = _gen.MAV_CMD_NAV_RETURN_TO_LAUNCH
    GET_MESSAGE_INTERVAL = _gen.MAV_CMD_GET_MESSAGE_INTERVAL
    BALANCE = _gen.MAV_CMD_BALANCE_BALANCE
    STOP = _gen.MAV_CMD_BALANCE_STOP
    DRIVE = _gen.MAV_CMD_BALANCE_DRIVE
    TURN = _gen.MAV_CMD_BALANCE_TURN
    GOTO = _gen.MAV_CMD_BALANCE_GOTO
    PITCH = _gen.MAV_CMD_BALANCE_PITCH
    SYSID = _gen.MAV_CMD_BALANCE_SYSID
    # Simulator extensions, not the contract's (protocol.robot): a real robot has neither.
    PUSH = _gen.MAV_CMD_BALANCE_PUSH
    RESET = _gen.MAV_CMD_BALANCE_RESET


class Result(enum.IntEnum):
    """MAV_RESULT."""

    ACCEPTED = _gen.MAV_RESULT_ACCEPTED
    TEMPORARILY_REJECTED = _gen.MAV_RESULT_TEMPORARILY_REJECTED
    DENIED = _gen.MAV_RESULT_DENIED
    UNSUPPORTED = _gen.MAV_RESULT_UNSUPPORTED
    FAILED = _gen.MAV_RESULT_FAILED
    IN_PROGRESS = _gen.MAV_RESULT_IN_PROGRESS


class Severity(enum.IntEnum):
    """MAV_SEVERITY of STATUSTEXT."""

    EMERGENCY = _gen.MAV_SEVERITY_EMERGENCY
    ALERT = _gen.MAV_SEVERITY_ALERT
    CRITICAL = _gen.MAV_SEVERITY_CRITICAL
    ERROR = _gen.MAV_SEVERITY_ERROR
    WARNING = _gen.MAV_SEVERITY_WARNING
    NOTICE = _gen.MAV_SEVERITY_NOTICE
    INFO = _gen.MAV_SEVERITY_INFO
    DEBUG = _gen.MAV_SEVERITY_DEBUG


MAV_TYPE_GROUND_ROVER: Final = _gen.MAV_TYPE_GROUND_ROVER
MAV_TYPE_GCS: Final = _gen.MAV_TYPE_GCS
MAV_AUTOPILOT_GENERIC: Final = _gen.MAV_AUTOPILOT_GENERIC
MAV_AUTOPILOT_INVALID: Final = _gen.MAV_AUTOPILOT_INVALID
MAV_PARAM_TYPE_REAL32: Final = _gen.MAV_PARAM_TYPE_REAL32
MAV_PARAM_TYPE_INT32: Final = _gen.MAV_PARAM_TYPE_INT32
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED: Final = _gen.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
MAV_MODE_FLAG_SAFETY_ARMED: Final = _gen.MAV_MODE_FLAG_SAFETY_ARMED
MAV_MODE_FLAG_STABILIZE_ENABLED: Final = _gen.MAV_MODE_FLAG_STABILIZE_ENABLED
MAV_MODE_FLAG_GUIDED_ENABLED: Final = _gen.MAV_MODE_FLAG_GUIDED_ENABLED
MAV_MODE_FLAG_MANUAL_INPUT_ENABLED: Final = _gen.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
MAV_STATE_STANDBY: Final = _gen.MAV_STATE_STANDBY
MAV_STATE_ACTIVE: Final = _gen.MAV_STATE_ACTIVE
MAV_STATE_CRITICAL: Final = _gen.MAV_STATE_CRITICAL
MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT: Final = _gen.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
MAV_PROTOCOL_CAPABILITY_MAVLINK2: Final = _gen.MAV_PROTOCOL_CAPABILITY_MAVLINK2
MAV_LANDED_STATE_ON_GROUND: Final = _gen.MAV_LANDED_STATE_ON_GROUND
MAV_VTOL_STATE_UNDEFINED: Final = _gen.MAV_VTOL_STATE_UNDEFINED
FIRMWARE_VERSION_TYPE_DEV: Final = _gen.FIRMWARE_VERSION_TYPE_DEV
FIRMWARE_VERSION_TYPE_OFFICIAL: Final = _gen.FIRMWARE_VERSION_TYPE_OFFICIAL


def message_classes() -> dict[str, type[Message]]:
    """Every message class of the dialect (common included), by MAVLink name."""
    return {cls.msgname: cls for cls in _gen.mavlink_map.values()}


def register_with_mavutil() -> None:
    """Make ``mavutil.mavlink_connection(url, dialect="balancebot")`` use this dialect.

    ``mavutil.set_dialect`` imports ``pymavlink.dialects.v20.<name>``; registering the
    generated module under that name lets a plain pymavlink user load it unchanged.
    """
    import pymavlink.dialects.v20 as v20

    sys.modules.setdefault("pymavlink.dialects.v20." + DIALECT_NAME, _gen)
    setattr(v20, DIALECT_NAME, _gen)
