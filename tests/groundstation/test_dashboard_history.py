"""The plots' history: fed by hand, checked against closed forms (the window's bounds
and count at a known rate, float32 values in degrees) and against what it must ignore
(a restart, frames out of order, a ring that has wrapped)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from groundstation.dashboard.history import History
from protocol import messages as m
from protocol.services import float32


def state(t_usec: int, **fields: float) -> m.Message:
    values = {name: 0.0 for name in m.BalanceState.fieldnames}
    values.update(time_usec=t_usec, mode=int(m.BalanceMode.BALANCE))
    values.update(fields)
    return m.BalanceState(*(values[n] for n in m.BalanceState.fieldnames))


def test_the_window_is_the_last_span_at_the_feed_rate() -> None:
    h = History(span_s=10.0)
    for k in range(3000):  # 15 s at 200 Hz, the ring wraps (capacity 10001)
        h.feed(state(k * 5000, pitch=0.01 * k % 0.3, x=k * 1e-3, x_ref=k * 1e-3 + 0.01))
    win = h.window()
    # Samples at 5 ms within [end - 10 s, end]: 2001 of them, oldest first.
    assert len(win) == 2001
    assert win.t[0] == pytest.approx(-10.0) and win.t[-1] == 0.0
    assert np.all(np.diff(win.t) > 0)
    assert win.end_s == pytest.approx(2999 * 5e-3)
    k = np.arange(999, 3000)
    assert np.allclose(win.x_m, [float32(v * 1e-3) for v in k])
    assert np.allclose(win.x_ref_m - win.x_m, 0.01, atol=1e-6)
    expected = [math.degrees(float32(0.01 * v % 0.3)) for v in k]
    assert np.allclose(win.pitch_deg, expected)


def test_a_short_history_and_a_small_ring() -> None:
    h = History(span_s=10.0, capacity=50)
    assert len(h.window()) == 0 and h.window().end_s is None
    for k in range(120):
        h.feed(state(k * 10_000, accel_pitch=k * 1e-3, pitch_ref=-0.02))
    win = h.window()
    # Only the ring's 50, oldest first, though 10 s would hold more.
    assert len(win) == 50 and win.t[0] == pytest.approx(-0.49)
    assert np.allclose(win.accel_pitch_deg, np.degrees([float32(k * 1e-3) for k in range(70, 120)]))
    assert np.allclose(win.pitch_ref_deg, math.degrees(float32(-0.02)))


def test_a_restart_starts_afresh_and_late_frames_are_dropped() -> None:
    h = History()
    for k in range(100):
        h.feed(state(20_000_000 + k * 5000, x=1.0))
    h.feed(state(20_000_000 + 50 * 5000, x=9.0))  # a frame out of order
    assert h.out_of_order == 1 and len(h.window()) == 100
    h.feed(m.Heartbeat(6, 8, 0, 0, 4, 3))  # not a state: ignored
    for k in range(10):
        h.feed(state(5000 + k * 5000, x=2.0))  # the boot clock went back: a restart
    win = h.window()
    assert h.restarts == 1 and len(win) == 10 and np.all(win.x_m == 2.0)
