"""BALANCE_FILTER_INPUTS: what the filter consumed each tick, gathered ten ticks a message.

On a link that cannot carry BALANCE_STATE at the loop rate, the robot sends BALANCE_STATE
slower and this batch of every tick's filter input (gyro rate) and measurement
(accelerometer angle) beside it: 102 bytes a frame for ten ticks, against ten of
BALANCE_STATE's 94. A ground station then replays the filter tick by tick from the
nearest BALANCE_STATE (its state and covariance), exactly (:mod:`analysis.replay`).

A batch holds ticks of one mode and one set of KF_ parameters: it is sent early when the
mode changes (the robot also sends BALANCE_STATE on that tick, which carries the
start-up hold's bias to the replay) and when a parameter changes (before its PARAM_VALUE
echo, so a recording has the batch of the old value first).
"""

from __future__ import annotations

from typing import Final

from protocol import messages as m

BATCH: Final = m.FILTER_BATCH


class FilterBatcher:
    """Gathers ticks; :meth:`add` and :meth:`flush` return a message when one is full."""

    def __init__(self) -> None:
        self._t0 = 0
        self._u: list[float] = []
        self._z: list[float] = []
        self._mode = -1

    def add(
        self, time_usec: int, gyro_rate: float, accel_pitch: float, mode: int
    ) -> list[m.Message]:
        """One tick's filter input and measurement; the batches it completes."""
        out: list[m.Message] = []
        if self._u and mode != self._mode:
            out.extend(self.flush())
        if not self._u:
            self._t0 = time_usec
            self._mode = mode
        self._u.append(gyro_rate)
        self._z.append(accel_pitch)
        if len(self._u) >= BATCH:
            out.extend(self.flush())
        return out

    def flush(self) -> list[m.Message]:
        """The batch gathered so far (none if empty), and start afresh."""
        if not self._u:
            return []
        n = len(self._u)
        pad = [0.0] * (BATCH - n)
        msg = m.BalanceFilterInputs(self._t0, self._u + pad, self._z + pad, n, self._mode)
        self._u, self._z = [], []
        return [msg]
