"""The mission protocol, ground-station side: lists uploaded and read back, cleared, and
the current item chosen.

The receiver of a list times out and asks again; the sender answers what it is asked.
So an upload sends MISSION_COUNT (again every ``timeout`` s until the vehicle's first
MISSION_REQUEST_INT comes), then answers each request; it sends its last item again
every ``timeout`` s until the MISSION_ACK comes, in case that was lost. A download asks
with MISSION_REQUEST_LIST (again until MISSION_COUNT comes), then asks for each item
with MISSION_REQUEST_INT, again every ``timeout`` s until it comes, and ends with
MISSION_ACK. Every operation also ends at its ``deadline`` (s from its start), and
sooner, after ``answer_within`` s, if the vehicle has not answered its first message:
nobody there is told in seconds, not after a deadline sized for a long list.

The vehicle's opaque id of a list (MAVLink's plan identities; 0 from a vehicle without
them) is kept by the operation that learnt it: an accepted upload's from its MISSION_ACK,
a download's from its MISSION_COUNT (:attr:`MissionOp.opaque_id`).

A refusal's reason is the last STATUSTEXT of severity WARNING or more serious from the
vehicle since the operation began, as the vehicle sends it just before its MISSION_ACK.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Final, NamedTuple

from protocol.links import Peer
from protocol.messages import (
    ROBOT_COMPID,
    ROBOT_SYSID,
    Message,
    MissionAck,
    MissionClearAll,
    MissionCount,
    MissionCurrent,
    MissionItemFloat,
    MissionItemInt,
    MissionRequest,
    MissionRequestInt,
    MissionRequestList,
    MissionSetCurrent,
    Severity,
    Statustext,
    dialect,
)
from protocol.services.common import Send
from protocol.services.mission_items import (
    MAV_MISSION_ACCEPTED,
    MAV_MISSION_TYPE_ALL,
    MissionItem,
    item_float_message,
    item_int_message,
    item_of,
    mission_type_name,
    result_name,
)
from protocol.services.statustext import StatustextAssembler

MAV_MISSION_INVALID_SEQUENCE: Final = dialect.MAV_MISSION_INVALID_SEQUENCE


class MissionOp:
    """A mission operation in flight; ``error`` says why it failed, ``result`` the
    vehicle's MAV_MISSION_RESULT if it answered one."""

    def __init__(self, mission_type: int, timeout: float, deadline: float | None) -> None:
        #: Whether the vehicle has answered (its first request, its count, its ACK).
        self.answered = False
        self.answer_by = math.inf
        self.mission_type = int(mission_type)
        self.timeout = timeout
        self.limit = deadline
        self.done = False
        self.error: str | None = None
        self.result: int | None = None
        #: The vehicle's opaque id of the list uploaded or read back (0: none given).
        self.opaque_id = 0
        self.on_done: Callable[[MissionOp], None] | None = None
        self.give_up_at = math.inf
        self._resend_at = 0.0
        self._reason: str | None = None

    @property
    def what(self) -> str:
        return mission_type_name(self.mission_type)

    def _finish(self, error: str | None = None) -> None:
        if self.done:
            return
        self.done = True
        self.error = error
        if self.on_done is not None:
            self.on_done(self)

    def _refused(self, verb: str, result: int) -> None:
        self.result = int(result)
        reason = f": {self._reason}" if self._reason else ""
        self._finish(f"{self.what} {verb} refused ({result_name(result)}){reason}")

    def expired(self) -> str:
        return f"{self.what}: not done within {self.limit:g} s"

    def unanswered(self, within: float) -> str:
        return f"{self.what}: no answer within {within:g} s"

    def start(self, client: MissionClient, now: float) -> None:
        pass

    def on_message(self, client: MissionClient, msg: Message, now: float) -> None:
        pass

    def on_text(self, text: str) -> None:
        self._reason = text

    def tick(self, client: MissionClient, now: float) -> None:
        pass


class MissionUploadOp(MissionOp):
    """Upload ``items`` as the list of ``mission_type``; done at the vehicle's ACCEPTED."""

    def __init__(
        self,
        items: Sequence[MissionItem],
        mission_type: int,
        timeout: float,
        deadline: float | None,
    ):
        super().__init__(mission_type, timeout, deadline)
        self.items = list(items)
        self._requested = False
        self._last_sent: int | None = None
        self._last_form: type | None = None
        #: Items sent, counting each answer to a request (resends included).
        self.sent = 0

    def start(self, client: MissionClient, now: float) -> None:
        self._count(client, now)

    def _count(self, client: MissionClient, now: float) -> None:
        self._resend_at = now + self.timeout
        client.send(
            MissionCount(
                client.target_system, client.target_component, len(self.items), self.mission_type
            )
        )

    def _item(self, client: MissionClient, seq: int, form: type, now: float) -> None:
        make = item_int_message if form is MissionRequestInt else item_float_message
        client.send(
            make(
                self.items[seq],
                seq,
                self.mission_type,
                client.target_system,
                client.target_component,
            )
        )
        self.sent += 1
        self._last_sent, self._last_form = seq, form
        self._resend_at = now + self.timeout

    def on_message(self, client: MissionClient, msg: Message, now: float) -> None:
        if isinstance(msg, MissionRequestInt | MissionRequest):
            if int(msg.mission_type) != self.mission_type:
                return
            seq = int(msg.seq)
            if 0 <= seq < len(self.items):
                self._requested = self.answered = True
                self._item(client, seq, type(msg), now)
        elif isinstance(msg, MissionAck) and int(msg.mission_type) == self.mission_type:
            if not self._requested and self.items and int(msg.type) == MAV_MISSION_ACCEPTED:
                return  # not ours: the end of an earlier transfer
            self.answered = True
            if int(msg.type) == MAV_MISSION_ACCEPTED:
                self.result = MAV_MISSION_ACCEPTED
                self.opaque_id = int(msg.opaque_id)
                self._finish()
            else:
                self._refused("upload", int(msg.type))

    def tick(self, client: MissionClient, now: float) -> None:
        if self.done or now < self._resend_at:
            return
        if not self._requested:
            self._count(client, now)
        elif self._last_sent == len(self.items) - 1 and self._last_form is not None:
            # The vehicle has had everything; its MISSION_ACK may have been lost.
            self._item(client, self._last_sent, self._last_form, now)
        else:
            self._resend_at = now + self.timeout

    def unanswered(self, within: float) -> str:
        return (
            f"{self.what} upload: no MISSION_REQUEST for the {len(self.items)} items"
            f" within {within:g} s"
        )

    def expired(self) -> str:
        if not self._requested:
            return self.unanswered(self.limit or 0.0)
        return f"{self.what} upload: no MISSION_ACK within {self.limit:g} s"


class MissionList(NamedTuple):
    """A list read back: its items, the one the vehicle marks current (None: none), and
    the vehicle's opaque id of it (0: none given)."""

    items: list[MissionItem]
    current: int | None
    opaque_id: int


class MissionDownloadOp(MissionOp):
    """Read back the list of ``mission_type``; ``items`` once done without error."""

    def __init__(self, mission_type: int, timeout: float, deadline: float | None):
        super().__init__(mission_type, timeout, deadline)
        self.count: int | None = None
        self.items: list[MissionItem] = []
        #: The item the vehicle marked current (None if none was).
        self.current: int | None = None
        self.requests = 0

    def start(self, client: MissionClient, now: float) -> None:
        self._list(client, now)

    def _list(self, client: MissionClient, now: float) -> None:
        self._resend_at = now + self.timeout
        client.send(
            MissionRequestList(client.target_system, client.target_component, self.mission_type)
        )

    def _ask(self, client: MissionClient, now: float) -> None:
        self._resend_at = now + self.timeout
        self.requests += 1
        client.send(
            MissionRequestInt(
                client.target_system, client.target_component, len(self.items), self.mission_type
            )
        )

    def _end(self, client: MissionClient) -> None:
        client.send(
            MissionAck(
                client.target_system,
                client.target_component,
                MAV_MISSION_ACCEPTED,
                self.mission_type,
            )
        )
        self.result = MAV_MISSION_ACCEPTED
        self._finish()

    def on_message(self, client: MissionClient, msg: Message, now: float) -> None:
        if int(getattr(msg, "mission_type", -1)) != self.mission_type:
            return
        if isinstance(msg, MissionCount):
            self.answered = True
            if self.count is None:
                self.count = int(msg.count)
                self.opaque_id = int(msg.opaque_id)
                if self.count == 0:
                    self._end(client)
                else:
                    self._ask(client, now)
        elif isinstance(msg, MissionItemInt | MissionItemFloat) and self.count is not None:
            if int(msg.seq) == len(self.items):
                if msg.current:
                    self.current = len(self.items)
                self.items.append(item_of(msg))
                if len(self.items) == self.count:
                    self._end(client)
                else:
                    self._ask(client, now)
        elif (
            isinstance(msg, MissionAck)
            and self.count is not None
            and int(msg.type) != MAV_MISSION_ACCEPTED
        ):
            self._refused("download", int(msg.type))

    def tick(self, client: MissionClient, now: float) -> None:
        if self.done or now < self._resend_at:
            return
        if self.count is None:
            self._list(client, now)
        else:
            self._ask(client, now)

    def unanswered(self, within: float) -> str:
        return f"{self.what} download: no MISSION_COUNT within {within:g} s"

    def expired(self) -> str:
        if self.count is None:
            return self.unanswered(self.limit or 0.0)
        return (
            f"{self.what} download: {len(self.items)} of {self.count} items within {self.limit:g} s"
        )


class MissionClearOp(MissionOp):
    """Empty the list of ``mission_type`` (MAV_MISSION_TYPE_ALL: every list)."""

    def start(self, client: MissionClient, now: float) -> None:
        self.tick(client, now)

    def on_message(self, client: MissionClient, msg: Message, now: float) -> None:
        if isinstance(msg, MissionAck) and int(msg.mission_type) == self.mission_type:
            self.answered = True
            if int(msg.type) == MAV_MISSION_ACCEPTED:
                self.result = MAV_MISSION_ACCEPTED
                self._finish()
            else:
                self._refused("clear", int(msg.type))

    def tick(self, client: MissionClient, now: float) -> None:
        if self.done or now < self._resend_at:
            return
        self._resend_at = now + self.timeout
        client.send(
            MissionClearAll(client.target_system, client.target_component, self.mission_type)
        )

    @property
    def what(self) -> str:
        if self.mission_type == MAV_MISSION_TYPE_ALL:
            return "mission and fence"
        return super().what

    def expired(self) -> str:
        return f"{self.what} clear: no MISSION_ACK within {self.limit:g} s"


class MissionSetCurrentOp(MissionOp):
    """Make ``seq`` the mission's current item; done when MISSION_CURRENT says so."""

    def __init__(self, seq: int, timeout: float, deadline: float | None):
        super().__init__(0, timeout, deadline)
        self.seq = int(seq)

    def start(self, client: MissionClient, now: float) -> None:
        self.tick(client, now)

    def on_message(self, client: MissionClient, msg: Message, now: float) -> None:
        if isinstance(msg, MissionCurrent):
            self.answered = True
            if int(msg.seq) == self.seq:
                self._finish()

    def on_text(self, text: str) -> None:
        if "MISSION_SET_CURRENT" in text:
            self.result = MAV_MISSION_INVALID_SEQUENCE
            self._finish(text)

    def tick(self, client: MissionClient, now: float) -> None:
        if self.done or now < self._resend_at:
            return
        self._resend_at = now + self.timeout
        client.send(MissionSetCurrent(client.target_system, client.target_component, self.seq))

    def expired(self) -> str:
        return f"mission item {self.seq}: no MISSION_CURRENT with it within {self.limit:g} s"


class MissionClient:
    """The ground station's side of the mission protocol (sans-I/O).

    ``start_upload``, ``start_download``, ``start_clear`` and ``start_set_current``
    return operations that complete through :meth:`on_message` and :meth:`tick`. One
    operation of each mission_type at a time: the protocol's messages do not say which
    transfer they belong to. ``current`` is the latest MISSION_CURRENT from the target.
    """

    def __init__(
        self,
        send: Send,
        *,
        target_system: int = ROBOT_SYSID,
        target_component: int = ROBOT_COMPID,
        answer_within: float | None = None,
    ):
        self._send = send
        #: How long (s) an operation waits for the vehicle's first answer (None: its
        #: whole deadline).
        self.answer_within = answer_within
        self.target_system = target_system
        self.target_component = target_component
        self.current: Message | None = None
        self._ops: list[MissionOp] = []
        self._assembler = StatustextAssembler()

    def send(self, msg: Message) -> None:
        self._send(msg, None)

    def _begin(
        self, op: MissionOp, on_done: Callable[[MissionOp], None] | None, now: float
    ) -> None:
        busy = [o for o in self._ops if o.mission_type == op.mission_type and not o.done]
        if busy:
            raise ValueError(f"a {op.what} operation is already in progress")
        op.on_done = on_done
        if op.limit is not None:
            op.give_up_at = now + op.limit
        if self.answer_within is not None:
            op.answer_by = now + self.answer_within
        self._ops.append(op)
        op.start(self, now)

    def start_upload(
        self,
        items: Sequence[MissionItem],
        mission_type: int,
        *,
        now: float,
        timeout: float = 0.25,
        deadline: float | None = 30.0,
        on_done: Callable[[MissionOp], None] | None = None,
    ) -> MissionUploadOp:
        """Upload ``items`` as the list of ``mission_type``, from clock time ``now`` (s)."""
        op = MissionUploadOp(items, mission_type, timeout, deadline)
        self._begin(op, on_done, now)
        return op

    def start_download(
        self,
        mission_type: int,
        *,
        now: float,
        timeout: float = 0.25,
        deadline: float | None = 30.0,
        on_done: Callable[[MissionOp], None] | None = None,
    ) -> MissionDownloadOp:
        """Read back the list of ``mission_type``, from clock time ``now`` (s)."""
        op = MissionDownloadOp(mission_type, timeout, deadline)
        self._begin(op, on_done, now)
        return op

    def start_clear(
        self,
        mission_type: int,
        *,
        now: float,
        timeout: float = 0.25,
        deadline: float | None = 6.0,
        on_done: Callable[[MissionOp], None] | None = None,
    ) -> MissionClearOp:
        """Empty the list of ``mission_type``, from clock time ``now`` (s)."""
        op = MissionClearOp(mission_type, timeout, deadline)
        self._begin(op, on_done, now)
        return op

    def start_set_current(
        self,
        seq: int,
        *,
        now: float,
        timeout: float = 0.25,
        deadline: float | None = 6.0,
        on_done: Callable[[MissionOp], None] | None = None,
    ) -> MissionSetCurrentOp:
        """Make item ``seq`` the mission's current one, from clock time ``now`` (s)."""
        op = MissionSetCurrentOp(seq, timeout, deadline)
        self._begin(op, on_done, now)
        return op

    def on_message(self, peer: Peer, msg: Message, now: float) -> None:
        """Take in ``msg`` from ``peer``, received at clock time ``now`` (s)."""
        if msg.get_srcSystem() != self.target_system:
            return
        if isinstance(msg, MissionCurrent):
            self.current = msg
        if isinstance(msg, Statustext):
            text = self._assembler.feed(msg)
            # MAV_SEVERITY counts down: EMERGENCY is 0, DEBUG 7.
            if text is None or int(msg.severity) > Severity.WARNING:
                return
            for op in list(self._ops):
                op.on_text(text)
            self._prune()
            return
        for op in list(self._ops):
            op.on_message(self, msg, now)
        self._prune()

    def tick(self, now: float) -> None:
        for op in list(self._ops):
            if now >= op.give_up_at:
                op._finish(op.expired())
            elif not op.answered and now >= op.answer_by:
                op._finish(op.unanswered(self.answer_within or 0.0))
            else:
                op.tick(self, now)
        self._prune()

    def _prune(self) -> None:
        self._ops = [op for op in self._ops if not op.done]

    def cancel_all(self) -> None:
        for op in self._ops:
            op._finish("cancelled")
        self._ops = []
