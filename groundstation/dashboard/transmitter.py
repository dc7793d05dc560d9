"""The remote's transmitter: the sticks of a :class:`~groundstation.dashboard.remote.Remote`
sent as MANUAL_CONTROL, from a thread of its own.

Like a joystick or an RF remote it streams all the time (:data:`STREAM_HZ`), centred
sticks included, so a lost datagram is made good by the next one, and it sends at once
when a key changes the sticks. The thread reads the clock itself: when the display
stops passing keys (hung, or its terminal gone) the remote's dead-man still centres
the sticks within HOLD_S, and the stream says so to the robot. :meth:`Transmitter.close`
centres the sticks and sends that several times before the thread ends.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Final

from groundstation.dashboard.remote import Key, Remote, Sticks
from protocol import messages as m

#: MANUAL_CONTROL a second while nothing changes (a joystick's rate).
STREAM_HZ: Final = 20.0
#: Centred sticks sent when closing (each one datagram, so that a loss or two still stops).
CLOSE_REPEATS: Final = 3
#: Sends kept in :attr:`Transmitter.log` (a few minutes of the stream).
LOG_KEPT: Final = 10_000

Clock = Callable[[], float]


@dataclass(frozen=True)
class RemoteView:
    """What the display shows of the remote at one moment."""

    sticks: Sticks
    motion: str
    drive_m_s: float
    """The speed the sticks ask for (m/s, forward positive)."""
    turn_deg_s: float
    """The yaw rate the sticks ask for (deg/s, left positive)."""
    speed_m_s: float
    turn_rate_deg_s: float
    speed_fraction: float
    turn_fraction: float
    hold_left_s: float
    hold_s: float
    sent: int
    error: str | None


class Transmitter:
    """Streams ``remote``'s sticks to system ``target`` through ``send`` (never blocking:
    the session's Connection.send), STREAM_HZ times a second and at each change."""

    def __init__(
        self,
        remote: Remote,
        send: Callable[[m.Message], None],
        target: int = m.ROBOT_SYSID,
        *,
        clock: Clock = time.monotonic,
        rate_hz: float = STREAM_HZ,
    ):
        self.remote = remote
        self._send = send
        self.target = target
        self._clock = clock
        self._period = 1.0 / rate_hz
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._closed = threading.Event()
        self.sent = 0
        #: (clock time, sticks) of the latest sends, oldest first: what went to the robot.
        self.log: deque[tuple[float, Sticks]] = deque(maxlen=LOG_KEPT)
        #: Clock time of the latest key press.
        self.last_key: float | None = None
        self.error: BaseException | None = None
        self._last: Sticks | None = None
        self._thread = threading.Thread(target=self._run, name="remote transmitter", daemon=True)
        self._thread.start()

    def press(self, key: Key) -> None:
        """A key from the display (sent at once if it changes the sticks)."""
        with self._lock:
            now = self._clock()
            self.remote.press(key, now)
            self.last_key = now
        self._wake.set()

    def stop_now(self) -> None:
        """Centre the sticks and send that at once (space, a hang-up, a crash)."""
        with self._lock:
            self.remote.stop()
        self._wake.set()

    def view(self) -> RemoteView:
        with self._lock:
            r = self.remote
            now = self._clock()
            sticks = r.sticks(now)
            return RemoteView(
                sticks=sticks,
                motion=r.describe(now),
                drive_m_s=sticks.x * r.drv_speed_m_s,
                turn_deg_s=sticks.r * r.trn_rate_deg_s,
                speed_m_s=r.speed_m_s,
                turn_rate_deg_s=r.turn_rate_deg_s,
                speed_fraction=r.speed_fraction,
                turn_fraction=r.turn_fraction,
                hold_left_s=r.left_s(now),
                hold_s=r.hold_s,
                sent=self.sent,
                error=None if self.error is None else str(self.error),
            )

    def _transmit(self, sticks: Sticks) -> None:
        x, r = sticks.manual_control()
        # y and z unused by the robot; buttons none.
        self._send(m.ManualControl(self.target, x, 0, 0, r, 0))
        self.sent += 1
        self._last = sticks
        self.log.append((self._clock(), sticks))

    def _run(self) -> None:
        due = self._clock()
        try:
            while not self._closed.is_set():
                self._wake.wait(max(0.0, due - self._clock()))
                self._wake.clear()
                if self._closed.is_set():
                    break
                now = self._clock()
                with self._lock:
                    sticks = self.remote.sticks(now)
                    # The next change the clock alone makes: the dead-man lapsing.
                    lapse = now + self.remote.left_s(now) if not sticks.centred else None
                if now >= due or sticks != self._last:
                    self._transmit(sticks)
                    due = now + self._period
                if lapse is not None:
                    due = min(due, lapse)
        except Exception as exc:  # a closed link: the display reports it
            self.error = exc

    def close(self, timeout: float = 2.0) -> None:
        """Centre the sticks, send them CLOSE_REPEATS times, stop the thread."""
        with self._lock:
            self.remote.stop()
        self._closed.set()
        self._wake.set()
        self._thread.join(timeout)
        if self.error is None:
            try:
                for _ in range(CLOSE_REPEATS):
                    self._transmit(Sticks())
            except Exception as exc:
                self.error = exc
