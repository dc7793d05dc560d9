"""The ground station's connection to a robot: blocking calls over the sans-I/O services.

A :class:`Connection` opens a link, runs one daemon receive thread that polls an
:class:`~protocol.endpoint.Endpoint`, feeds the heartbeat, command, parameter and
mission services, ticks them (that is where retries happen), and fans every decoded message out
to the subscribers. The caller's thread starts operations and waits for them; the
services are guarded by one lock, and sending goes through the endpoint's own lock, so
frames from both threads never interleave.
"""

from __future__ import annotations

import queue
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from types import TracebackType
from typing import Any, Final, NamedTuple, TypeVar

from protocol.endpoint import AcceptUnsigned, Endpoint, PeerStats
from protocol.errors import CommandError, LinkError, MissionError, ParamError
from protocol.links import Link, Peer, open_link
from protocol.messages import (
    GCS_COMPID,
    GCS_SYSID,
    MAV_AUTOPILOT_INVALID,
    MAV_STATE_ACTIVE,
    MAV_TYPE_GCS,
    ROBOT_COMPID,
    ROBOT_SYSID,
    Heartbeat,
    Message,
)
from protocol.services import (
    CommandClient,
    CommandOp,
    CommandOutcome,
    HeartbeatService,
    MissionClient,
    MissionDownloadOp,
    MissionItem,
    MissionList,
    MissionOp,
    OwnStatus,
    ParamClient,
    ParamOp,
)

Clock = Callable[[], float]
_Op = TypeVar("_Op", bound=ParamOp)

#: How long close() waits for the receive thread (s); it wakes every poll interval.
_JOIN_TIMEOUT = 2.0
#: Commands and parameter reads and sets are resent this often (s) until answered, a
#: few round trips of a radio link; a resend costs the robot one reply, never a rerun.
RESEND_S: Final = 0.25
#: ... until this many seconds pass. Under the robot's 10 s within which a resent
#: command is known as a resend and not run again.
ANSWER_DEADLINE_S: Final = 6.0
#: The whole parameter list.
LIST_DEADLINE_S: Final = 30.0
#: A whole mission's upload or download (a hundred items through a lossy radio).
MISSION_DEADLINE_S: Final = 60.0


class Received(NamedTuple):
    """A decoded message with its reception time (Unix seconds) and the peer it came from."""

    time: float
    peer: Peer
    msg: Message


class Subscription:
    """The decoded messages for one consumer, oldest dropped (and counted) when full.

    ``get(timeout)`` raises ``queue.Empty`` on timeout and LinkError once the
    subscription is closed and drained; iterating yields until it is closed. A closed
    subscription takes nothing more.
    """

    def __init__(self, types: tuple[type[Any], ...], maxsize: int):
        self._types = types
        self._maxsize = maxsize
        self._items: deque[Received] = deque()
        self._cond = threading.Condition()
        self._closed = False
        #: Messages dropped because the consumer fell behind by ``maxsize``.
        self.dropped = 0

    def _put(self, item: Received) -> None:
        if self._types and not isinstance(item.msg, self._types):
            return
        with self._cond:
            if self._closed:  # a receive pass that began before the close
                return
            if len(self._items) >= self._maxsize:
                self._items.popleft()
                self.dropped += 1
            self._items.append(item)
            self._cond.notify()

    def get(self, timeout: float | None = None) -> Received:
        with self._cond:
            if not self._cond.wait_for(lambda: self._items or self._closed, timeout):
                raise queue.Empty
            if self._items:
                return self._items.popleft()
            raise LinkError("subscription closed")

    def get_nowait(self) -> Received:
        with self._cond:
            if self._items:
                return self._items.popleft()
            if self._closed:
                raise LinkError("subscription closed")
            raise queue.Empty

    def drain(self) -> list[Received]:
        """Everything waiting now, without blocking."""
        with self._cond:
            items = list(self._items)
            self._items.clear()
            return items

    def qsize(self) -> int:
        return len(self._items)

    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    def __iter__(self) -> Iterator[Received]:
        while True:
            try:
                yield self.get()
            except LinkError:
                return


class Connection:
    """A ground station's link to one robot (``target_system``/``target_component``).

    Opens ``url`` (see :mod:`protocol.links`), or takes over ``link`` if given, signs with
    ``key`` if given (and then accepts only frames signed with it, unless
    ``accept_unsigned`` says otherwise), and sends its own HEARTBEAT (MAV_TYPE_GCS) at
    1 Hz. Raises LinkError if the URL is bad or the link cannot be opened. Close it, or
    use it as a context manager.
    """

    def __init__(
        self,
        url: str,
        *,
        key: bytes | None = None,
        system_id: int = GCS_SYSID,
        component_id: int = GCS_COMPID,
        target_system: int = ROBOT_SYSID,
        target_component: int = ROBOT_COMPID,
        accept_unsigned: AcceptUnsigned | None = None,
        poll_interval: float = 0.02,
        clock: Clock = time.monotonic,
        link: Link | None = None,
    ):
        self.url = url
        self.target_system = target_system
        self.target_component = target_component
        self._clock = clock
        self._poll_interval = poll_interval
        # A link opened by the caller (a shared serial device, say) is owned from here on.
        self.link: Link = link if link is not None else open_link(url, clock=clock)
        try:
            self.endpoint = Endpoint(
                self.link,
                system_id,
                component_id,
                key,
                accept_unsigned=accept_unsigned,
                clock=clock,
            )
        except BaseException:
            self.link.close()
            raise
        self._lock = threading.RLock()
        self._heartbeat_seen = threading.Condition(self._lock)
        self._command_lock = threading.Lock()
        send = self.endpoint.send
        self.heartbeat = HeartbeatService(
            send,
            mav_type=MAV_TYPE_GCS,
            autopilot=MAV_AUTOPILOT_INVALID,
            system_id=system_id,
            component_id=component_id,
            status=lambda: OwnStatus(system_status=MAV_STATE_ACTIVE),
        )
        self._commands = CommandClient(
            send,
            system_id=system_id,
            component_id=component_id,
            target_system=target_system,
            target_component=target_component,
        )
        self._params = ParamClient(
            send, target_system=target_system, target_component=target_component
        )
        self._missions = MissionClient(
            send,
            target_system=target_system,
            target_component=target_component,
            answer_within=ANSWER_DEADLINE_S,
        )
        self._subscriptions: list[Subscription] = []
        # Held while a received batch is handed to the subscriptions: what begins or ends
        # several subscriptions together does it between two batches, so that they see
        # the same messages (reentrant: the receive thread may subscribe too).
        self._delivery = threading.RLock()
        self._stop = threading.Event()
        self._failure: BaseException | None = None
        self._thread = threading.Thread(
            target=self._run, name=f"mavlink-rx {self.link.url}", daemon=True
        )
        self._thread.start()

    # -- receive thread --------------------------------------------------------------------

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                self._step()
        except LinkError as exc:
            if not self._stop.is_set():
                self._failure = exc
        except Exception as exc:  # kept for the caller: a dead thread must not hang waiters
            self._failure = exc
        finally:
            with self._lock:
                self._heartbeat_seen.notify_all()
                subscriptions = list(self._subscriptions)
            if self._failure is not None:
                for sub in subscriptions:
                    sub.close()

    def _step(self) -> None:
        received = self.endpoint.poll(self._poll_interval)
        wall = time.time()
        now = self._clock()
        with self._delivery:
            self._handle(received, wall, now)

    def _handle(self, received: list[tuple[Any, Any]], wall: float, now: float) -> None:
        with self._lock:
            saw_heartbeat = False
            for peer, msg in received:
                self.heartbeat.on_message(peer, msg, now)
                self._commands.on_message(peer, msg, now)
                self._params.on_message(peer, msg, now)
                self._missions.on_message(peer, msg, now)
                if isinstance(msg, Heartbeat) and msg.get_srcSystem() == self.target_system:
                    saw_heartbeat = True
            self.heartbeat.tick(now)
            self._commands.tick(now)
            self._params.tick(now)
            self._missions.tick(now)
            if saw_heartbeat:
                self._heartbeat_seen.notify_all()
            subscriptions = list(self._subscriptions)
        if subscriptions:
            for peer, msg in received:
                item = Received(wall, peer, msg)
                for sub in subscriptions:
                    sub._put(item)

    def _check_alive(self) -> None:
        if self._failure is not None:
            raise LinkError(f"{self.link.url}: receive loop stopped: {self._failure}")
        if self._stop.is_set():
            raise LinkError(f"{self.link.url}: connection closed")

    def _wait(self, done: threading.Event, timeout: float | None = None) -> bool:
        """Wait for ``done`` (up to ``timeout`` s if given), failing if the thread dies."""
        deadline = None if timeout is None else self._clock() + timeout
        while not done.wait(0.05):
            self._check_alive()
            if deadline is not None and self._clock() >= deadline:
                return False
        return True

    # -- subscriptions ---------------------------------------------------------------------

    def subscribe(self, *types: type[Any], maxsize: int = 10000) -> Subscription:
        """A new subscription to every decoded message (or only those of ``types``)."""
        (sub,) = self.subscribe_together([tuple(types)], maxsize=maxsize)
        return sub

    def subscribe_together(
        self, kinds: Sequence[tuple[type[Any], ...]], *, maxsize: int = 10000
    ) -> list[Subscription]:
        """Subscriptions that begin at the same message, one for each tuple of ``kinds``
        (an empty one: every message): consumers that must see the same messages (a
        recording and what a viewer is fed of it)."""
        subs = [Subscription(tuple(types), maxsize) for types in kinds]
        with self._delivery, self._lock:
            self._subscriptions.extend(subs)
        return subs

    def unsubscribe(self, sub: Subscription) -> None:
        self.unsubscribe_together([sub])

    def unsubscribe_together(self, subs: Sequence[Subscription]) -> None:
        """End ``subs`` at the same message: what each was given up to here, each keeps
        to drain, and none is given a message after it that another was not."""
        with self._delivery:
            with self._lock:
                for sub in subs:
                    if sub in self._subscriptions:
                        self._subscriptions.remove(sub)
            for sub in subs:
                sub.close()

    # -- blocking operations ---------------------------------------------------------------

    def send(self, msg: Message) -> None:
        """Send a message to the robot (MANUAL_CONTROL, for instance). Never blocks."""
        self._check_alive()
        self.endpoint.send(msg)

    @property
    def link_up(self) -> bool:
        """Whether the target's HEARTBEAT arrived within the last 3.5 s."""
        with self._lock:
            return self.heartbeat.is_up(self.target_system)

    def wait_heartbeat(self, timeout: float = 5.0) -> Message:
        """The target's latest HEARTBEAT, waiting up to ``timeout`` s if its link is down."""
        deadline = self._clock() + timeout
        with self._heartbeat_seen:
            while True:
                if self.heartbeat.is_up(self.target_system):
                    beat = self.heartbeat.heartbeat_of(self.target_system)
                    if beat is not None:
                        return beat
                self._check_alive()
                left = deadline - self._clock()
                if left <= 0:
                    raise LinkError(
                        f"no HEARTBEAT from system {self.target_system} on {self.link.url}"
                        f" within {timeout:g} s"
                    )
                self._heartbeat_seen.wait(min(left, 0.1))

    def command(
        self,
        command: int,
        *params: float,
        tries: int | None = None,
        timeout: float = RESEND_S,
        deadline: float | None = ANSWER_DEADLINE_S,
    ) -> CommandOutcome:
        """Send a COMMAND_LONG and wait for its COMMAND_ACK, resent every ``timeout`` s.

        A refusal is returned, with the robot's reason; CommandError only if no ACK came
        after ``tries`` tries or within ``deadline`` s, whichever comes first (None: no
        limit of that kind).
        """
        done = threading.Event()

        def finished(_: CommandOp) -> None:
            done.set()

        with self._command_lock:
            self._check_alive()
            with self._lock:
                op = self._commands.start(
                    command,
                    params,
                    now=self._clock(),
                    tries=tries,
                    timeout=timeout,
                    deadline=deadline,
                    on_done=finished,
                )
            self._wait(done)
        outcome = op.outcome
        assert outcome is not None
        if outcome.result is None:
            raise CommandError(
                f"{outcome.describe()}, one every {timeout:g} s, from system"
                f" {self.target_system} on {self.link.url}"
            )
        return outcome

    def _run_param_op(
        self, start: Callable[[Callable[[ParamOp], None]], _Op], what: str = ""
    ) -> _Op:
        done = threading.Event()

        def finished(_: ParamOp) -> None:
            done.set()

        self._check_alive()
        with self._lock:
            op = start(finished)
        self._wait(done)
        if op.error is not None:
            raise ParamError(what + op.error)
        return op

    def param_list(
        self,
        timeout: float = LIST_DEADLINE_S,
        *,
        tries: int | None = None,
        request_timeout: float = RESEND_S,
        in_flight: int = 10,
    ) -> dict[str, float]:
        """Every parameter of the robot, by name. Raises ParamError if incomplete.

        ``timeout`` bounds the whole listing (s); each missing index is re-requested
        ``request_timeout`` s apart, ``in_flight`` at a time, until then (or ``tries``
        times, if given).
        """
        op = self._run_param_op(
            lambda cb: self._params.start_list(
                now=self._clock(),
                tries=tries,
                timeout=request_timeout,
                in_flight=in_flight,
                deadline=timeout,
                on_done=cb,
            ),
            "parameter list incomplete: ",
        )
        return dict(op.values)

    def param_get(
        self,
        name: str,
        *,
        tries: int | None = None,
        timeout: float = RESEND_S,
        deadline: float | None = ANSWER_DEADLINE_S,
    ) -> float:
        """The robot's value of ``name``, requested every ``timeout`` s until it comes,
        ``tries`` requests or ``deadline`` s. Raises ParamError (with the robot's
        reason)."""
        op = self._run_param_op(
            lambda cb: self._params.start_get(
                name,
                now=self._clock(),
                tries=tries,
                timeout=timeout,
                deadline=deadline,
                on_done=cb,
            )
        )
        assert op.value is not None
        return op.value

    def param_set(
        self,
        name: str,
        value: float,
        *,
        tries: int | None = None,
        timeout: float = RESEND_S,
        deadline: float | None = ANSWER_DEADLINE_S,
    ) -> float:
        """Set ``name`` and verify the echo; return the value the robot now holds. Sent
        every ``timeout`` s until the echo comes, ``tries`` sends or ``deadline`` s.

        Raises ParamError with the robot's reason when it refuses, or when no echo came.
        """
        op = self._run_param_op(
            lambda cb: self._params.start_set(
                name,
                value,
                now=self._clock(),
                tries=tries,
                timeout=timeout,
                deadline=deadline,
                on_done=cb,
            )
        )
        assert op.value is not None
        return op.value

    def _run_mission_op(
        self, start: Callable[[Callable[[MissionOp], None]], MissionOp]
    ) -> MissionOp:
        done = threading.Event()

        def finished(_: MissionOp) -> None:
            done.set()

        self._check_alive()
        with self._lock:
            op = start(finished)
        self._wait(done)
        if op.error is not None:
            raise MissionError(op.error, op.result)
        return op

    def mission_upload(
        self,
        items: list[MissionItem],
        mission_type: int = 0,
        *,
        timeout: float = RESEND_S,
        deadline: float = MISSION_DEADLINE_S,
    ) -> None:
        """Upload ``items`` as the robot's list of ``mission_type`` (0 mission, 1 fence).

        Raises MissionError: with the robot's MAV_MISSION_RESULT and reason when it
        refused (its previous list stays), without one when it did not answer in time.
        """
        self._run_mission_op(
            lambda cb: self._missions.start_upload(
                items,
                mission_type,
                now=self._clock(),
                timeout=timeout,
                deadline=deadline,
                on_done=cb,
            )
        )

    def mission_download(
        self,
        mission_type: int = 0,
        *,
        timeout: float = RESEND_S,
        deadline: float = MISSION_DEADLINE_S,
    ) -> tuple[list[MissionItem], int | None]:
        """The robot's list of ``mission_type``, and the item it marks current (None if
        none). Raises MissionError."""
        got = self.mission_list(mission_type, timeout=timeout, deadline=deadline)
        return got.items, got.current

    def mission_list(
        self,
        mission_type: int = 0,
        *,
        timeout: float = RESEND_S,
        deadline: float = MISSION_DEADLINE_S,
    ) -> MissionList:
        """The robot's list of ``mission_type`` with the item it marks current and its
        opaque id (MISSION_COUNT.opaque_id; 0 from a robot without plan ids). Raises
        MissionError."""
        op = self._run_mission_op(
            lambda cb: self._missions.start_download(
                mission_type, now=self._clock(), timeout=timeout, deadline=deadline, on_done=cb
            )
        )
        assert isinstance(op, MissionDownloadOp)
        return MissionList(list(op.items), op.current, op.opaque_id)

    def mission_clear(
        self,
        mission_type: int = 0,
        *,
        timeout: float = RESEND_S,
        deadline: float = ANSWER_DEADLINE_S,
    ) -> None:
        """Empty the robot's list of ``mission_type`` (255: all). Raises MissionError."""
        self._run_mission_op(
            lambda cb: self._missions.start_clear(
                mission_type, now=self._clock(), timeout=timeout, deadline=deadline, on_done=cb
            )
        )

    def mission_set_current(
        self, seq: int, *, timeout: float = RESEND_S, deadline: float = ANSWER_DEADLINE_S
    ) -> None:
        """Make item ``seq`` the robot's current one. Raises MissionError."""
        self._run_mission_op(
            lambda cb: self._missions.start_set_current(
                seq, now=self._clock(), timeout=timeout, deadline=deadline, on_done=cb
            )
        )

    @property
    def mission_current(self) -> Message | None:
        """The robot's latest MISSION_CURRENT, if one came."""
        with self._lock:
            return self._missions.current

    @property
    def param_cache(self) -> dict[str, float]:
        """Every PARAM_VALUE seen from the robot so far, by name."""
        with self._lock:
            return dict(self._params.values)

    def stats(self) -> dict[Peer, PeerStats]:
        """The endpoint's per-peer counters (see PeerStats)."""
        return self.endpoint.stats()

    def describe(self) -> str:
        return self.link.describe()

    # -- lifetime --------------------------------------------------------------------------

    def close(self) -> None:
        """Stop the receive thread (within about a poll interval) and close the link."""
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(_JOIN_TIMEOUT)
        with self._lock:
            self._commands.cancel_all(self._clock())
            self._params.cancel_all()
            self._missions.cancel_all()
            subscriptions = list(self._subscriptions)
            self._subscriptions.clear()
            self._heartbeat_seen.notify_all()
        for sub in subscriptions:
            sub.close()
        self.link.close()

    def __enter__(self) -> Connection:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
