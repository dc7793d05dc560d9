"""The last seconds of the robot's state, for the dashboard's rolling plots.

:class:`History` is sans-I/O like :class:`~groundstation.telemetry.TelemetryModel`: fed
every BALANCE_STATE (cheap: a few stores into preallocated arrays), asked for a
:class:`Window` when a plot is drawn. Times are the robot's (``time_usec``), so the plot
shows the robot's own timing, not the jitter of the link; a robot restart (its boot
clock going back) starts the history afresh. Units as the snapshot's: degrees, metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

import numpy as np
import numpy.typing as npt

from groundstation.telemetry import RESTART_JUMP_S
from protocol import messages as m

#: How much the plots show (s).
SPAN_S: Final = 10.0
#: Samples kept: the span at the fastest loop rate the robot allows (LOOP_RATE 1000 Hz).
MAX_RATE_HZ: Final = 1000.0

Array = npt.NDArray[np.float64]

#: The BALANCE_STATE fields kept, in this order (radians and metres on the wire).
FIELDS: Final = ("pitch", "accel_pitch", "pitch_ref", "x", "x_ref")
_ANGLES: Final = frozenset({"pitch", "accel_pitch", "pitch_ref"})


@dataclass(frozen=True)
class Window:
    """The samples of the last ``span_s`` s, oldest first, each array of shape (n,).

    ``t`` is robot time relative to the newest sample (s, from -span_s to 0); ``end_s``
    the newest sample's robot time since boot (s). Pitch values in degrees (positive
    leaning forward), positions in metres.
    """

    t: Array
    pitch_deg: Array
    accel_pitch_deg: Array
    pitch_ref_deg: Array
    x_m: Array
    x_ref_m: Array
    end_s: float | None
    span_s: float

    def __len__(self) -> int:
        return len(self.t)


class History:
    """A ring of the last ``span_s`` s of BALANCE_STATE (``capacity`` samples at most)."""

    def __init__(self, span_s: float = SPAN_S, capacity: int | None = None):
        self.span_s = span_s
        self.capacity = capacity or math.ceil(span_s * MAX_RATE_HZ) + 1
        self._t = np.zeros(self.capacity)
        self._v = np.zeros((len(FIELDS), self.capacity))
        self._n = 0  # samples stored since the start (or the last restart)
        self.latest: float | None = None
        #: Samples ignored because they were older than the newest (out of order).
        self.out_of_order = 0
        self.restarts = 0

    def feed(self, msg: m.Message) -> None:
        """Take one BALANCE_STATE (other messages are ignored)."""
        if not isinstance(msg, m.BalanceState):
            return
        t = float(msg.time_usec) * 1e-6
        latest = self.latest
        if latest is not None and t <= latest:
            if t < latest - RESTART_JUMP_S:
                self.clear()
                self.restarts += 1
            else:
                self.out_of_order += 1
                return
        k = self._n % self.capacity
        self._t[k] = t
        v = self._v
        v[0, k] = msg.pitch
        v[1, k] = msg.accel_pitch
        v[2, k] = msg.pitch_ref
        v[3, k] = msg.x
        v[4, k] = msg.x_ref
        self._n += 1
        self.latest = t

    def clear(self) -> None:
        self._n = 0
        self.latest = None

    def window(self) -> Window:
        """The samples within ``span_s`` of the newest one (copies)."""
        n = min(self._n, self.capacity)
        start = (self._n - n) % self.capacity
        order = (np.arange(n) + start) % self.capacity
        t = self._t[order]
        end = self.latest
        if end is not None and n:
            keep = t >= end - self.span_s
            order, t = order[keep], t[keep] - end
        values = self._v[:, order]
        cols = {
            name: np.degrees(values[i]) if name in _ANGLES else values[i].copy()
            for i, name in enumerate(FIELDS)
        }
        return Window(
            t=t,
            pitch_deg=cols["pitch"],
            accel_pitch_deg=cols["accel_pitch"],
            pitch_ref_deg=cols["pitch_ref"],
            x_m=cols["x"],
            x_ref_m=cols["x_ref"],
            end_s=end,
            span_s=self.span_s,
        )
