"""The ground station's session with one robot: the link, commands, parameters, stats.

Every CLI command that reaches a robot opens one :class:`Session` from the top-level
``--connect`` and ``--key``. It owns the :class:`protocol.client.Connection` (link,
heartbeat, command and parameter services) and turns its failures into the ground
station's errors: a refusal into :class:`Refused` (the robot's reason), silence into
:class:`NoAnswer` with what to check (the URL, a running robot or ``sim serve``, the
signing key, from what the endpoint counted). Consumers of the telemetry (the recorder,
the status model, the dashboard and the Rerun feed) get decoded messages from it, each
from its own bounded queue (:meth:`Session.subscribe`, or :meth:`Session.attach` to run
one on a thread of its own); none of them talks to the link. The recorder and the Rerun
feed are composed once, in :mod:`groundstation.consumers`.

A serial device is held by the first ground-station process that opens it and shared
with the later ones through its relay (see :mod:`groundstation.serial_share`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import queue
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, Final, Protocol

from groundstation.errors import GroundstationError, NoAnswer, Refused, UsageError
from protocol import messages as m
from protocol.client import ANSWER_DEADLINE_S, RESEND_S, Connection, Received, Subscription
from protocol.endpoint import PeerStats
from protocol.errors import CommandError, LinkError, MissionError, ParamError, UrlError
from protocol.links import Link, LinkSpec, parse_url
from protocol.robot.mission import Origin
from protocol.services import CommandOutcome, MissionItem, MissionList

#: How often a command is resent until its COMMAND_ACK comes (s), and for how long.
ACK_TIMEOUT_S: Final = RESEND_S
ACK_DEADLINE_S: Final = ANSWER_DEADLINE_S
#: How long to wait for a first message from the robot (s).
ANSWER_TIMEOUT_S: Final = 5.0
#: A consumer's queue: about 2.5 minutes of a 200 Hz robot's whole stream.
CONSUMER_QUEUE: Final = 50_000
#: How long a consumer's pump lets messages gather before it takes them (s).
PUMP_BATCH_S: Final = 0.02


class Consumer(Protocol):
    """What :meth:`Session.attach` runs: fed every message, ticked when idle."""

    def feed(self, item: Received) -> None:
        """One decoded message, with its receive time (Unix s) and peer."""

    def tick(self, now: float) -> None:
        """Called at least every ``idle`` s of the pump with the Unix time."""

    def close(self) -> None:
        """No more messages will come."""


class Pump:
    """Feeds one consumer from its own subscription, on a thread of its own.

    The link's receive thread never waits for a consumer: the subscription holds up to
    ``maxsize`` messages, and beyond that drops the oldest and counts them
    (:attr:`dropped`). A consumer that raises stops being fed; :attr:`error` keeps why.

    Once a message has come, the pump waits ``batch_s`` before taking what else is
    queued: a 200 Hz robot sends ~270 messages a second, and a thread woken for each
    pays a thread switch and the GIL each time (about 1.4 % of a core for the recorder
    beside the dashboard), for a consumer that needs no lower latency than that.
    """

    def __init__(
        self,
        sub: Subscription,
        consumer: Consumer,
        name: str,
        idle: float = 0.1,
        batch_s: float = PUMP_BATCH_S,
    ):
        self.sub = sub
        self.consumer = consumer
        self.idle = idle
        self.batch_s = batch_s
        self.error: BaseException | None = None
        self.fed = 0
        self._thread = threading.Thread(target=self._run, name=f"pump {name}", daemon=True)
        self._thread.start()

    @property
    def dropped(self) -> int:
        return self.sub.dropped

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    def _run(self) -> None:
        try:
            while True:
                try:
                    item = self.sub.get(self.idle)
                except queue.Empty:
                    self.consumer.tick(time.time())
                    continue
                except LinkError:  # closed and drained
                    break
                self.consumer.feed(item)
                self.fed += 1
                if self.batch_s > 0 and not self.sub.closed:
                    time.sleep(self.batch_s)
                for more in self.sub.drain():
                    self.consumer.feed(more)
                    self.fed += 1
                self.consumer.tick(time.time())
        except Exception as exc:  # kept for the command to report; the link goes on
            self.error = exc
        finally:
            self.sub.close()

    def stop(self, timeout: float = 10.0) -> None:
        """Feed what is queued, then stop (the consumer is closed by its owner)."""
        self.sub.close()
        self._thread.join(timeout)


class Session:
    """One ground station's link to the robot (system ``target``).

    Opens ``connect`` (a link URL) with the signing key in ``key`` (a key file) if given.
    Raises UsageError for a malformed URL or key file, NoAnswer if the link cannot be
    opened (a port in use, a missing device). ``command`` names what runs, for the owner
    file of a shared serial device.
    """

    def __init__(
        self,
        connect: str,
        key: Path | None = None,
        *,
        command: str = "groundstation",
        target: int = m.ROBOT_SYSID,
    ):
        from protocol.signing import load_key

        try:
            spec = parse_url(connect)
        except UrlError as exc:
            raise UsageError(str(exc)) from None
        key_bytes = load_key(key) if key is not None else None
        self.requested_url = spec.url
        self.key = key
        self.target = target
        self._registration: Any = None
        self.via_relay: str | None = None
        link, url = self._open(spec, command)
        try:
            self.connection = Connection(url, key=key_bytes, target_system=target, link=link)
        except LinkError as exc:
            self._release()
            raise NoAnswer(str(exc)) from None
        # The latest message of each kind, for the diagnosis of a silence.
        self._heard = self.connection.subscribe(maxsize=1)
        # One mission operation at a time per session (the dashboard's plan, the
        # recording's lists and a command may ask at once): the others wait their turn.
        self._mission_lock = threading.Lock()

    def _open(self, spec: LinkSpec, command: str) -> tuple[Link | None, str]:
        """The link to use: a shared serial device, its owner's relay, or None (the
        Connection opens the URL itself)."""
        if spec.kind != "serial":
            return None, spec.url
        from groundstation import serial_share
        from protocol.relay import SharedSerialLink

        owner = serial_share.find_owner(spec.device)
        if owner is None:
            try:
                link = SharedSerialLink(spec)
            except LinkError as exc:
                # Another ground station may be opening it right now: give it a moment.
                owner = serial_share.wait_for_owner(spec.device, 1.0)
                if owner is None:
                    raise NoAnswer(str(exc)) from None
            else:
                try:
                    self._registration = serial_share.Registration(
                        spec.device, link.relay_url, command
                    )
                except GroundstationError:
                    link.close()
                    raise
                return link, spec.url
        self.via_relay = owner.relay_url
        return None, owner.relay_url

    def _release(self) -> None:
        if self._registration is not None:
            self._registration.release()
            self._registration = None

    # -- what consumers get ----------------------------------------------------------------

    def subscribe(self, *types: type[Any], maxsize: int = CONSUMER_QUEUE) -> Subscription:
        """A bounded queue of every decoded message (or of ``types``), oldest dropped."""
        return self.connection.subscribe(*types, maxsize=maxsize)

    def subscribe_together(
        self, kinds: Sequence[tuple[type[Any], ...]], maxsize: int = CONSUMER_QUEUE
    ) -> list[Subscription]:
        """Subscriptions (one per tuple of message types; empty: every message) that
        begin at the same message."""
        return self.connection.subscribe_together(kinds, maxsize=maxsize)

    def unsubscribe(self, sub: Subscription) -> None:
        self.connection.unsubscribe(sub)

    def unsubscribe_together(self, subs: Sequence[Subscription]) -> None:
        """End ``subs`` at the same message (each drains what it was given)."""
        self.connection.unsubscribe_together(subs)

    def attach(
        self,
        consumer: Consumer,
        name: str,
        sub: Subscription | None = None,
        maxsize: int = CONSUMER_QUEUE,
    ) -> Pump:
        """Run ``consumer`` on its own thread, fed every decoded message (from ``sub``, a
        subscription taken earlier so that nothing since then is missed, if given)."""
        return Pump(sub or self.connection.subscribe(maxsize=maxsize), consumer, name)

    def robot_stats(self) -> PeerStats:
        """The endpoint's counters, summed over the peers of the link (one for a robot
        reached with udpout, tcp or a serial device)."""
        total = PeerStats()
        for stats in self.connection.stats().values():
            for f in dataclasses.fields(PeerStats):
                if f.name != "last_rx":
                    setattr(total, f.name, getattr(total, f.name) + getattr(stats, f.name))
            if stats.last_rx is not None:
                total.last_rx = max(stats.last_rx, total.last_rx or stats.last_rx)
        return total

    @property
    def url(self) -> str:
        """Where the robot is reached (the relay's URL for a shared serial device)."""
        return self.connection.link.url

    def describe(self) -> str:
        if self.via_relay is not None:
            return f"{self.requested_url} (shared by another ground station, via {self.via_relay})"
        return self.connection.describe()

    # -- waiting for the robot ---------------------------------------------------------------

    def wait_robot(self, timeout: float = ANSWER_TIMEOUT_S, *types: type[Any]) -> Received:
        """The first message from the robot (of ``types`` if given), or NoAnswer."""
        sub = self.connection.subscribe(*types, maxsize=64)
        try:
            deadline = time.monotonic() + timeout
            while True:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise NoAnswer(self.why_silent(f"no answer within {timeout:g} s"))
                try:
                    item = sub.get(min(left, 0.1))
                except queue.Empty:
                    continue
                except LinkError as exc:
                    raise NoAnswer(f"{self.requested_url}: {exc}") from None
                if item.msg.get_srcSystem() == self.target:
                    return item
        finally:
            self.connection.unsubscribe(sub)

    def why_silent(self, what: str) -> str:
        """``what`` on the link, and what to check, from what the endpoint counted."""
        stats = self.robot_stats()
        heard: list[Received] = self._heard.drain()
        url = self.describe()
        hints: list[str] = []
        if stats.signing_rejects:
            if stats.unsigned_rejects:
                hints.append(
                    f"{stats.unsigned_rejects} unsigned frames were refused: the robot runs"
                    " without a key (drop --key, or start it with the same --key)"
                )
            if stats.bad_signatures:
                hints.append(
                    f"{stats.bad_signatures} frames had a wrong signature: the robot signs"
                    " with another key (use its key file with --key)"
                )
            if stats.replays:
                hints.append(f"{stats.replays} frames were refused as replays")
        elif heard and self.key is None and _signed(heard[-1].msg):
            hints.append(
                "the robot signs its frames and accepts only signed ones: pass its key"
                " file with --key"
            )
        elif stats.frames_ok == 0 and stats.bytes_in == 0:
            link = self.connection.link
            seen = f" ({link.last_error})" if link.last_error else ""
            hints.append(
                f"nothing was received{seen}: check the URL, and that the robot (or"
                " `groundstation sim serve`) runs there"
            )
        elif stats.frames_ok == 0:
            hints.append(
                f"{stats.bytes_in} bytes but no MAVLink frame were received: check the baud"
                " rate and the URL"
            )
        elif not any(r.msg.get_srcSystem() == self.target for r in heard):
            others = sorted({r.msg.get_srcSystem() for r in heard})
            hints.append(
                f"frames came from system {', '.join(map(str, others))}, not from the robot"
                f" (system {self.target})"
            )
        else:
            hints.append("the robot is heard but did not answer: is it refusing our frames?")
        return f"{what} from the robot on {url}: " + "; ".join(hints)

    # -- commands ----------------------------------------------------------------------------

    def command(
        self,
        command: int,
        *params: float,
        tries: int | None = None,
        timeout: float = ACK_TIMEOUT_S,
        deadline: float = ACK_DEADLINE_S,
    ) -> CommandOutcome:
        """Send a command and wait for its ACK, resent every ``timeout`` s for up to
        ``deadline`` s (or ``tries`` sends, if given and sooner). Raises Refused with the
        robot's reason, NoAnswer if no ACK came."""
        try:
            outcome = self.connection.command(
                command, *params, tries=tries, timeout=timeout, deadline=deadline
            )
        except CommandError:
            name = _command_name(command)
            limit = f"after {tries} tries" if tries is not None else f"within {deadline:g} s"
            raise NoAnswer(
                self.why_silent(f"{name}: no COMMAND_ACK {limit} (one every {timeout:g} s)")
            ) from None
        except LinkError as exc:
            raise NoAnswer(f"{self.requested_url}: {exc}") from None
        if not outcome.accepted:
            raise Refused(_refusal(outcome))
        return outcome

    # -- parameters --------------------------------------------------------------------------

    def param_list(self, timeout: float = 30.0) -> dict[str, float]:
        """Every parameter of the robot. Raises NoAnswer if the list stays incomplete."""
        try:
            return self.connection.param_list(timeout)
        except ParamError as exc:
            raise NoAnswer(self.why_silent(str(exc))) from None
        except LinkError as exc:
            raise NoAnswer(f"{self.requested_url}: {exc}") from None

    def param_get(self, name: str) -> float:
        try:
            return self.connection.param_get(name)
        except ParamError as exc:
            raise self._param_error(exc) from None
        except LinkError as exc:
            raise NoAnswer(f"{self.requested_url}: {exc}") from None

    def param_set(self, name: str, value: float) -> float:
        """Set and verify; the value the robot now holds. Refused with its reason."""
        try:
            return self.connection.param_set(name, value)
        except ParamError as exc:
            raise self._param_error(exc) from None
        except LinkError as exc:
            raise NoAnswer(f"{self.requested_url}: {exc}") from None

    def _param_error(self, exc: ParamError) -> GroundstationError:
        text = str(exc)
        if "no PARAM_VALUE" in text:
            return NoAnswer(self.why_silent(text))
        return Refused(text)

    # -- missions and fences -------------------------------------------------------------------

    def mission_upload(self, items: list[MissionItem], mission_type: int = 0) -> None:
        """Upload ``items`` as the robot's mission (0) or fence (1). Raises Refused with
        the robot's reason (its previous list kept), NoAnswer if it did not answer."""
        self._mission(lambda: self.connection.mission_upload(items, mission_type))

    def mission_download(self, mission_type: int = 0) -> tuple[list[MissionItem], int | None]:
        """The robot's mission (0) or fence (1), and the item it marks current."""
        got = self.mission_list(mission_type)
        return got.items, got.current

    def mission_list(self, mission_type: int = 0) -> MissionList:
        """The robot's mission (0) or fence (1), the item it marks current, and the
        robot's opaque id of the list (0 from a robot without plan ids)."""
        out: list[MissionList] = []
        self._mission(lambda: out.append(self.connection.mission_list(mission_type)))
        return out[0]

    def mission_clear(self, mission_type: int = 0) -> None:
        """Empty the robot's mission (0) or fence (1)."""
        self._mission(lambda: self.connection.mission_clear(mission_type))

    def mission_set_current(self, seq: int) -> None:
        self._mission(lambda: self.connection.mission_set_current(seq))

    def _mission(self, run: Callable[[], object]) -> None:
        try:
            with self._mission_lock:
                run()
        except MissionError as exc:
            if exc.result is not None:
                raise Refused(str(exc)) from None
            raise NoAnswer(self.why_silent(str(exc))) from None
        except LinkError as exc:
            raise NoAnswer(f"{self.requested_url}: {exc}") from None

    def mission_current(self, timeout: float = 3.0) -> m.Message:
        """The robot's MISSION_CURRENT (it sends one a second). NoAnswer if none comes."""
        got = self.connection.mission_current
        if got is not None:
            return got
        return self.wait_robot(timeout, m.MissionCurrent).msg

    def home(self, timeout: float = ANSWER_TIMEOUT_S) -> Origin:
        """The robot's start point on the earth, from its HOME_POSITION (asked for)."""
        sub = self.connection.subscribe(m.HomePosition, maxsize=16)
        try:
            self.command(m.Cmd.REQUEST_MESSAGE, m.HomePosition.id)
            deadline = time.monotonic() + timeout
            while True:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise NoAnswer(self.why_silent(f"no HOME_POSITION within {timeout:g} s"))
                try:
                    item = sub.get(min(left, 0.1))
                except queue.Empty:
                    continue
                except LinkError as exc:
                    raise NoAnswer(f"{self.requested_url}: {exc}") from None
                msg = item.msg
                if msg.get_srcSystem() == self.target:
                    return Origin(int(msg.latitude), int(msg.longitude), msg.altitude / 1000.0)
        finally:
            self.connection.unsubscribe(sub)

    # -- lifetime ----------------------------------------------------------------------------

    def close(self) -> None:
        self.connection.close()
        self._release()

    def __enter__(self) -> Session:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def _signed(msg: m.Message) -> bool:
    """Whether the frame of ``msg`` carried a signature (MAVLink 2 incompat flag 1)."""
    buf = msg.get_msgbuf()
    return bool(buf) and buf[0] == 0xFD and bool(buf[2] & 0x01)


def _command_name(command: int) -> str:
    try:
        return m.Cmd(command).name
    except ValueError:
        return f"command {command}"


def _refusal(outcome: CommandOutcome) -> str:
    if outcome.result == m.Result.UNSUPPORTED:
        return f"{_command_name(outcome.command)}: the robot does not support it"
    try:
        verdict = m.Result(int(outcome.result or 0)).name.lower().replace("_", " ")
    except ValueError:
        verdict = f"result {outcome.result}"
    reason = outcome.reason or "no reason given"
    return f"{_command_name(outcome.command)} {verdict}: {reason}"


@contextlib.contextmanager
def open_session(connect: str, key: Path | None, command: str) -> Iterator[Session]:
    """A Session for a CLI command, closed at the end."""
    session = Session(connect, key, command=command)
    try:
        yield session
    finally:
        session.close()
