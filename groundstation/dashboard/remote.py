"""The keyboard RF remote's logic: keys in, stick positions out (sans-I/O).

A terminal reports key presses and the repeats of a held key, never a release. So a
driving key is a promise for :data:`HOLD_S` only: :meth:`Remote.sticks` gives the sticks
of the keys pressed, until no driving key has come for HOLD_S, and then centred sticks
(the robot in MANUAL stands still). A held key keeps the promise alive by its repeats;
letting go of it ends the motion HOLD_S later. That is also what happens when nothing
reads the keys any more (a hung display, a closed terminal): the sticks centre
themselves, with no code path that has to run for the robot to stop.

Rules, in the order of the keys:

- forward/back set the drive axis, left/right the turn axis; the other axis keeps what
  it had while the motion lasts, so holding forward and then left drives an arc (a
  terminal repeats only the last key held);
- a motion that has lapsed starts again from centred sticks;
- stop centres both axes at once;
- the speed and the turn rate are fractions of full stick (:data:`STEPS` steps), shown
  in m/s and deg/s from the robot's DRV_SPEED and TRN_RATE (full stick in its MANUAL
  mode: speed x DRV_SPEED, yaw rate r TRN_RATE), and apply at once to a motion.

Sticks follow MANUAL_CONTROL: x forward positive, r yaw left (counter-clockwise)
positive, each -1 .. 1.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Final

#: How long a driving key holds the sticks (s): the dead-man.
HOLD_S: Final = 0.5
#: Speed and turn rate settings, fractions of full stick.
STEPS: Final = tuple(k / 10 for k in range(1, 11))
DEFAULT_STEP: Final = 4  # 0.5 of full stick


class Key(enum.Enum):
    """What a key means to the remote."""

    FORWARD = "forward"
    BACK = "back"
    LEFT = "left"
    RIGHT = "right"
    STOP = "stop"
    FASTER = "faster"
    SLOWER = "slower"
    TURN_FASTER = "turn faster"
    TURN_SLOWER = "turn slower"


DRIVING: Final = frozenset({Key.FORWARD, Key.BACK, Key.LEFT, Key.RIGHT})


@dataclass(frozen=True)
class Sticks:
    """Stick positions, each -1 .. 1: ``x`` forward, ``r`` yaw left."""

    x: float = 0.0
    r: float = 0.0

    @property
    def centred(self) -> bool:
        return self.x == 0.0 and self.r == 0.0

    def manual_control(self) -> tuple[int, int]:
        """(x, r) as MANUAL_CONTROL carries them, -1000 .. 1000."""
        return round(self.x * 1000), round(self.r * 1000)


class Remote:
    """The remote's state: the motion the keys ask for and the speed settings.

    ``drv_speed_m_s`` and ``trn_rate_deg_s`` are the robot's full-stick speed and yaw
    rate (DRV_SPEED, TRN_RATE); they only scale what is shown. Times ``now`` are any
    monotonic clock in seconds.
    """

    def __init__(
        self,
        drv_speed_m_s: float,
        trn_rate_deg_s: float,
        *,
        hold_s: float = HOLD_S,
        speed_step: int = DEFAULT_STEP,
        turn_step: int = DEFAULT_STEP,
    ):
        self.drv_speed_m_s = drv_speed_m_s
        self.trn_rate_deg_s = trn_rate_deg_s
        self.hold_s = hold_s
        self.speed_step = speed_step
        self.turn_step = turn_step
        self._drive = 0  # -1, 0, +1
        self._turn = 0
        self._until = -float("inf")  # the motion lapses at this time
        self.presses = 0

    # -- settings -------------------------------------------------------------------------

    @property
    def speed_fraction(self) -> float:
        return STEPS[self.speed_step]

    @property
    def turn_fraction(self) -> float:
        return STEPS[self.turn_step]

    @property
    def speed_m_s(self) -> float:
        """The speed the drive keys ask for (m/s)."""
        return self.speed_fraction * self.drv_speed_m_s

    @property
    def turn_rate_deg_s(self) -> float:
        """The yaw rate the turn keys ask for (deg/s)."""
        return self.turn_fraction * self.trn_rate_deg_s

    # -- keys -----------------------------------------------------------------------------

    def press(self, key: Key, now: float) -> None:
        """One key press (or a repeat of a held key) at ``now``."""
        self.presses += 1
        if key in DRIVING:
            if not self.active(now):
                self._drive = self._turn = 0
            if key is Key.FORWARD:
                self._drive = 1
            elif key is Key.BACK:
                self._drive = -1
            elif key is Key.LEFT:
                self._turn = 1
            else:
                self._turn = -1
            self._until = now + self.hold_s
        elif key is Key.STOP:
            self.stop()
        elif key is Key.FASTER:
            self.speed_step = min(self.speed_step + 1, len(STEPS) - 1)
        elif key is Key.SLOWER:
            self.speed_step = max(self.speed_step - 1, 0)
        elif key is Key.TURN_FASTER:
            self.turn_step = min(self.turn_step + 1, len(STEPS) - 1)
        elif key is Key.TURN_SLOWER:
            self.turn_step = max(self.turn_step - 1, 0)

    def stop(self) -> None:
        """Centre the sticks now."""
        self._drive = self._turn = 0
        self._until = -float("inf")

    # -- what is sent -----------------------------------------------------------------------

    def active(self, now: float) -> bool:
        """Whether a motion is held at ``now`` (a driving key came within hold_s)."""
        return now < self._until

    def left_s(self, now: float) -> float:
        """How long the motion holds without another key (s; 0 when centred)."""
        return max(0.0, self._until - now) if self.active(now) else 0.0

    def sticks(self, now: float) -> Sticks:
        """The sticks at ``now``: the keys' motion, or centred once it has lapsed."""
        if not self.active(now):
            return Sticks()
        return Sticks(self._drive * self.speed_fraction, self._turn * self.turn_fraction)

    def describe(self, now: float) -> str:
        """The motion in words: ``forward 0.15 m/s, left 22 deg/s`` or ``holding still``."""
        s = self.sticks(now)
        parts = []
        if s.x:
            speed = abs(s.x) * self.drv_speed_m_s
            parts.append(f"{'forward' if s.x > 0 else 'back'} {speed:.2f} m/s")
        if s.r:
            rate = abs(s.r) * self.trn_rate_deg_s
            parts.append(f"{'left' if s.r > 0 else 'right'} {rate:.0f} deg/s")
        return ", ".join(parts) or "holding still"
