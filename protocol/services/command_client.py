"""The command protocol, ground-station side: COMMAND_LONG resent until its COMMAND_ACK
comes, with the robot's reason for a refusal.

A command ends unacknowledged after ``tries`` sends, or when its ``deadline`` (s from
the start) passes, whichever comes first; either may be left open (None). On a lossy link
a deadline serves better than a count: at 40 % loss each way a try is answered with
probability 0.36, so five tries fail one command in ten, while a resend every 0.25 s for
6 s fails one in 40,000 at the same cost in time to give up on a robot that is not there.
"""

from __future__ import annotations

import math
import secrets
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Final

from protocol.links import Peer
from protocol.messages import (
    GCS_COMPID,
    GCS_SYSID,
    ROBOT_COMPID,
    ROBOT_SYSID,
    Cmd,
    CommandAck,
    CommandLong,
    Message,
    Result,
    Severity,
    Statustext,
)
from protocol.services.common import Send, _command_name
from protocol.services.statustext import StatustextAssembler


@dataclass(frozen=True)
class CommandOutcome:
    """How a command ended: MAV_RESULT (None: never acknowledged) and the robot's reason."""

    command: int
    result: int | None
    reason: str
    attempts: int
    elapsed: float = 0.0
    """Seconds from the first send to the end."""

    @property
    def accepted(self) -> bool:
        return self.result == Result.ACCEPTED

    def describe(self) -> str:
        name = _command_name(self.command)
        if self.result is None:
            within = f" in {self.elapsed:.1f} s" if self.elapsed else ""
            return f"{name}: no COMMAND_ACK after {self.attempts} tries{within}"
        try:
            verdict = Result(self.result).name
        except ValueError:
            verdict = f"result {self.result}"
        return f"{name}: {verdict}" + (f" ({self.reason})" if self.reason else "")


#: The dialect's own commands, which leave param7 unused: the client puts a number there
#: that changes with every new command, so that the robot tells a resend of a command
#: (the same number) from a new command with the same parameters (another number).
#: MAVLink has no command instance id; without one, a new ``turn 10`` whose first try is
#: lost and whose resend arrives is answered as a resend of the previous ``turn 10``.
INSTANCE_COMMANDS: Final = frozenset(
    int(c)
    for c in (Cmd.BALANCE, Cmd.STOP, Cmd.DRIVE, Cmd.TURN, Cmd.GOTO, Cmd.PITCH, Cmd.PUSH, Cmd.RESET)
)
_INSTANCES: Final = 1 << 24  # whole numbers a float32 holds exactly

#: After a command that was resent, how long (s) the next one with the same command id
#: waits before its first send: the ACKs of the resends may still be on their way, and
#: COMMAND_ACK does not say which command instance it answers.
STALE_ACK_S: Final = 0.5


class CommandOp:
    """One command in flight. ``done`` once acknowledged, out of tries or past its
    deadline. ``deadline`` is when the current try times out (clock s); ``give_up_at``
    when the command as a whole does (inf without a deadline)."""

    def __init__(
        self,
        command: int,
        params: Sequence[float],
        tries: int | None,
        timeout: float,
        deadline: float | None = None,
    ):
        if not 0 <= len(params) <= 7:
            raise ValueError("COMMAND_LONG carries at most 7 parameters")
        if tries is None and deadline is None:
            raise ValueError("a command needs a number of tries, a deadline, or both")
        self.command = int(command)
        self.params = [float(p) for p in params] + [0.0] * (7 - len(params))
        self.tries = max(1, tries) if tries is not None else None
        self.timeout = timeout
        self.limit = deadline
        self.attempts = 0
        self.deadline = 0.0
        self.started = 0.0
        self.last_sent = 0.0
        self.give_up_at = math.inf
        self.outcome: CommandOutcome | None = None
        self.on_done: Callable[[CommandOp], None] | None = None
        self.fallback_reason = ""

    @property
    def done(self) -> bool:
        return self.outcome is not None

    def may_resend(self, now: float) -> bool:
        """Whether another try is allowed at clock time ``now``."""
        return (self.tries is None or self.attempts < self.tries) and now < self.give_up_at


class CommandClient:
    """Sends COMMAND_LONG to the target and waits for its COMMAND_ACK, resending on timeout.

    Each resend increments ``confirmation``; the dialect's own commands carry an instance
    number in param7 (see :data:`INSTANCE_COMMANDS`). A refusal whose reason (the STATUSTEXT named
    by result_param2) was lost is asked once more, which the server answers from its
    stored result. Only one command per command id is in flight at a time; one that
    follows a resent command of the same id waits up to :data:`STALE_ACK_S` before its
    first send, and an ACK that comes before that first send is ignored.
    """

    def __init__(
        self,
        send: Send,
        *,
        system_id: int = GCS_SYSID,
        component_id: int = GCS_COMPID,
        target_system: int = ROBOT_SYSID,
        target_component: int = ROBOT_COMPID,
        first_instance: int | None = None,
    ):
        self._send = send
        self.system_id = system_id
        self.component_id = component_id
        self.target_system = target_system
        self.target_component = target_component
        # Where this client's instance numbers start (random: another process of the same
        # system id behind one serial relay counts from elsewhere).
        self._instance = (
            first_instance if first_instance is not None else secrets.randbelow(_INSTANCES)
        )
        self._ops: dict[int, CommandOp] = {}
        # Command id -> clock s of the last send of a finished command that was resent.
        self._resent: dict[int, float] = {}
        self._texts: OrderedDict[int, str] = OrderedDict()
        self._assembler = StatustextAssembler()

    def start(
        self,
        command: int,
        params: Sequence[float] = (),
        *,
        now: float,
        tries: int | None = 3,
        timeout: float = 1.0,
        deadline: float | None = None,
        on_done: Callable[[CommandOp], None] | None = None,
    ) -> CommandOp:
        """Send a command at clock time ``now`` (s), resent every ``timeout`` s until
        acknowledged, ``tries`` sends or ``deadline`` s (None: no limit of that kind).
        Raises ValueError if one with the same command id is in flight."""
        op = CommandOp(command, params, tries, timeout, deadline)
        if op.command in self._ops:
            raise ValueError(f"{_command_name(op.command)} is already in flight")
        if op.command in INSTANCE_COMMANDS and len(params) < 7:
            self._instance = self._instance % (_INSTANCES - 1) + 1  # 1 .. 2**24 - 1
            op.params[6] = float(self._instance)
        op.on_done = on_done
        op.started = now
        if deadline is not None:
            op.give_up_at = now + deadline
        self._ops[op.command] = op
        quiet_until = self._resent.pop(op.command, -math.inf) + STALE_ACK_S
        if now < quiet_until:
            op.deadline = quiet_until  # the first send, from tick()
            op.give_up_at += quiet_until - now
        else:
            self._transmit(op, now)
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
        op.last_sent = now
        self._send(msg, None)

    def _finish(self, op: CommandOp, result: int | None, reason: str, now: float) -> None:
        self._ops.pop(op.command, None)
        if op.attempts > 1:
            self._resent[op.command] = op.last_sent
        elapsed = now - op.started if op.limit is not None else 0.0
        op.outcome = CommandOutcome(op.command, result, reason, op.attempts, elapsed)
        if op.on_done is not None:
            op.on_done(op)

    def on_message(self, peer: Peer, msg: Message, now: float) -> None:
        """Take in ``msg`` from ``peer``, received at clock time ``now`` (s)."""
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
            or op.attempts == 0  # an answer to the command before it
            or msg.target_system not in (0, self.system_id)
            or msg.target_component not in (0, self.component_id)
        ):
            return
        if msg.result == Result.IN_PROGRESS:
            op.deadline = now + op.timeout  # the final ACK follows
            op.give_up_at = max(op.give_up_at, op.deadline)
            return
        reason = ""
        if msg.result != Result.ACCEPTED:
            text_id = int(msg.result_param2)
            if text_id:
                found = self._texts.get(text_id)
                if found is None and op.may_resend(now):
                    self._transmit(op, now)  # the reason was lost: ask again
                    return
                reason = found or ""
            else:
                reason = op.fallback_reason
        self._finish(op, int(msg.result), reason, now)

    def tick(self, now: float) -> None:
        for op in list(self._ops.values()):
            if now >= op.give_up_at:
                self._finish(op, None, "", now)
            elif now < op.deadline:
                continue
            elif op.may_resend(now):
                self._transmit(op, now)
            else:
                self._finish(op, None, "", now)

    def cancel_all(self, now: float) -> None:
        """Give up every command in flight at clock time ``now`` (each ends unacknowledged)."""
        for op in list(self._ops.values()):
            self._finish(op, None, "cancelled", now)
