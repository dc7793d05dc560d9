"""What every service shares: the ``send`` it is given, and addressing."""

from __future__ import annotations

from collections.abc import Callable

from protocol.links import Peer
from protocol.messages import Cmd, Message, dialect

Send = Callable[[Message, Peer | None], None]


def _targets_us(msg: Message, system_id: int, component_id: int) -> bool:
    """Whether a targeted message is for us (0 is the broadcast address)."""
    return msg.target_system in (0, system_id) and msg.target_component in (0, component_id)


def _command_name(command: int) -> str:
    try:
        return Cmd(command).name
    except ValueError:
        return f"command {command}"


def _mav_cmd_name(command: int) -> str:
    """The dialect's name of a command ("MAV_CMD_COMPONENT_ARM_DISARM"), for texts."""
    entry = dialect.enums["MAV_CMD"].get(command)
    return entry.name if entry is not None else f"command {command}"
