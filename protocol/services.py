"""Sans-I/O MAVLink services shared by the robot and the ground station.

Every service is a plain object: it is given a ``send(msg, peer)`` callable (peer None
means every peer) and a clock, is fed decoded messages with ``on_message(peer, msg)``,
and does its timed work in ``tick(now)``. No sockets, no threads: the robot's loop, the
ground station's receive thread and the tests drive the same code.

- :class:`HeartbeatService`: our HEARTBEAT at 1 Hz; remote systems' link up/down.
- :class:`CommandServer` / :class:`CommandClient`: COMMAND_LONG answered by COMMAND_ACK,
  with retries (``confirmation`` incremented) that never run a handler twice.
- :class:`ParamServer` / :class:`ParamClient`: the parameter protocol with paced listing,
  re-requests of what was missed, and verified sets.

Conventions of this project, beyond MAVLink's:

- A refusal's reason travels as STATUSTEXT, sent just before the COMMAND_ACK or
  PARAM_VALUE it explains, to the requester only. For commands, the STATUSTEXT's ``id``
  is repeated in COMMAND_ACK.result_param2, so the client knows which text is the reason
  (reasons longer than 50 characters are sent as chunks of that id).
- A PARAM_SET of an unknown name gets no PARAM_VALUE, only the STATUSTEXT, as ArduPilot
  and PX4 do: a PARAM_VALUE with the unknown name (and NaN) would make QGroundControl and
  MAVProxy add a parameter that does not exist. A refused set of a known name gets the
  unchanged value back, to the requester; an accepted one is broadcast, so every ground
  station sees the change. Every value is sent as MAV_PARAM_TYPE_REAL32, which every
  ground station shows correctly (integer parameters hold whole numbers).
- STATUSTEXTs are one message of id 0 when they fit in 50 characters, else chunks of an
  id from the system's :class:`StatustextIds` (:func:`statustext_messages` chooses).
- A COMMAND_ACK of UNSUPPORTED comes without STATUSTEXT: ground stations probe commands
  at connect time, and the result says it all.
- The parameter client verifies values, not texts. A set succeeds when a PARAM_VALUE of
  the name carries the float32 of the requested value, a get when a PARAM_VALUE of the
  name arrives, whatever STATUSTEXTs came (the robot may broadcast a NOTICE such as
  "LOOP_RATE: takes effect at restart" with an accepted set). A STATUSTEXT from the
  target that names the parameter, has severity WARNING or more serious, and arrives
  after the request went out is the refusal reason only if the echo carries another
  value (a refused set) or no PARAM_VALUE follows it within :data:`REASON_WAIT` s (an
  unknown name).
"""

from __future__ import annotations

import dataclasses
import difflib
import logging
import math
import re
import struct
import threading
import time
import zlib
from collections import OrderedDict, deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Final

from protocol.errors import ParamError
from protocol.links import Peer
from protocol.messages import (
    GCS_COMPID,
    GCS_SYSID,
    MAV_AUTOPILOT_GENERIC,
    MAV_PARAM_TYPE_REAL32,
    MAV_STATE_STANDBY,
    MAV_TYPE_GROUND_ROVER,
    ROBOT_COMPID,
    ROBOT_SYSID,
    Cmd,
    CommandAck,
    CommandLong,
    Heartbeat,
    Message,
    ParamRequestList,
    ParamRequestRead,
    ParamSet,
    ParamValue,
    Result,
    Severity,
    Statustext,
    dialect,
)
from protocol.params import MAX_NAME_LEN, ParamTable

Send = Callable[[Message, Peer | None], None]
Clock = Callable[[], float]

STATUSTEXT_LEN: Final = 50
MAVLINK_VERSION: Final = 3
#: How long (s) the parameter client waits after a refusal reason for the PARAM_VALUE
#: that may still prove the operation good; the server sends both back to back.
REASON_WAIT: Final = 0.25
_F32: Final = struct.Struct("<f")
_log = logging.getLogger(__name__)


# -- small helpers ------------------------------------------------------------------------


def decode_name(raw: str | bytes) -> str:
    """A MAVLink char[] field as text: up to the first NUL, which may be absent."""
    if isinstance(raw, bytes | bytearray):
        return bytes(raw).split(b"\x00", 1)[0].decode("ascii", errors="replace")
    return raw.split("\x00", 1)[0]


def encode_name(name: str) -> bytes:
    """A parameter name as the 16-byte param_id field takes it (ASCII, at most 16)."""
    raw = name.encode("ascii", errors="replace")
    if len(raw) > MAX_NAME_LEN:
        raise ParamError(f"parameter name {name!r} is longer than {MAX_NAME_LEN} characters")
    return raw


def float32(value: float) -> float:
    """``value`` rounded to the nearest float32, as it travels in MAVLink float fields."""
    try:
        result: float = _F32.unpack(_F32.pack(value))[0]
    except OverflowError:
        return math.copysign(math.inf, value)
    return result


def same_float32(a: float, b: float) -> bool:
    """Whether two values are the same float32 (NaN equals NaN here)."""
    fa, fb = float32(a), float32(b)
    return fa == fb or (math.isnan(fa) and math.isnan(fb))


def statustext_messages(
    text: str,
    severity: int = Severity.WARNING,
    text_id: int | None = None,
    *,
    ids: StatustextIds | None = None,
) -> list[Message]:
    """STATUSTEXT messages carrying ``text``.

    With ``text_id`` None (the usual call) the function chooses: a text of at most 50
    characters is one message of id 0; a longer one is split into chunks of a new id
    from ``ids``, the system's :class:`StatustextIds` (without one, an id derived from
    the text itself, so that no state is kept between calls).

    An explicit ``text_id`` forces the form: 0 gives one message, cut to 50 characters;
    another id gives chunks of that id even for a short text (as a COMMAND_ACK that
    names its reason's id needs). Chunks are 50 characters; the last is shorter (an
    empty one is added if needed), which is how a receiver knows it is last.
    """
    raw = text.encode("ascii", errors="replace")
    if text_id is None:
        if len(raw) <= STATUSTEXT_LEN:
            text_id = 0
        else:
            text_id = ids.next() if ids is not None else 1 + zlib.crc32(raw) % 0xFFFF
    if text_id == 0:
        return [Statustext(severity, raw[:STATUSTEXT_LEN], 0, 0)]
    chunks = [raw[k : k + STATUSTEXT_LEN] for k in range(0, len(raw), STATUSTEXT_LEN)] or [b""]
    if len(chunks[-1]) == STATUSTEXT_LEN:
        chunks.append(b"")
    return [Statustext(severity, c, text_id, seq) for seq, c in enumerate(chunks[:256])]


class StatustextAssembler:
    """Joins chunked STATUSTEXTs (MAVLink 2 ``id``/``chunk_seq``) back into texts."""

    def __init__(self, max_pending: int = 32):
        self._max_pending = max_pending
        self._parts: OrderedDict[tuple[int, int, int], dict[int, str]] = OrderedDict()
        self._last: dict[tuple[int, int, int], int] = {}

    def feed(self, msg: Message) -> str | None:
        """The complete text once ``msg`` completes one, else None."""
        text = decode_name(msg.text)
        text_id = int(msg.id)
        if text_id == 0:
            return text
        key = (msg.get_srcSystem(), msg.get_srcComponent(), text_id)
        parts = self._parts.get(key)
        if parts is None:
            parts = self._parts[key] = {}
            while len(self._parts) > self._max_pending:
                old, _ = self._parts.popitem(last=False)
                self._last.pop(old, None)
        seq = int(msg.chunk_seq)
        parts[seq] = text
        if len(text) < STATUSTEXT_LEN:
            self._last[key] = seq
        last = self._last.get(key)
        if last is None or any(k not in parts for k in range(last + 1)):
            return None
        del self._parts[key]
        del self._last[key]
        return "".join(parts[k] for k in range(last + 1))


class StatustextIds:
    """Hands out STATUSTEXT ids (1..65535, wrapping). Services of one system share one,
    so that a client never takes one service's text for another's."""

    def __init__(self) -> None:
        self._last = 0
        self._lock = threading.Lock()  # the robot's loop and a logger may share one

    def next(self) -> int:
        with self._lock:
            self._last = self._last % 0xFFFF + 1
            return self._last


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


# -- heartbeat -----------------------------------------------------------------------------


@dataclass(frozen=True)
class OwnStatus:
    """What our HEARTBEAT reports besides type and autopilot."""

    base_mode: int = 0
    custom_mode: int = 0
    system_status: int = MAV_STATE_STANDBY


@dataclass
class Remote:
    """A remote system seen on a peer: its last HEARTBEAT and whether its link is up."""

    peer: Peer
    system_id: int
    component_id: int
    heartbeat: Message
    last_seen: float
    """Clock seconds of the last HEARTBEAT."""
    up: bool = True


class HeartbeatService:
    """Sends our HEARTBEAT every ``period`` s and tracks the remote systems' heartbeats.

    A remote (peer, system id) is up from its first HEARTBEAT until ``timeout`` s pass
    without one (3.5 s, as QGroundControl). ``on_change(remote)`` is called on each up or
    down transition. ``status()`` supplies base mode, custom mode and system status.
    A remote silent for ``forget_after`` s is dropped from :meth:`remotes`: every new UDP
    client port is a new peer, so the table would otherwise only grow.
    """

    def __init__(
        self,
        send: Send,
        clock: Clock = time.monotonic,
        *,
        mav_type: int = MAV_TYPE_GROUND_ROVER,
        autopilot: int = MAV_AUTOPILOT_GENERIC,
        system_id: int = ROBOT_SYSID,
        component_id: int = ROBOT_COMPID,
        status: Callable[[], OwnStatus] | None = None,
        period: float = 1.0,
        timeout: float = 3.5,
        on_change: Callable[[Remote], None] | None = None,
        forget_after: float = 60.0,
    ):
        self._send = send
        self._clock = clock
        self.mav_type = mav_type
        self.autopilot = autopilot
        self._own = (system_id, component_id)
        self._status = status or OwnStatus
        self.period = period
        self.timeout = timeout
        self.forget_after = max(forget_after, timeout)
        self._on_change = on_change
        self._next = -math.inf
        self._remotes: dict[tuple[Peer, int], Remote] = {}

    def on_message(self, peer: Peer, msg: Message) -> None:
        if not isinstance(msg, Heartbeat):
            return
        system_id, component_id = msg.get_srcSystem(), msg.get_srcComponent()
        if (system_id, component_id) == self._own:
            return
        now = self._clock()
        remote = self._remotes.get((peer, system_id))
        if remote is None:
            remote = Remote(peer, system_id, component_id, msg, now)
            self._remotes[(peer, system_id)] = remote
            self._changed(remote)
            return
        remote.heartbeat = msg
        remote.component_id = component_id
        remote.last_seen = now
        if not remote.up:
            remote.up = True
            self._changed(remote)

    def tick(self, now: float) -> None:
        if now >= self._next:
            status = self._status()
            self._send(
                Heartbeat(
                    self.mav_type,
                    self.autopilot,
                    status.base_mode,
                    status.custom_mode,
                    status.system_status,
                    MAVLINK_VERSION,
                ),
                None,
            )
            # Keep the 1 Hz grid, but do not burst to catch up after a stall.
            self._next = max(self._next + self.period, now + 0.5 * self.period)
        gone: list[tuple[Peer, int]] = []
        for key, remote in self._remotes.items():
            silent = now - remote.last_seen
            if remote.up and silent > self.timeout:
                remote.up = False
                self._changed(remote)
            if not remote.up and silent > self.forget_after:
                gone.append(key)
        for key in gone:
            del self._remotes[key]

    def _changed(self, remote: Remote) -> None:
        if self._on_change is not None:
            self._on_change(dataclasses.replace(remote))

    def is_up(self, system_id: int | None = None, peer: Peer | None = None) -> bool:
        """Whether any matching remote (all if None) has a live link."""
        return any(
            r.up
            and (system_id is None or r.system_id == system_id)
            and (peer is None or r.peer == peer)
            for r in self._remotes.values()
        )

    def remotes(self) -> list[Remote]:
        """A snapshot of every remote seen, up or down (until ``forget_after``)."""
        return [dataclasses.replace(r) for r in self._remotes.values()]

    def heartbeat_of(self, system_id: int) -> Message | None:
        """The latest HEARTBEAT of ``system_id`` on any peer, or None."""
        best: Remote | None = None
        for r in self._remotes.values():
            if r.system_id == system_id and (best is None or r.last_seen > best.last_seen):
                best = r
        return best.heartbeat if best is not None else None

    def forget(self, peer: Peer) -> None:
        """Drop the remotes of a peer that went away."""
        for key in [k for k in self._remotes if k[0] == peer]:
            del self._remotes[key]


# -- commands ------------------------------------------------------------------------------

CommandHandler = Callable[[Message], tuple[Result, str]]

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

    ``register(command_id, handler)``; ``handler(msg)`` returns (MAV_RESULT, reason).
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
        clock: Clock = time.monotonic,
        *,
        system_id: int = ROBOT_SYSID,
        component_id: int = ROBOT_COMPID,
        dedupe_window: float = 10.0,
        severity: int = Severity.WARNING,
        text_ids: StatustextIds | None = None,
    ):
        self._send = send
        self._clock = clock
        self.system_id = system_id
        self.component_id = component_id
        self.dedupe_window = dedupe_window
        self.severity = severity
        self._text_ids = text_ids or StatustextIds()
        self._handlers: dict[int, CommandHandler] = {}
        self._answered: dict[tuple[Peer, int, int, int], _Answered] = {}

    def register(self, command_id: int, handler: CommandHandler) -> None:
        self._handlers[int(command_id)] = handler

    def on_message(self, peer: Peer, msg: Message) -> None:
        if not isinstance(msg, CommandLong):
            return
        if not _targets_us(msg, self.system_id, self.component_id):
            return
        now = self._clock()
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
            result, reason = self._run(handler, msg)
        text_id = 0
        if reason and result in _EXPLAINED:
            text_id = self._text_ids.next()
        done = _Answered(params, int(result), reason, text_id, now)
        self._answered[key] = done
        self._reply(peer, msg, done)

    @staticmethod
    def _run(handler: CommandHandler, msg: Message) -> tuple[int, str]:
        name = _mav_cmd_name(msg.command)
        try:
            return handler(msg)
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


# -- parameters: server --------------------------------------------------------------------


def param_value_message(table: ParamTable, name: str) -> Message:
    """The PARAM_VALUE of ``name`` in ``table`` (as REAL32, with count and index)."""
    return ParamValue(
        encode_name(name),
        table.get(name),
        MAV_PARAM_TYPE_REAL32,
        len(table),
        table.index(name),
    )


class ParamServer:
    """Serves a :class:`~protocol.params.ParamTable` over the parameter protocol.

    PARAM_REQUEST_LIST streams every value to the requester, at most ``max_per_tick``
    PARAM_VALUEs per :meth:`tick` (so a serial link is not flooded); PARAM_REQUEST_READ
    answers by index or by name; PARAM_SET is validated by the table, then by
    ``validate(name, value)`` (which raises ParamError to refuse), stored, reported to
    ``on_change(name, value)`` if it changed, and broadcast. Refusals: see the module
    docstring.
    """

    def __init__(
        self,
        table: ParamTable,
        send: Send,
        on_change: Callable[[str, float], None] | None = None,
        validate: Callable[[str, float], None] | None = None,
        *,
        clock: Clock = time.monotonic,
        system_id: int = ROBOT_SYSID,
        component_id: int = ROBOT_COMPID,
        max_per_tick: int = 8,
        severity: int = Severity.WARNING,
        text_ids: StatustextIds | None = None,
    ):
        self.table = table
        self._clock = clock  # for symmetry with the other services; pacing is per tick
        self._text_ids = text_ids or StatustextIds()
        self._send = send
        self._on_change = on_change
        self._validate = validate
        self.system_id = system_id
        self.component_id = component_id
        self.max_per_tick = max_per_tick
        self.severity = severity
        self._names = [spec.name for spec in table.specs]
        self._streams: OrderedDict[Peer, deque[int]] = OrderedDict()

    def on_message(self, peer: Peer, msg: Message) -> None:
        if isinstance(msg, ParamRequestList):
            if _targets_us(msg, self.system_id, self.component_id):
                # A new request restarts that peer's stream from the first index.
                self._streams[peer] = deque(range(len(self._names)))
                self._streams.move_to_end(peer)
        elif isinstance(msg, ParamRequestRead):
            if _targets_us(msg, self.system_id, self.component_id):
                self._read(peer, msg)
        elif isinstance(msg, ParamSet) and _targets_us(msg, self.system_id, self.component_id):
            self._set(peer, msg)

    def _value(self, index: int) -> Message:
        return param_value_message(self.table, self._names[index])

    def _refuse(self, peer: Peer, reason: str) -> None:
        for text in statustext_messages(reason, self.severity, ids=self._text_ids):
            self._send(text, peer)

    def _unknown(self, name: str) -> str:
        # Shorter than params.unknown_message, which lists every name when none is close:
        # a STATUSTEXT should stay within a chunk or two.
        close = difflib.get_close_matches(name.upper(), self._names, n=3, cutoff=0.5)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        return f"unknown parameter {name!r}{hint}"

    def _read(self, peer: Peer, msg: Message) -> None:
        if msg.param_index >= 0:
            if msg.param_index < len(self._names):
                self._send(self._value(msg.param_index), peer)
            else:
                self._refuse(
                    peer,
                    f"parameter index {msg.param_index} out of range 0..{len(self._names) - 1}",
                )
            return
        name = decode_name(msg.param_id)
        if name in self.table:
            self._send(param_value_message(self.table, name), peer)
        else:
            self._refuse(peer, self._unknown(name))

    def _set(self, peer: Peer, msg: Message) -> None:
        name = decode_name(msg.param_id)
        if name not in self.table:
            self._refuse(peer, self._unknown(name))
            return
        old = self.table.get(name)
        try:
            value = self.table.spec(name).check(float(msg.param_value))
            if self._validate is not None:
                self._validate(name, value)
            stored = self.table.set(name, value)
        except ParamError as exc:
            self._refuse(peer, str(exc))
            self._send(param_value_message(self.table, name), peer)
            return
        if stored != old and self._on_change is not None:
            self._on_change(name, stored)
        self._send(param_value_message(self.table, name), None)

    def announce(self, name: str) -> None:
        """Broadcast the current value of ``name`` (after a change made by other means)."""
        self._send(param_value_message(self.table, name), None)

    def tick(self, now: float) -> None:
        budget = self.max_per_tick
        while budget > 0 and self._streams:
            peer, queue = next(iter(self._streams.items()))
            self._send(self._value(queue.popleft()), peer)
            budget -= 1
            if queue:
                self._streams.move_to_end(peer)  # round robin between listing peers
            else:
                del self._streams[peer]

    def forget(self, peer: Peer) -> None:
        self._streams.pop(peer, None)


# -- parameters: client --------------------------------------------------------------------


def _mentions(text: str, name: str) -> bool:
    return re.search(rf"(?<![A-Za-z0-9_]){re.escape(name)}(?![A-Za-z0-9_])", text) is not None


class ParamOp:
    """A parameter operation in flight; ``error`` says why it failed, if it did."""

    def __init__(self) -> None:
        self.done = False
        self.error: str | None = None
        self.on_done: Callable[[ParamOp], None] | None = None

    def start(self, client: ParamClient, now: float) -> None:
        pass

    def _finish(self, error: str | None = None) -> None:
        if self.done:
            return
        self.done = True
        self.error = error
        if self.on_done is not None:
            self.on_done(self)

    # What ParamClient feeds to each operation.
    def on_value(
        self, client: ParamClient, name: str, value: float, index: int, now: float
    ) -> None:
        pass

    def on_text(self, client: ParamClient, text: str, now: float) -> None:
        pass

    def on_count(self, client: ParamClient, count: int, now: float) -> None:
        pass

    def tick(self, client: ParamClient, now: float) -> None:
        pass


class ParamListOp(ParamOp):
    """Fetch every parameter: PARAM_REQUEST_LIST, then the missing indices one by one.

    Missing indices are requested once the stream has been quiet for ``quiet`` s (or has
    reached its last index), ``in_flight`` at a time, each up to ``tries`` times
    ``timeout`` s apart. ``values`` maps names to values as received.
    """

    def __init__(self, *, tries: int, timeout: float, in_flight: int, quiet: float):
        super().__init__()
        self.tries = tries
        self.timeout = timeout
        self.in_flight = in_flight
        self.quiet = quiet
        self.values: dict[str, float] = {}
        self.count: int | None = None
        self._seen: set[int] = set()
        self._list_tries = 0
        self._list_deadline = 0.0
        self._last_rx = 0.0
        self._waiting: dict[int, tuple[float, int]] = {}  # index -> (deadline, tries)

    def start(self, client: ParamClient, now: float) -> None:
        self._request_list(client, now)

    def _request_list(self, client: ParamClient, now: float) -> None:
        self._list_tries += 1
        self._list_deadline = now + self.timeout
        self._last_rx = now
        client.send_request_list()

    def on_count(self, client: ParamClient, count: int, now: float) -> None:
        if self.count != count:
            # The robot's table changed size (a restart): start the bookkeeping over.
            self.count = count
            self._seen = {i for i in self._seen if i < count}
            self._waiting.clear()

    def on_value(
        self, client: ParamClient, name: str, value: float, index: int, now: float
    ) -> None:
        self.values[name] = value
        self._last_rx = now
        if self.count is not None and 0 <= index < self.count:
            self._seen.add(index)
            self._waiting.pop(index, None)
        if self.count is not None and len(self._seen) >= self.count:
            self._finish()

    def tick(self, client: ParamClient, now: float) -> None:
        if self.done:
            return
        if self.count is None:
            if now >= self._list_deadline:
                if self._list_tries >= self.tries:
                    self._finish(f"no PARAM_VALUE after {self._list_tries} list requests")
                else:
                    self._request_list(client, now)
            return
        if self.count == 0:
            self._finish()
            return
        streaming = (self.count - 1) not in self._seen and now - self._last_rx < self.quiet
        if streaming:
            return
        for index, (deadline, tries) in list(self._waiting.items()):
            if now < deadline:
                continue
            if tries >= self.tries:
                self._finish(f"parameter index {index} not received after {tries} requests")
                return
            self._waiting[index] = (now + self.timeout, tries + 1)
            client.send_request_read(index=index)
        if len(self._waiting) < self.in_flight:
            for index in range(self.count):
                if len(self._waiting) >= self.in_flight:
                    break
                if index not in self._seen and index not in self._waiting:
                    self._waiting[index] = (now + self.timeout, 1)
                    client.send_request_read(index=index)


class ParamGetOp(ParamOp):
    """Read one parameter by name; ``value`` once done without error.

    Done when a PARAM_VALUE of the name arrives. A refusal reason (see the module
    docstring) ends it only if no PARAM_VALUE follows within :data:`REASON_WAIT` s.
    """

    def __init__(self, name: str, *, tries: int, timeout: float):
        super().__init__()
        self.name = name
        self.tries = tries
        self.timeout = timeout
        self.value: float | None = None
        self._attempts = 0
        self._deadline = 0.0
        self._reason: str | None = None

    def start(self, client: ParamClient, now: float) -> None:
        self._send(client, now)

    def _send(self, client: ParamClient, now: float) -> None:
        self._attempts += 1
        self._deadline = now + self.timeout
        client.send_request_read(name=self.name)

    def on_value(
        self, client: ParamClient, name: str, value: float, index: int, now: float
    ) -> None:
        if name == self.name:
            self.value = value
            self._finish()

    def on_text(self, client: ParamClient, text: str, now: float) -> None:
        if _mentions(text, self.name):
            self._reason = text
            self._deadline = min(self._deadline, now + min(REASON_WAIT, self.timeout))

    def tick(self, client: ParamClient, now: float) -> None:
        if self.done or now < self._deadline:
            return
        if self._reason is not None:
            self._finish(self._reason)  # no PARAM_VALUE came after it: an unknown name
        elif self._attempts >= self.tries:
            self._finish(f"{self.name}: no PARAM_VALUE after {self._attempts} requests")
        else:
            self._send(client, now)


class ParamSetOp(ParamOp):
    """Set one parameter and verify the echo; ``value`` is the value the robot holds.

    Done when a PARAM_VALUE of the name carries the float32 of the requested value,
    whatever texts came. A refusal reason (see the module docstring) ends it when an
    echo carries another value, or when no PARAM_VALUE follows the reason within
    :data:`REASON_WAIT` s. A different echo without a reason (it may be stale, or the
    reason was lost) leads to a resend after ``timeout`` s, up to ``tries`` sends.
    """

    def __init__(self, name: str, value: float, *, tries: int, timeout: float):
        super().__init__()
        self.name = name
        self.requested = value
        self.expected = float32(value)
        self.tries = tries
        self.timeout = timeout
        self.value: float | None = None
        self._attempts = 0
        self._deadline = 0.0
        self._reason: str | None = None

    def start(self, client: ParamClient, now: float) -> None:
        self._send(client, now)

    def _send(self, client: ParamClient, now: float) -> None:
        self._attempts += 1
        self._deadline = now + self.timeout
        client.send_set(self.name, self.requested)

    def on_value(
        self, client: ParamClient, name: str, value: float, index: int, now: float
    ) -> None:
        if name != self.name:
            return
        self.value = value
        if same_float32(value, self.expected):
            self._finish()
        elif self._reason is not None:
            self._finish(self._reason)  # refused: the robot kept another value

    def on_text(self, client: ParamClient, text: str, now: float) -> None:
        if _mentions(text, self.name):
            # Not yet a refusal: the echo that follows may carry the requested value.
            self._reason = text
            self._deadline = min(self._deadline, now + min(REASON_WAIT, self.timeout))

    def tick(self, client: ParamClient, now: float) -> None:
        if self.done or now < self._deadline:
            return
        if self._reason is not None:
            self._finish(self._reason)  # no PARAM_VALUE came after it: an unknown name
        elif self._attempts < self.tries:
            self._send(client, now)
        elif self.value is not None:
            self._finish(
                f"{self.name}: the robot holds {self.value:g}, not {self.expected:g},"
                f" after {self._attempts} tries"
            )
        else:
            self._finish(f"{self.name}: no PARAM_VALUE after {self._attempts} tries")


class ParamClient:
    """The ground station's side of the parameter protocol (sans-I/O).

    ``start_list``, ``start_get`` and ``start_set`` return operations that complete
    through :meth:`on_message` and :meth:`tick`. ``values`` caches every PARAM_VALUE seen
    from the target. Only STATUSTEXTs of severity WARNING or more serious reach the
    operations as possible refusal reasons.
    """

    def __init__(
        self,
        send: Send,
        clock: Clock = time.monotonic,
        *,
        target_system: int = ROBOT_SYSID,
        target_component: int = ROBOT_COMPID,
    ):
        self._send = send
        self._clock = clock
        self.target_system = target_system
        self.target_component = target_component
        self.values: dict[str, float] = {}
        self.count: int | None = None
        self._ops: list[ParamOp] = []
        self._assembler = StatustextAssembler()

    # -- requests, used by the operations -----------------------------------------------------

    def send_request_list(self) -> None:
        self._send(ParamRequestList(self.target_system, self.target_component), None)

    def send_request_read(self, *, name: str = "", index: int = -1) -> None:
        raw = encode_name(name) if index < 0 else b""
        self._send(ParamRequestRead(self.target_system, self.target_component, raw, index), None)

    def send_set(self, name: str, value: float) -> None:
        self._send(
            ParamSet(
                self.target_system,
                self.target_component,
                encode_name(name),
                float32(value),
                MAV_PARAM_TYPE_REAL32,
            ),
            None,
        )

    # -- operations ------------------------------------------------------------------------

    def _begin(self, op: ParamOp, on_done: Callable[[ParamOp], None] | None) -> None:
        op.on_done = on_done
        self._ops.append(op)
        op.start(self, self._clock())

    def start_list(
        self,
        *,
        tries: int = 10,
        timeout: float = 0.5,
        in_flight: int = 10,
        quiet: float = 0.3,
        on_done: Callable[[ParamOp], None] | None = None,
    ) -> ParamListOp:
        op = ParamListOp(tries=tries, timeout=timeout, in_flight=in_flight, quiet=quiet)
        self._begin(op, on_done)
        return op

    def start_get(
        self,
        name: str,
        *,
        tries: int = 3,
        timeout: float = 1.0,
        on_done: Callable[[ParamOp], None] | None = None,
    ) -> ParamGetOp:
        encode_name(name)
        op = ParamGetOp(name, tries=tries, timeout=timeout)
        self._begin(op, on_done)
        return op

    def start_set(
        self,
        name: str,
        value: float,
        *,
        tries: int = 3,
        timeout: float = 1.0,
        on_done: Callable[[ParamOp], None] | None = None,
    ) -> ParamSetOp:
        encode_name(name)
        op = ParamSetOp(name, value, tries=tries, timeout=timeout)
        self._begin(op, on_done)
        return op

    def on_message(self, peer: Peer, msg: Message) -> None:
        if msg.get_srcSystem() != self.target_system:
            return
        if isinstance(msg, ParamValue):
            now = self._clock()
            name = decode_name(msg.param_id)
            value = float(msg.param_value)
            self.values[name] = value
            count = int(msg.param_count)
            self.count = count
            for op in list(self._ops):
                op.on_count(self, count, now)
                op.on_value(self, name, value, int(msg.param_index), now)
            self._prune()
        elif isinstance(msg, Statustext):
            text = self._assembler.feed(msg)
            # MAV_SEVERITY counts down: EMERGENCY is 0, DEBUG 7.
            if text is None or int(msg.severity) > Severity.WARNING:
                return
            now = self._clock()
            for op in list(self._ops):
                op.on_text(self, text, now)
            self._prune()

    def tick(self, now: float) -> None:
        for op in list(self._ops):
            op.tick(self, now)
        self._prune()

    def _prune(self) -> None:
        self._ops = [op for op in self._ops if not op.done]

    def cancel_all(self) -> None:
        for op in self._ops:
            op._finish("cancelled")
        self._ops = []
