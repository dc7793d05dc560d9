"""The mission protocol, vehicle side: missions and fences uploaded, stored, read back,
cleared, and the mission's progress reported.

Upload: a ground station's MISSION_COUNT opens a transfer; the server asks for each item
in turn with MISSION_REQUEST_INT, asking again every ``request_timeout`` s until it
comes (the receiver's job), and ends with MISSION_ACK. The list received replaces the
stored one only once it is whole and ``validate`` took it: a transfer cut short (no item
for ``transfer_timeout`` s, answered MAV_MISSION_OPERATION_CANCELLED) or refused leaves
the stored list as it was. A refusal's reason travels as STATUSTEXT just before the
MISSION_ACK, whose type says what kind of refusal (MAV_MISSION_UNSUPPORTED for a
command, MAV_MISSION_UNSUPPORTED_FRAME, MAV_MISSION_DENIED, ...). The last item sent
again after the end (its MISSION_ACK was lost) is answered with the same MISSION_ACK.

Download: MISSION_REQUEST_LIST is answered with MISSION_COUNT, each MISSION_REQUEST_INT
with MISSION_ITEM_INT, each MISSION_REQUEST (the deprecated float form, which older
MAVProxy sends) with MISSION_ITEM. It keeps no state: the ground station, the
receiver, asks again for what it missed.

mission_type 0 (the mission) and 1 (the fence) are carried by the same exchange, each
stored apart; rally points (2) are read back as an empty list and refused on upload.
MISSION_CLEAR_ALL empties a list (MAV_MISSION_TYPE_ALL: both). MISSION_SET_CURRENT
chooses the mission's current item; MISSION_CURRENT goes out every
``current_period`` s and on every change, MISSION_ITEM_REACHED when the vehicle says so
(:meth:`MissionServer.reached`). Items are numbered as PX4 numbers them: the first is
0, there is no home item.

Each stored list has an opaque id (:func:`~protocol.services.mission_items.plan_id`, a
CRC32 of its items; 0 when empty), MAVLink's plan identities: MISSION_CURRENT carries the
mission's and the fence's (mission_id, fence_id; rally_points_id 0, none kept), the
MISSION_ACK of an accepted upload the new list's (opaque_id), the MISSION_COUNT of a
download the list's. A ground station that keeps the id of what it downloaded sees any
change of a list, not only a change of its count.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Final

from protocol.errors import MissionError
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
    MissionItemReached,
    MissionRequest,
    MissionRequestInt,
    MissionRequestList,
    MissionSetCurrent,
    Severity,
    dialect,
)
from protocol.services.common import Send, _targets_us
from protocol.services.mission_items import (
    MAV_MISSION_ACCEPTED,
    MAV_MISSION_TYPE_ALL,
    MAV_MISSION_TYPE_FENCE,
    MAV_MISSION_TYPE_MISSION,
    MissionItem,
    item_float_message,
    item_int_message,
    item_of,
    mission_type_name,
    plan_id,
)
from protocol.services.statustext import StatustextIds, statustext_messages

MAV_MISSION_DENIED: Final = dialect.MAV_MISSION_DENIED
MAV_MISSION_ERROR: Final = dialect.MAV_MISSION_ERROR
MAV_MISSION_UNSUPPORTED: Final = dialect.MAV_MISSION_UNSUPPORTED
MAV_MISSION_NO_SPACE: Final = dialect.MAV_MISSION_NO_SPACE
MAV_MISSION_INVALID_SEQUENCE: Final = dialect.MAV_MISSION_INVALID_SEQUENCE
MAV_MISSION_OPERATION_CANCELLED: Final = dialect.MAV_MISSION_OPERATION_CANCELLED
MISSION_STATE_NO_MISSION: Final = dialect.MISSION_STATE_NO_MISSION
MISSION_STATE_NOT_STARTED: Final = dialect.MISSION_STATE_NOT_STARTED

#: ``validate(mission_type, items)``: raises :class:`MissionRefused` to refuse a list.
Validate = Callable[[int, list[MissionItem]], None]
#: ``status()``: MISSION_CURRENT's (mission_state, mission_mode), from the vehicle.
MissionStatus = Callable[[], tuple[int, int]]


class MissionRefused(MissionError):
    """A list refused by the vehicle: ``result`` (MAV_MISSION_RESULT) and why."""

    def __init__(self, result: int, reason: str):
        super().__init__(reason, int(result))
        self.result = int(result)
        self.reason = reason


@dataclass
class _Upload:
    peer: Peer
    system: int
    component: int
    mission_type: int
    count: int
    items: list[MissionItem] = field(default_factory=list)
    last_rx: float = 0.0
    requested_at: float = 0.0


@dataclass
class _Ended:
    """How an upload ended, to answer the last item again if its MISSION_ACK was lost."""

    count: int
    result: int
    reason: str
    at: float
    opaque_id: int = 0


class MissionServer:
    """Serves the vehicle's mission and fence over the mission protocol (sans-I/O).

    ``lists`` holds the stored lists by mission_type. ``validate`` refuses an upload
    (raising :class:`MissionRefused`); ``on_change(mission_type)`` is told once a list
    changed (uploaded or cleared), ``on_current(seq)`` once a ground station chose the
    current item. ``status`` gives MISSION_CURRENT's state and mode (default: no
    mission, or not started).
    """

    def __init__(
        self,
        send: Send,
        *,
        validate: Validate | None = None,
        on_change: Callable[[int], None] | None = None,
        on_current: Callable[[int], None] | None = None,
        status: MissionStatus | None = None,
        system_id: int = ROBOT_SYSID,
        component_id: int = ROBOT_COMPID,
        capacity: int = 1000,
        request_timeout: float = 0.25,
        transfer_timeout: float = 5.0,
        current_period: float = 1.0,
        severity: int = Severity.WARNING,
        text_ids: StatustextIds | None = None,
    ):
        self._send = send
        self._validate = validate
        self._on_change = on_change
        self._on_current = on_current
        self._status = status
        self.system_id = system_id
        self.component_id = component_id
        self.capacity = capacity
        self.request_timeout = request_timeout
        self.transfer_timeout = transfer_timeout
        self.current_period = current_period
        self.severity = severity
        self._text_ids = text_ids or StatustextIds()
        self.lists: dict[int, list[MissionItem]] = {
            MAV_MISSION_TYPE_MISSION: [],
            MAV_MISSION_TYPE_FENCE: [],
        }
        #: The mission's current item (its seq).
        self.current = 0
        self._upload: _Upload | None = None
        self._ended: dict[tuple[Peer, int], _Ended] = {}
        self._current_due = 0.0
        self._ids: dict[int, tuple[list[MissionItem], int, int]] = {}

    # -- what the vehicle reads and says ---------------------------------------------------

    @property
    def mission(self) -> list[MissionItem]:
        return self.lists[MAV_MISSION_TYPE_MISSION]

    @property
    def fence(self) -> list[MissionItem]:
        return self.lists[MAV_MISSION_TYPE_FENCE]

    @property
    def uploading(self) -> int | None:
        """The mission_type of the upload in progress, if one is."""
        return self._upload.mission_type if self._upload is not None else None

    def plan_id(self, mission_type: int) -> int:
        """The opaque id of the stored list of ``mission_type`` (0: empty or not kept).
        Kept while the list is the same object of the same length: a 1000-item list
        takes some 0.2 ms to sum, on the robot's loop, at every MISSION_CURRENT."""
        items = self.lists.get(int(mission_type))
        if not items:
            return 0
        kept = self._ids.get(int(mission_type))
        if kept is None or kept[0] is not items or kept[1] != len(items):
            kept = (items, len(items), plan_id(items))
            self._ids[int(mission_type)] = kept
        return kept[2]

    def set_current(self, seq: int) -> None:
        """The vehicle moved on to item ``seq``: MISSION_CURRENT goes out now."""
        self.current = int(seq)
        self._current_due = 0.0

    def reached(self, seq: int) -> None:
        """The vehicle reached item ``seq``: MISSION_ITEM_REACHED to every peer."""
        self._send(MissionItemReached(int(seq)), None)

    def current_message(self) -> Message:
        state, mode = self._status() if self._status is not None else self._default_status()
        total = len(self.mission)
        return MissionCurrent(
            min(self.current, max(total - 1, 0)),
            total,
            state,
            mode,
            self.plan_id(MAV_MISSION_TYPE_MISSION),
            self.plan_id(MAV_MISSION_TYPE_FENCE),
            0,
        )

    def _default_status(self) -> tuple[int, int]:
        state = MISSION_STATE_NOT_STARTED if self.mission else MISSION_STATE_NO_MISSION
        return state, 0

    # -- receiving -------------------------------------------------------------------------

    def on_message(self, peer: Peer, msg: Message, now: float) -> None:
        """Take in ``msg`` from ``peer``, received at clock time ``now`` (s)."""
        if isinstance(msg, MissionCurrent | MissionItemReached):
            return
        if not isinstance(
            msg,
            MissionCount
            | MissionItemInt
            | MissionItemFloat
            | MissionRequestList
            | MissionRequestInt
            | MissionRequest
            | MissionClearAll
            | MissionSetCurrent,
        ):
            return
        if not _targets_us(msg, self.system_id, self.component_id):
            return
        if isinstance(msg, MissionCount):
            self._begin_upload(peer, msg, now)
        elif isinstance(msg, MissionItemInt | MissionItemFloat):
            self._item(peer, msg, now)
        elif isinstance(msg, MissionRequestList):
            self._send(
                MissionCount(
                    msg.get_srcSystem(),
                    msg.get_srcComponent(),
                    len(self.lists.get(int(msg.mission_type), [])),
                    int(msg.mission_type),
                    self.plan_id(int(msg.mission_type)),
                ),
                peer,
            )
        elif isinstance(msg, MissionRequestInt | MissionRequest):
            self._serve_item(peer, msg)
        elif isinstance(msg, MissionClearAll):
            self._clear(peer, msg)
        elif isinstance(msg, MissionSetCurrent):
            self._choose_current(peer, msg)

    def _ack(
        self,
        peer: Peer,
        system: int,
        component: int,
        mission_type: int,
        result: int,
        opaque_id: int = 0,
    ) -> None:
        self._send(
            MissionAck(system, component, int(result), int(mission_type), int(opaque_id)), peer
        )

    def _refuse(
        self, peer: Peer, system: int, component: int, mission_type: int, result: int, reason: str
    ) -> None:
        for text in statustext_messages(reason, self.severity, ids=self._text_ids):
            self._send(text, peer)
        self._ack(peer, system, component, mission_type, result)

    def _begin_upload(self, peer: Peer, msg: Message, now: float) -> None:
        system, component = msg.get_srcSystem(), msg.get_srcComponent()
        mission_type, count = int(msg.mission_type), int(msg.count)
        busy = self._upload
        if busy is not None and busy.peer != peer:
            self._refuse(
                peer,
                system,
                component,
                mission_type,
                MAV_MISSION_DENIED,
                f"{mission_type_name(mission_type)} upload refused: another ground station"
                f" is uploading the {mission_type_name(busy.mission_type)}",
            )
            return
        self._ended.pop((peer, mission_type), None)
        if mission_type not in self.lists:
            self._upload = None
            self._refuse(
                peer,
                system,
                component,
                mission_type,
                MAV_MISSION_UNSUPPORTED,
                f"{mission_type_name(mission_type)}: the robot keeps only a mission and a fence",
            )
            return
        if count > self.capacity:
            self._upload = None
            self._refuse(
                peer,
                system,
                component,
                mission_type,
                MAV_MISSION_NO_SPACE,
                f"{mission_type_name(mission_type)} of {count} items: the robot holds at most"
                f" {self.capacity}",
            )
            return
        if (
            busy is not None
            and busy.mission_type == mission_type
            and busy.count == count
            and not busy.items
        ):
            # The same MISSION_COUNT again (our first request was lost): ask again.
            busy.last_rx = now
            self._request(busy, now)
            return
        upload = _Upload(peer, system, component, mission_type, count, last_rx=now)
        self._upload = upload
        if count == 0:
            self._finish(upload, now)
        else:
            self._request(upload, now)

    def _request(self, upload: _Upload, now: float) -> None:
        upload.requested_at = now
        self._send(
            MissionRequestInt(
                upload.system, upload.component, len(upload.items), upload.mission_type
            ),
            upload.peer,
        )

    def _item(self, peer: Peer, msg: Message, now: float) -> None:
        mission_type, seq = int(msg.mission_type), int(msg.seq)
        upload = self._upload
        if upload is None or upload.peer != peer or upload.mission_type != mission_type:
            ended = self._ended.get((peer, mission_type))
            if ended is not None and seq == ended.count - 1:
                self._answer(peer, msg.get_srcSystem(), msg.get_srcComponent(), mission_type, ended)
            return
        upload.last_rx = now
        if seq == len(upload.items):
            upload.items.append(item_of(msg))
            if len(upload.items) == upload.count:
                self._finish(upload, now)
                return
        # The next one (or, for an item out of turn, the one still missing).
        self._request(upload, now)

    def _finish(self, upload: _Upload, now: float) -> None:
        self._upload = None
        result, reason = MAV_MISSION_ACCEPTED, ""
        try:
            if self._validate is not None:
                self._validate(upload.mission_type, list(upload.items))
        except MissionRefused as exc:
            result, reason = exc.result, exc.reason
        if result == MAV_MISSION_ACCEPTED:
            self.lists[upload.mission_type] = list(upload.items)
            if upload.mission_type == MAV_MISSION_TYPE_MISSION:
                self.current = 0
                self._current_due = 0.0
            if self._on_change is not None:
                self._on_change(upload.mission_type)
        accepted = result == MAV_MISSION_ACCEPTED
        ended = _Ended(
            upload.count, result, reason, now, self.plan_id(upload.mission_type) if accepted else 0
        )
        self._ended[(upload.peer, upload.mission_type)] = ended
        self._answer(upload.peer, upload.system, upload.component, upload.mission_type, ended)

    def _answer(
        self, peer: Peer, system: int, component: int, mission_type: int, ended: _Ended
    ) -> None:
        if ended.reason:
            self._refuse(peer, system, component, mission_type, ended.result, ended.reason)
        else:
            self._ack(peer, system, component, mission_type, ended.result, ended.opaque_id)

    def _serve_item(self, peer: Peer, msg: Message) -> None:
        mission_type, seq = int(msg.mission_type), int(msg.seq)
        system, component = msg.get_srcSystem(), msg.get_srcComponent()
        items = self.lists.get(mission_type, [])
        if not 0 <= seq < len(items):
            self._ack(peer, system, component, mission_type, MAV_MISSION_INVALID_SEQUENCE)
            return
        make = item_int_message if isinstance(msg, MissionRequestInt) else item_float_message
        current = mission_type == MAV_MISSION_TYPE_MISSION and seq == self.current
        self._send(make(items[seq], seq, mission_type, system, component, current), peer)

    def _clear(self, peer: Peer, msg: Message) -> None:
        mission_type = int(msg.mission_type)
        system, component = msg.get_srcSystem(), msg.get_srcComponent()
        if mission_type == MAV_MISSION_TYPE_ALL:
            cleared = list(self.lists)
        elif mission_type in self.lists:
            cleared = [mission_type]
        else:
            # Nothing of that kind is kept, so there is nothing to clear.
            self._ack(peer, system, component, mission_type, MAV_MISSION_ACCEPTED)
            return
        if self._upload is not None and self._upload.mission_type in cleared:
            self._upload = None
        for kind in cleared:
            changed = bool(self.lists[kind])
            self.lists[kind] = []
            if kind == MAV_MISSION_TYPE_MISSION:
                self.current = 0
                self._current_due = 0.0
            if changed and self._on_change is not None:
                self._on_change(kind)
        self._ack(peer, system, component, mission_type, MAV_MISSION_ACCEPTED)

    def _choose_current(self, peer: Peer, msg: Message) -> None:
        seq = int(msg.seq)
        if not 0 <= seq < len(self.mission):
            reason = f"MISSION_SET_CURRENT {seq}: the mission has {len(self.mission)} items" + (
                f" (0..{len(self.mission) - 1})" if self.mission else ""
            )
            for text in statustext_messages(reason, self.severity, ids=self._text_ids):
                self._send(text, peer)
            # MISSION_CURRENT tells the requester the item did not change.
            self._send(self.current_message(), peer)
            return
        self.set_current(seq)
        if self._on_current is not None:
            self._on_current(seq)

    # -- ticking ---------------------------------------------------------------------------

    def tick(self, now: float) -> None:
        upload = self._upload
        if upload is not None:
            if now - upload.last_rx >= self.transfer_timeout:
                self._upload = None
                self._refuse(
                    upload.peer,
                    upload.system,
                    upload.component,
                    upload.mission_type,
                    MAV_MISSION_OPERATION_CANCELLED,
                    f"{mission_type_name(upload.mission_type)} upload cut short:"
                    f" {len(upload.items)} of {upload.count} items in, none for"
                    f" {self.transfer_timeout:g} s; the previous one is kept",
                )
            elif now - upload.requested_at >= self.request_timeout:
                self._request(upload, now)
        if now >= self._current_due:
            self._current_due = now + self.current_period
            self._send(self.current_message(), None)
        stale = [k for k, e in self._ended.items() if now - e.at > self.transfer_timeout]
        for key in stale:
            del self._ended[key]

    def forget(self, peer: Peer) -> None:
        if self._upload is not None and self._upload.peer == peer:
            self._upload = None
