"""A robot's telemetry fitted to its line: what each stream is granted, and a byte
budget on the robot's own clock that nothing it sends oversubscribes.

Where the line's rate comes from (:class:`~protocol.messages.LineSource`): a serial
line's baud (baud / 10 bytes a second each way), or the ``TEL_LINE_RATE`` parameter
where the robot cannot know it (a radio bridge on UDP); with both, the lower. With no
rate known nothing is budgeted, unless a radio's RADIO_STATUS slows the streams.

What the robot sends shares the line so:

- heartbeats, command ACKs, parameter replies, STATUSTEXT and the replies to requests
  always go, first: they are small and rare, and a robot that cannot be commanded is
  worse than one whose plots are coarse. They take from the budget like everything else,
  so the streams after them wait;
- the telemetry streams are planned within :data:`TELEMETRY_SHARE` of the line: when the
  rates asked for (the ``TEL_`` parameters, then SET_MESSAGE_INTERVAL) need more, every
  stream is slowed alike (:meth:`TelemetryLine.plan`; the robot plans
  BALANCE_FILTER_INPUTS first, and the streams to less while a log download runs:
  :meth:`sim_robot.realtime.RobotServer.plan`); a stream message due when the
  budget has no room for it waits for a later tick (each wait counted in
  :attr:`TelemetryLine.held_back`);
- parameter listing is paced to :data:`PARAM_SHARE` of the line;
- RADIO_STATUS, which a SiK radio inserts (sysid 51, unsigned: it is accepted so even
  when the robot requires signing, as MAVLink's signing rules allow), slows every stream
  as ArduPilot's ``GCS_MAVLINK::handle_radio_status`` does: ``txbuf`` (the radio's free
  buffer, %) below 20 adds 60 ms to every stream's interval, below 50 adds 20 ms (up to
  2 s), above 95 takes 40 ms off, above 90 20 ms (down to none).

Every message the robot sends is in the line's plan (:class:`LinePlan`): the streams as
granted (a frame that rides with another stream's, as BALANCE_SYSID with BALANCE_STATE,
planned with it), the reports sent once a second, what is paced to a share of the line,
and the answers and events, which share what is left of the line.

When a stream's grant changes (the back-off, the budget, a rate asked for) the robot
says so unasked, with MESSAGE_INTERVAL (:func:`changed_grants`).

The budget is counted on the robot's clock (s), which advances one period a tick, so a
robot that runs late on a loaded machine sends no more per second of its own time.
Frames are counted at their full size (MAVLink 2 may truncate trailing zeros: the
count errs on the safe side).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Final

from protocol import messages as m
from protocol.endpoint.framing import SIGNATURE_LEN
from protocol.links.line import ByteBudget

#: Share of the line the telemetry streams are planned to; the rest is for what goes first.
TELEMETRY_SHARE: Final = 0.7
#: Share of the line parameter listing is paced to.
PARAM_SHARE: Final = 0.15
FRAME_OVERHEAD: Final = 12  # MAVLink 2 header and checksum
#: The budget's burst: at least the largest MAVLink 2 frame, or 50 ms of the line.
BURST_S: Final = 0.05
MIN_BURST: Final = 280
#: ArduPilot's back-off: ms added per RADIO_STATUS, and its cap.
SLOWDOWN_MAX_MS: Final = 2000
NO_TXBUF: Final = 255


def frame_bytes(msg_id: int, signed: bool) -> int:
    """Bytes of one frame of message ``msg_id`` at its full length."""
    cls = m.dialect.mavlink_map[msg_id]
    return FRAME_OVERHEAD + int(cls.unpacker.size) + (SIGNATURE_LEN if signed else 0)


def slowdown_after(slowdown_ms: int, txbuf: int) -> int:
    """ArduPilot's stream slowdown (ms) after a RADIO_STATUS with ``txbuf`` (% free)."""
    if txbuf < 20:
        return min(slowdown_ms + 60, SLOWDOWN_MAX_MS)
    if txbuf < 50:
        return min(slowdown_ms + 20, SLOWDOWN_MAX_MS)
    if txbuf > 95:
        return max(slowdown_ms - 40, 0)
    if txbuf > 90:
        return max(slowdown_ms - 20, 0)
    return slowdown_ms


@dataclass(frozen=True)
class StreamGrant:
    """One stream on this line: asked and granted intervals (s; 0 = off)."""

    msg_id: int
    asked_s: float
    granted_s: float

    @staticmethod
    def hz(interval_s: float) -> float:
        return 1.0 / interval_s if interval_s > 0 else 0.0


class TelemetryLine:
    """The line's budget and the streams' grants (module docstring). Sans-I/O: told the
    robot's time (s) by its caller.

    ``baud`` is the serial line's (None on a network link); :meth:`set_param_rate` gives
    ``TEL_LINE_RATE``. ``signed``: frames carry a signature.
    """

    def __init__(self, *, baud: int | None, signed: bool, now: float):
        self.baud = baud
        self.signed = signed
        self._param_rate = 0.0
        self._budget: ByteBudget | None = None
        self._now = now
        self.slowdown_ms = 0
        self.txbuf = NO_TXBUF
        #: Times a due stream message waited a tick for room in the budget, since boot.
        self.held_back = 0
        # Bytes sent in the current second of robot time: all, and the streams'.
        self._window_start = now
        self._window = [0, 0]
        #: Bytes a second over the last whole second: all, and the streams'.
        self.used_bps = 0.0
        self.telemetry_bps = 0.0
        self._rebuild()

    # -- the line's rate ---------------------------------------------------------------

    @property
    def rate(self) -> float | None:
        """Bytes a second the line carries each way, or None when not known."""
        known = [r for r in (self._baud_rate(), self._param_rate) if r > 0]
        return min(known) if known else None

    @property
    def source(self) -> m.LineSource:
        baud = self._baud_rate()
        if baud > 0 and (self._param_rate <= 0 or baud <= self._param_rate):
            return m.LineSource.BAUD
        return m.LineSource.PARAM if self._param_rate > 0 else m.LineSource.NONE

    def _baud_rate(self) -> float:
        return self.baud / 10.0 if self.baud else 0.0

    def set_param_rate(self, bytes_per_s: float) -> None:
        """``TEL_LINE_RATE`` (0: none)."""
        if bytes_per_s != self._param_rate:
            self._param_rate = bytes_per_s
            self._rebuild()

    def _rebuild(self) -> None:
        rate = self.rate
        if rate is None:
            self._budget = None
        else:
            burst = max(MIN_BURST, int(rate * BURST_S))
            self._budget = ByteBudget(rate, self._now, burst=burst)

    @property
    def stream_budget(self) -> float | None:
        """Bytes a second the streams are planned to (None: no budget kept)."""
        rate = self.rate
        return TELEMETRY_SHARE * rate if rate is not None else None

    def param_interval(self) -> float:
        """Seconds between two PARAM_VALUEs of a listing (0: as fast as the server goes)."""
        rate = self.rate
        if rate is None:
            return 0.0
        return frame_bytes(m.ParamValue.id, self.signed) / (PARAM_SHARE * rate)

    # -- RADIO_STATUS ----------------------------------------------------------------------

    def on_message(self, msg: m.Message) -> bool:
        """Take in a RADIO_STATUS (True), or ignore anything else (False)."""
        if not isinstance(msg, m.RadioStatus):
            return False
        self.txbuf = int(msg.txbuf)
        self.slowdown_ms = slowdown_after(self.slowdown_ms, self.txbuf)
        return True

    # -- planning --------------------------------------------------------------------------

    def stream_bytes(self, msg_id: int, riders: Mapping[int, Sequence[int]]) -> int:
        """Bytes one message of stream ``msg_id`` takes with the frames riding on it."""
        return sum(frame_bytes(k, self.signed) for k in (msg_id, *riders.get(msg_id, ())))

    def plan(
        self, asked: Mapping[int, float], riders: Mapping[int, Sequence[int]] | None = None
    ) -> dict[int, float]:
        """Each stream's interval (s; 0 = off) on this line, from the intervals asked
        (s; 0 = off): all slowed alike to fit the streams' budget, then the back-off.
        ``riders``: the messages that go with each of a stream's (their bytes count)."""
        plan = dict(asked)
        riders = riders or {}
        budget = self.stream_budget
        if budget is not None:
            load = sum(self.stream_bytes(k, riders) / dt for k, dt in plan.items() if dt > 0)
            if load > budget:
                plan = {k: dt * load / budget for k, dt in plan.items()}
        if self.slowdown_ms:
            extra = self.slowdown_ms * 1e-3
            plan = {k: dt + extra if dt > 0 else 0.0 for k, dt in plan.items()}
        return plan

    def line_plan(
        self,
        streams: Mapping[int, float],
        *,
        riders: Mapping[int, Sequence[int]],
        reports: Mapping[int, float],
        paced: Mapping[int, float],
        answers: Iterable[int],
    ) -> LinePlan:
        """The plan of everything sent: ``streams`` and ``reports`` as intervals (s; 0 =
        off), ``riders`` as for :meth:`plan`, ``paced`` in bytes/s, ``answers`` the ids
        that share what is left of the line."""
        rate = self.rate

        def per_s(items: Mapping[int, float]) -> dict[int, float]:
            signed = self.signed
            return {k: frame_bytes(k, signed) / dt if dt > 0 else 0.0 for k, dt in items.items()}

        planned = per_s(streams)
        for k, on in riders.items():
            for rider in on:
                dt = streams.get(k, 0.0)
                planned[rider] = planned.get(rider, 0.0) + (
                    frame_bytes(rider, self.signed) / dt if dt > 0 else 0.0
                )
        periodic = per_s(reports)
        left = None
        if rate is not None:
            left = max(0.0, rate - sum(planned.values()) - sum(periodic.values()))
            left = max(0.0, left - sum(paced.values()))
        return LinePlan(
            rate, planned, periodic, dict(paced), frozenset(answers) - set(planned), left
        )

    @staticmethod
    def grants(asked: Mapping[int, float], plan: Mapping[int, float]) -> list[StreamGrant]:
        return [StreamGrant(k, asked[k], plan.get(k, 0.0)) for k in asked]

    # -- the budget ------------------------------------------------------------------------

    def _count(self, n: int, now: float, stream: bool) -> None:
        if now - self._window_start >= 1.0:
            span = now - self._window_start
            whole = span >= 2.0  # a window with nothing sent in a second: nothing used
            self.used_bps = 0.0 if whole else self._window[0] / span
            self.telemetry_bps = 0.0 if whole else self._window[1] / span
            self._window = [0, 0]
            self._window_start = now
        self._window[0] += n
        if stream:
            self._window[1] += n

    def spend(self, n: int, now: float) -> None:
        """``n`` bytes of what goes first were sent at robot time ``now`` (s)."""
        self._now = now
        if self._budget is not None:
            self._budget.available(now)
            self._budget.spend(n)
        self._count(n, now, stream=False)

    def carried(self, n: int, now: float) -> None:
        """``n`` bytes were sent at robot time ``now`` (s) that the link itself paces (a
        log download filling a serial line's transmit buffer): counted in the line's
        use, not taken from the budget, which the streams and what goes first keep."""
        self._now = now
        self._count(n, now, stream=False)

    def may_send_stream(self, n: int, now: float) -> bool:
        """Whether a stream message of ``n`` bytes fits the budget at ``now``; if it does,
        its bytes are taken. If not, it is counted as held back (and waits)."""
        self._now = now
        if self._budget is not None:
            if self._budget.available(now) < n:
                self.held_back += 1
                return False
            self._budget.spend(n)
        self._count(n, now, stream=True)
        return True

    def report(
        self,
        time_usec: int,
        grants: Iterable[StreamGrant],
        *,
        budget: float | None = None,
        log_data_bps: float = 0.0,
    ) -> m.Message:
        """BALANCE_LINK: the line and the streams, as the ground station shows them.
        ``budget``: the streams' budget in effect when not :attr:`stream_budget` (a log
        download reduces it); ``log_data_bps``: LOG_DATA over the last second."""
        shown = list(grants)[:10]
        ids = [g.msg_id for g in shown] + [0] * (10 - len(shown))
        asked = [StreamGrant.hz(g.asked_s) for g in shown] + [0.0] * (10 - len(shown))
        granted = [StreamGrant.hz(g.granted_s) for g in shown] + [0.0] * (10 - len(shown))
        rate = self.rate
        if budget is None:
            budget = self.stream_budget
        return m.BalanceLink(
            time_usec,
            rate if rate is not None else 0.0,
            budget if budget is not None else 0.0,
            self.used_bps,
            self.telemetry_bps,
            ids,
            [_f32(v) for v in asked],
            [_f32(v) for v in granted],
            self.held_back & 0xFFFFFFFF,
            self.slowdown_ms,
            int(self.source),
            self.txbuf,
            log_data_bps,
        )


@dataclass(frozen=True)
class LinePlan:
    """Every message a robot sends, as its share of the line (bytes/s; the frames at full
    size). ``streams``: the telemetry streams as granted, with the frames that ride on
    them under their own ids; ``reports``: what goes once a second whatever the streams;
    ``paced``: what is sent at a share of the line (a parameter listing, a log download:
    at most that much, and only while it runs); ``answers``: the ids of the replies and
    events, which together take no more than ``answers_bps``, what the rest leaves of the
    line (None when the line's rate is not known)."""

    rate: float | None
    streams: Mapping[int, float] = field(default_factory=dict)
    reports: Mapping[int, float] = field(default_factory=dict)
    paced: Mapping[int, float] = field(default_factory=dict)
    answers: frozenset[int] = frozenset()
    answers_bps: float | None = None

    def covers(self, msg_id: int) -> bool:
        """Whether the plan counts message ``msg_id``."""
        return msg_id in self.answers or any(
            msg_id in part for part in (self.streams, self.reports, self.paced)
        )

    def allotment(self, msg_id: int) -> float | None:
        """Bytes/s planned for ``msg_id`` alone; None for an answer (they share
        ``answers_bps``) or a message not in the plan."""
        for part in (self.streams, self.reports, self.paced):
            if msg_id in part:
                return part[msg_id]
        return None


def changed_grants(
    before: Mapping[int, float], after: Mapping[int, float], *, rel: float = 1e-6
) -> list[int]:
    """The streams whose interval (s) differs between two plans, in ``after``'s order."""
    out = []
    for k, dt in after.items():
        old = before.get(k)
        if old is None or abs(dt - old) > rel * max(abs(dt), abs(old)):
            out.append(k)
    return out


def _f32(value: float) -> float:
    return value if math.isfinite(value) else 0.0
