"""The command protocol, ground-station side: COMMAND_LONG resent until its COMMAND_ACK
comes, with the robot's reason for a refusal.
"""

from __future__ import annotations

import time
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from protocol.links import Peer
from protocol.messages import (
    GCS_COMPID,
    GCS_SYSID,
    ROBOT_COMPID,
    ROBOT_SYSID,
    CommandAck,
    CommandLong,
    Message,
    Result,
    Severity,
    Statustext,
)
from protocol.services.common import Clock, Send, _command_name
from protocol.services.statustext import StatustextAssembler


@dataclass(frozen=True)
class CommandOutcome:
    """How a command ended: MAV_RESULT (None: never acknowledged) and the robot's reason."""

    command: int
    result: int | None
    reason: str
    attempts: int

    @property
    def accepted(self) -> bool:
        return self.result == Result.ACCEPTED

    def describe(self) -> str:
        name = _command_name(self.command)
        if self.result is None:
            return f"{name}: no COMMAND_ACK after {self.attempts} tries"
        try:
            verdict = Result(self.result).name
        except ValueError:
            verdict = f"result {self.result}"
        return f"{name}: {verdict}" + (f" ({self.reason})" if self.reason else "")


class CommandOp:
    """One command in flight. ``done`` once acknowledged or out of tries."""

    def __init__(self, command: int, params: Sequence[float], tries: int, timeout: float):
        if not 0 <= len(params) <= 7:
            raise ValueError("COMMAND_LONG carries at most 7 parameters")
        self.command = int(command)
        self.params = [float(p) for p in params] + [0.0] * (7 - len(params))
        self.tries = max(1, tries)
        self.timeout = timeout
        self.attempts = 0
        self.deadline = 0.0
        self.started = 0.0
        self.outcome: CommandOutcome | None = None
        self.on_done: Callable[[CommandOp], None] | None = None
        self.fallback_reason = ""

    @property
    def done(self) -> bool:
        return self.outcome is not None


class CommandClient:
    """Sends COMMAND_LONG to the target and waits for its COMMAND_ACK, resending on timeout.

    Each resend increments ``confirmation``. A refusal whose reason (the STATUSTEXT named
    by result_param2) was lost is asked once more, which the server answers from its
    stored result. Only one command per command id is in flight at a time.
    """

    def __init__(
        self,
        send: Send,
        clock: Clock = time.monotonic,
        *,
        system_id: int = GCS_SYSID,
        component_id: int = GCS_COMPID,
        target_system: int = ROBOT_SYSID,
        target_component: int = ROBOT_COMPID,
    ):
        self._send = send
        self._clock = clock
        self.system_id = system_id
        self.component_id = component_id
        self.target_system = target_system
        self.target_component = target_component
        self._ops: dict[int, CommandOp] = {}
        self._texts: OrderedDict[int, str] = OrderedDict()
        self._assembler = StatustextAssembler()

    def start(
        self,
        command: int,
        params: Sequence[float] = (),
        *,
        tries: int = 3,
        timeout: float = 1.0,
        on_done: Callable[[CommandOp], None] | None = None,
    ) -> CommandOp:
        """Send a command; ``timeout`` s per try. Raises ValueError if one is in flight."""
        op = CommandOp(command, params, tries, timeout)
        if op.command in self._ops:
            raise ValueError(f"{_command_name(op.command)} is already in flight")
        op.on_done = on_done
        op.started = self._clock()
        self._ops[op.command] = op
        self._transmit(op, op.started)
        return op

    def _transmit(self, op: CommandOp, now: float) -> None:
        msg = CommandLong(
            self.target_system,
            self.target_component,
            op.command,
            min(op.attempts, 255),
            *op.params,
        )
        op.attempts += 1
        op.deadline = now + op.timeout
        self._send(msg, None)

    def _finish(self, op: CommandOp, result: int | None, reason: str) -> None:
        self._ops.pop(op.command, None)
        op.outcome = CommandOutcome(op.command, result, reason, op.attempts)
        if op.on_done is not None:
            op.on_done(op)

    def on_message(self, peer: Peer, msg: Message) -> None:
        if msg.get_srcSystem() != self.target_system:
            return
        if isinstance(msg, Statustext):
            text = self._assembler.feed(msg)
            if text is None:
                return
            if msg.id:
                self._texts[int(msg.id)] = text
                while len(self._texts) > 64:
                    self._texts.popitem(last=False)
            if msg.severity <= Severity.WARNING:
                # Only a warning or worse can be a refusal's reason, as for parameters.
                for pending in self._ops.values():
                    pending.fallback_reason = text
            return
        if not isinstance(msg, CommandAck):
            return
        op = self._ops.get(msg.command)
        # Addressed to this component too: two ground stations of one system id (behind
        # one serial relay, say) must not take each other's ACKs.
        if (
            op is None
            or msg.target_system not in (0, self.system_id)
            or msg.target_component not in (0, self.component_id)
        ):
            return
        now = self._clock()
        if msg.result == Result.IN_PROGRESS:
            op.deadline = now + op.timeout  # the final ACK follows
            return
        reason = ""
        if msg.result != Result.ACCEPTED:
            text_id = int(msg.result_param2)
            if text_id:
                found = self._texts.get(text_id)
                if found is None and op.attempts < op.tries:
                    self._transmit(op, now)  # the reason was lost: ask again
                    return
                reason = found or ""
            else:
                reason = op.fallback_reason
        self._finish(op, int(msg.result), reason)

    def tick(self, now: float) -> None:
        for op in list(self._ops.values()):
            if now < op.deadline:
                continue
            if op.attempts < op.tries:
                self._transmit(op, now)
            else:
                self._finish(op, None, "")

    def cancel_all(self) -> None:
        """Give up every command in flight (each ends unacknowledged)."""
        for op in list(self._ops.values()):
            self._finish(op, None, "cancelled")
