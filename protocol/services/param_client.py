"""The parameter protocol, ground-station side: the list fetched whole, reads, and sets
verified against the echo.

Each operation ends after its ``tries`` (per index, for a list) or at its ``deadline`` (s
from the start), whichever comes first; either may be left open (None). A deadline is
what a user means ("list the parameters within 30 s"), and on a lossy link a retry count
is what fails: at 40 % loss each way ten requests of one index all fail one time in
90, and a 61-parameter list, which misses some 25 indices on its first pass, then fails
about one time in four.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from typing import Final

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
    Statustext,
)
from protocol.services.common import Send
from protocol.services.fields import decode_name, encode_name, float32, same_float32
from protocol.services.statustext import StatustextAssembler

#: How long (s) the parameter client waits after a refusal reason for the PARAM_VALUE
#: that may still prove the operation good; the server sends both back to back.
REASON_WAIT: Final = 0.25


def _mentions(text: str, name: str) -> bool:
    return re.search(rf"(?<![A-Za-z0-9_]){re.escape(name)}(?![A-Za-z0-9_])", text) is not None


class ParamOp:
    """A parameter operation in flight; ``error`` says why it failed, if it did."""

    def __init__(self, deadline: float | None = None) -> None:
        self.done = False
        self.error: str | None = None
        self.on_done: Callable[[ParamOp], None] | None = None
        self.limit = deadline
        #: Clock s at which the operation gives up (inf without a deadline).
        self.give_up_at = math.inf

    def start(self, client: ParamClient, now: float) -> None:
        pass

    def expired(self) -> str:
        """Why the operation failed when its deadline passed."""
        return f"not done within {self.limit:g} s"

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
    reached its last index), ``in_flight`` at a time, each up to ``tries`` times (None:
    until the deadline) ``timeout`` s apart. ``values`` maps names to values as received.
    """

    def __init__(
        self,
        *,
        tries: int | None,
        timeout: float,
        in_flight: int,
        quiet: float,
        deadline: float | None = None,
    ):
        super().__init__(deadline)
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
                if self.tries is not None and self._list_tries >= self.tries:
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
            if self.tries is not None and tries >= self.tries:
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

    def expired(self) -> str:
        if self.count is None:
            return f"no PARAM_VALUE within {self.limit:g} s ({self._list_tries} list requests)"
        return f"{len(self._seen)} of {self.count} received within {self.limit:g} s"


class ParamGetOp(ParamOp):
    """Read one parameter by name; ``value`` once done without error.

    Done when a PARAM_VALUE of the name arrives. A refusal reason (see
    :mod:`protocol.services`) ends it only if no PARAM_VALUE follows within
    :data:`REASON_WAIT` s.
    """

    def __init__(
        self, name: str, *, tries: int | None, timeout: float, deadline: float | None = None
    ):
        super().__init__(deadline)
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

    def expired(self) -> str:
        if self._reason is not None:
            return self._reason
        return f"{self.name}: no PARAM_VALUE within {self.limit:g} s ({self._attempts} requests)"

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
        elif self.tries is not None and self._attempts >= self.tries:
            self._finish(f"{self.name}: no PARAM_VALUE after {self._attempts} requests")
        else:
            self._send(client, now)


class ParamSetOp(ParamOp):
    """Set one parameter and verify the echo; ``value`` is the value the robot holds.

    Done when a PARAM_VALUE of the name carries the float32 of the requested value,
    whatever texts came. A refusal reason (see :mod:`protocol.services`) ends it when an
    echo carries another value, or when no PARAM_VALUE follows the reason within
    :data:`REASON_WAIT` s. A different echo without a reason (it may be stale, or the
    reason was lost) leads to a resend after ``timeout`` s, up to ``tries`` sends (None:
    until the deadline). Sending the same value again is harmless: a resend whose first
    try took effect only echoes it again.
    """

    def __init__(
        self,
        name: str,
        value: float,
        *,
        tries: int | None,
        timeout: float,
        deadline: float | None = None,
    ):
        super().__init__(deadline)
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
        elif self.tries is None or self._attempts < self.tries:
            self._send(client, now)
        else:
            self._finish(self._failure(""))

    def _failure(self, within: str) -> str:
        if self.value is not None:
            return (
                f"{self.name}: the robot holds {self.value:g}, not {self.expected:g},"
                f" after {self._attempts} tries{within}"
            )
        return f"{self.name}: no PARAM_VALUE after {self._attempts} tries{within}"

    def expired(self) -> str:
        if self._reason is not None:
            return self._reason
        return self._failure(f" in {self.limit:g} s")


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
        *,
        target_system: int = ROBOT_SYSID,
        target_component: int = ROBOT_COMPID,
    ):
        self._send = send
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

    def _begin(self, op: ParamOp, on_done: Callable[[ParamOp], None] | None, now: float) -> None:
        op.on_done = on_done
        self._ops.append(op)
        if op.limit is not None:
            op.give_up_at = now + op.limit
        op.start(self, now)

    def start_list(
        self,
        *,
        now: float,
        tries: int | None = 10,
        timeout: float = 0.5,
        in_flight: int = 10,
        quiet: float = 0.3,
        deadline: float | None = None,
        on_done: Callable[[ParamOp], None] | None = None,
    ) -> ParamListOp:
        """Fetch the whole list from clock time ``now`` (s); each index re-requested up
        to ``tries`` times, ``timeout`` s apart, and the whole given up after
        ``deadline`` s (None: no limit of that kind)."""
        _needs_a_limit(tries, deadline)
        op = ParamListOp(
            tries=tries, timeout=timeout, in_flight=in_flight, quiet=quiet, deadline=deadline
        )
        self._begin(op, on_done, now)
        return op

    def start_get(
        self,
        name: str,
        *,
        now: float,
        tries: int | None = 3,
        timeout: float = 1.0,
        deadline: float | None = None,
        on_done: Callable[[ParamOp], None] | None = None,
    ) -> ParamGetOp:
        """Read ``name`` from clock time ``now`` (s), requested every ``timeout`` s up
        to ``tries`` times and within ``deadline`` s."""
        encode_name(name)
        _needs_a_limit(tries, deadline)
        op = ParamGetOp(name, tries=tries, timeout=timeout, deadline=deadline)
        self._begin(op, on_done, now)
        return op

    def start_set(
        self,
        name: str,
        value: float,
        *,
        now: float,
        tries: int | None = 3,
        timeout: float = 1.0,
        deadline: float | None = None,
        on_done: Callable[[ParamOp], None] | None = None,
    ) -> ParamSetOp:
        """Set ``name`` from clock time ``now`` (s) and verify the echo, sent every
        ``timeout`` s up to ``tries`` times and within ``deadline`` s."""
        encode_name(name)
        _needs_a_limit(tries, deadline)
        op = ParamSetOp(name, value, tries=tries, timeout=timeout, deadline=deadline)
        self._begin(op, on_done, now)
        return op

    def on_message(self, peer: Peer, msg: Message, now: float) -> None:
        """Take in ``msg`` from ``peer``, received at clock time ``now`` (s)."""
        if msg.get_srcSystem() != self.target_system:
            return
        if isinstance(msg, ParamValue):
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
            for op in list(self._ops):
                op.on_text(self, text, now)
            self._prune()

    def tick(self, now: float) -> None:
        for op in list(self._ops):
            if now >= op.give_up_at:
                op._finish(op.expired())
            else:
                op.tick(self, now)
        self._prune()

    def _prune(self) -> None:
        self._ops = [op for op in self._ops if not op.done]

    def cancel_all(self) -> None:
        for op in self._ops:
            op._finish("cancelled")
        self._ops = []


def _needs_a_limit(tries: int | None, deadline: float | None) -> None:
    if tries is None and deadline is None:
        raise ValueError("a parameter operation needs a number of tries, a deadline, or both")
