"""The command protocol, robot side: COMMAND_LONG answered by COMMAND_ACK, once per
command however often it is resent.
"""

from __future__ import annotations

import logging
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Final

from protocol.links import Peer
from protocol.messages import (
    ROBOT_COMPID,
    ROBOT_SYSID,
    CommandAck,
    CommandLong,
    Message,
    Result,
    Severity,
)
from protocol.services.common import Send, _mav_cmd_name, _targets_us
from protocol.services.statustext import StatustextIds, statustext_messages

_log = logging.getLogger(__name__)

#: ``handler(peer, msg)``: the peer the COMMAND_LONG came from, and the command.
CommandHandler = Callable[[Peer, Message], tuple[Result, str]]

#: The results whose reason travels as STATUSTEXT.
_EXPLAINED: Final = frozenset({Result.DENIED, Result.FAILED, Result.TEMPORARILY_REJECTED})


@dataclass
class _Answered:
    params: bytes
    result: int
    reason: str
    text_id: int
    at: float


def _params_key(msg: Message) -> bytes:
    # Bitwise, so that NaN parameters (unused ones, by MAVLink convention) compare equal.
    return struct.pack(
        "<7f", msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7
    )


class CommandServer:
    """Answers every COMMAND_LONG for us (or for everyone) with a COMMAND_ACK.

    ``register(command_id, handler)``; ``handler(peer, msg)`` returns (MAV_RESULT,
    reason); what it sends of its own (a requested message) goes to ``peer``, as the ACK.
    Unknown commands get UNSUPPORTED, without STATUSTEXT. A reason is sent (as STATUSTEXT,
    its id in the ACK) for DENIED, FAILED and TEMPORARILY_REJECTED. A handler that raises
    is answered FAILED with a short reason naming the command, never Python's message
    (that goes to this module's logger). A resend (confirmation > 0) of the command last
    run for the same sender, with bitwise-identical parameters, within ``dedupe_window``
    s, is answered again from the stored result without running the handler again.
    (MAVLink has no command instance id: if the first try of a new but identical command
    is lost and a retry arrives inside the window, it is taken for a resend of the
    previous one.)
    """

    def __init__(
        self,
        send: Send,
        *,
        system_id: int = ROBOT_SYSID,
        component_id: int = ROBOT_COMPID,
        dedupe_window: float = 10.0,
        severity: int = Severity.WARNING,
        text_ids: StatustextIds | None = None,
    ):
        self._send = send
        self.system_id = system_id
        self.component_id = component_id
        self.dedupe_window = dedupe_window
        self.severity = severity
        self._text_ids = text_ids or StatustextIds()
        self._handlers: dict[int, CommandHandler] = {}
        self._answered: dict[tuple[Peer, int, int, int], _Answered] = {}

    def register(self, command_id: int, handler: CommandHandler) -> None:
        self._handlers[int(command_id)] = handler

    def on_message(self, peer: Peer, msg: Message, now: float) -> None:
        """Take in ``msg`` from ``peer``, received at clock time ``now`` (s)."""
        if not isinstance(msg, CommandLong):
            return
        if not _targets_us(msg, self.system_id, self.component_id):
            return
        key = (peer, msg.get_srcSystem(), msg.get_srcComponent(), msg.command)
        params = _params_key(msg)
        done = self._answered.get(key)
        if (
            msg.confirmation > 0
            and done is not None
            and done.params == params
            and now - done.at <= self.dedupe_window
        ):
            self._reply(peer, msg, done)
            return
        handler = self._handlers.get(msg.command)
        result: int
        if handler is None:
            result, reason = Result.UNSUPPORTED, ""
        else:
            result, reason = self._run(handler, peer, msg)
        text_id = 0
        if reason and result in _EXPLAINED:
            text_id = self._text_ids.next()
        done = _Answered(params, int(result), reason, text_id, now)
        self._answered[key] = done
        self._reply(peer, msg, done)

    @staticmethod
    def _run(handler: CommandHandler, peer: Peer, msg: Message) -> tuple[int, str]:
        name = _mav_cmd_name(msg.command)
        try:
            return handler(peer, msg)
        except (ValueError, TypeError, ArithmeticError):
            # int(nan), a bad enum value: the sender's parameters, not the robot, are wrong.
            _log.info("%s: handler refused its parameters", name, exc_info=True)
            return Result.FAILED, f"{name}: bad parameters"
        except Exception:  # a robot must answer, even when a handler is broken
            _log.warning("%s: handler failed", name, exc_info=True)
            return Result.FAILED, f"{name}: internal error"

    def _reply(self, peer: Peer, msg: Message, done: _Answered) -> None:
        if done.text_id:
            for text in statustext_messages(done.reason, self.severity, done.text_id):
                self._send(text, peer)
        ack = CommandAck(
            msg.command, done.result, 0, done.text_id, msg.get_srcSystem(), msg.get_srcComponent()
        )
        self._send(ack, peer)

    def tick(self, now: float) -> None:
        stale = [k for k, d in self._answered.items() if now - d.at > self.dedupe_window]
        for key in stale:
            del self._answered[key]
