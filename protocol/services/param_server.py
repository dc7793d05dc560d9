"""The parameter protocol, robot side: a :class:`~protocol.params.ParamTable` listed,
read and set over MAVLink.
"""

from __future__ import annotations

import difflib
from collections import OrderedDict, deque
from collections.abc import Callable

from protocol.errors import ParamError
from protocol.links import Peer
from protocol.messages import (
    MAV_PARAM_TYPE_REAL32,
    ROBOT_COMPID,
    ROBOT_SYSID,
    Message,
    ParamRequestList,
    ParamRequestRead,
    ParamSet,
    ParamValue,
    Severity,
)
from protocol.params import ParamTable
from protocol.services.common import Send, _targets_us
from protocol.services.fields import decode_name, encode_name
from protocol.services.statustext import StatustextIds, statustext_messages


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
    ``on_change(name, value)`` if it changed, and broadcast. Refusals: see
    :mod:`protocol.services`.
    """

    def __init__(
        self,
        table: ParamTable,
        send: Send,
        on_change: Callable[[str, float], None] | None = None,
        validate: Callable[[str, float], None] | None = None,
        *,
        system_id: int = ROBOT_SYSID,
        component_id: int = ROBOT_COMPID,
        max_per_tick: int = 8,
        severity: int = Severity.WARNING,
        text_ids: StatustextIds | None = None,
    ):
        self.table = table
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

    def on_message(self, peer: Peer, msg: Message, now: float) -> None:
        """Take in ``msg`` from ``peer`` (``now``, clock s: pacing is per tick)."""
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
