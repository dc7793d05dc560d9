"""A line rate: the byte budget and the datagram line against their closed forms, and a
pty that carries what a serial line of its baud would, on a real pty pair clocked by
the test (so the bounds are exact, whatever the machine's speed).
"""

from __future__ import annotations

import os
import random

import pytest

from protocol.endpoint import Endpoint
from protocol.errors import LinkError
from protocol.links import open_link, open_pty_pair
from protocol.links.line import (
    STANDARD_BAUDS,
    ByteBudget,
    Line,
    check_baud,
    line_rate,
    uart_buffer,
)
from protocol.messages import Attitude


class FakeClock:
    """Seconds that pass when the test says so."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_a_serial_line_carries_a_tenth_of_its_baud() -> None:
    assert line_rate(57600) == 5760.0 and line_rate(115200) == 11520.0
    assert uart_buffer(5760.0) == 2880 and uart_buffer(100.0) == 1024


def test_the_serial_layer_takes_its_standard_rates_and_names_the_nearest() -> None:
    for baud in (1200, 57600, 115200, 921600, 4000000):
        assert check_baud(baud) == baud
    with pytest.raises(LinkError, match=r"baud 57601 .*nearest: 57600 or 115200"):
        check_baud(57601)
    with pytest.raises(LinkError, match=r"nearest: 4000000;"):
        check_baud(10**9)
    with pytest.raises(LinkError, match=r"nearest: 50;"):
        check_baud(0)
    assert list(STANDARD_BAUDS) == sorted(STANDARD_BAUDS)


def test_the_budget_never_lets_more_than_rate_times_time_plus_the_burst(
    rng: random.Random,
) -> None:
    rate = 5760.0
    budget = ByteBudget(rate, 0.0)
    assert budget.burst == 64  # 10 ms of the line is less than the least burst
    t, passed = 0.0, []
    for _ in range(5000):
        t += rng.uniform(0.0, 0.004)
        n = min(budget.available(t), rng.randrange(0, 200))
        budget.spend(n)
        passed.append((t, n))
    # Over every window (start, end]: what passed at most the line's bytes plus the burst.
    times = [p[0] for p in passed]
    cum = [0]
    for _, n in passed:
        cum.append(cum[-1] + n)
    for i in range(0, len(passed), 50):
        for j in range(i, len(passed), 97):
            carried = cum[j + 1] - cum[i]
            assert carried <= rate * (times[j] - times[i]) + budget.burst + 1
    # And a stream that always asks gets the whole line.
    full = ByteBudget(rate, 0.0)
    got = 0
    for k in range(1, 1001):
        n = full.available(k * 0.001)
        full.spend(n)
        got += n
    # From the first millisecond on (the burst was full at 0): the line's rate.
    assert got == pytest.approx(rate * 0.999 + full.burst, abs=1)


def test_the_budget_says_how_long_until_bytes_may_pass() -> None:
    budget = ByteBudget(1000.0, 0.0, burst=100)
    budget.spend(budget.available(0.0))
    assert budget.wait(50) == pytest.approx(0.05)
    assert budget.wait(10_000) == pytest.approx(0.1)  # never more than the burst
    assert budget.available(0.05) == 50


def test_the_line_carries_datagrams_one_after_another_and_drops_what_overflows() -> None:
    line = Line(1000.0, queue=300)
    assert line.admit(100, 0.0) == pytest.approx(0.1)
    assert line.admit(100, 0.0) == pytest.approx(0.2)  # after the first
    assert line.admit(100, 0.05) == pytest.approx(0.3)
    assert line.fill(0.05) == 300 and line.free_percent(0.05) == 0
    assert line.admit(1, 0.05) is None  # the buffer is full: dropped
    assert (line.overflowed, line.overflowed_bytes) == (1, 1)
    assert line.fill(0.1) == 200 and line.free_percent(0.1) == 33
    assert line.admit(50, 1.0) == pytest.approx(1.05)  # an idle line starts at once
    assert line.fill(2.0) == 0 and line.free_percent(2.0) == 100
    with pytest.raises(LinkError, match="want a positive number"):
        Line(0.0, 10)


def _read_all(fd: int) -> bytes:
    out = bytearray()
    while True:
        try:
            data = os.read(fd, 65536)
        except BlockingIOError:
            return bytes(out)
        if not data:
            return bytes(out)
        out += data


def test_a_paced_pty_carries_at_most_a_tenth_of_its_baud_towards_the_client() -> None:
    clock = FakeClock()
    master, path = open_pty_pair(baud=57600, clock=clock)
    reader = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    try:
        robot = Endpoint(master, 1, 1)
        parser = Endpoint(master, 255, 190)  # for parsing only
        frame_len = len(robot.pack(Attitude(0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0)))
        start, got, frames = clock.t, 0, []
        for k in range(2000):  # 2 s of the line's time, 90 frames a second offered more
            clock.t = start + k * 0.001
            if k % 3 == 0:
                robot.send(Attitude(k, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0))
            master.recv(0.0)
            data = _read_all(reader)
            got += len(data)
            frames.extend(parser.feed(master._peer, data))  # type: ignore[attr-defined]
            # Never more than the line has carried since the start, and its burst.
            assert got <= 5760 * (clock.t - start) + 64
        # What the robot offered beyond the line was dropped whole, never torn.
        offered = 667 * frame_len
        assert master.dropped_bytes % frame_len == 0 and master.dropped_bytes > 0
        assert got + master.dropped_bytes + master.pending_bytes() == offered
        assert got >= 5760 * 1.9  # and the line was kept busy
        numbers = [f.time_boot_ms for f in frames]
        assert numbers == sorted(numbers) and numbers[0] == 0
        stats = parser.stats()
        assert sum(s.bad_crc + s.junk_bytes for s in stats.values()) == 0
    finally:
        os.close(reader)
        master.close()


def test_a_paced_pty_reads_from_the_client_no_faster_than_the_line() -> None:
    clock = FakeClock()
    master, path = open_pty_pair(baud=115200, clock=clock)
    client = open_link(f"{path},115200")
    try:
        client.send(bytes(range(256)) * 40)  # 10 KiB at once
        start, got = clock.t, bytearray()
        for k in range(1, 2000):
            clock.t = start + k * 0.0005
            for _, data in master.recv(0.0):
                got += data
            client.recv(0.0)
            burst = master._in.burst  # type: ignore[attr-defined]
            assert len(got) <= 11520 * (clock.t - start) + burst
            if len(got) == 10240:
                break
        assert bytes(got) == bytes(range(256)) * 40  # late, and all of it, in order
        assert clock.t - start >= (10240 - 115) / 11520
    finally:
        client.close()
        master.close()


def test_a_paced_pty_nobody_reads_keeps_the_newest_frames() -> None:
    # Nobody opens the slave: once the kernel's queue is full the pty gives way to the
    # newest frames, as an unpaced one does, so a late client starts near the present.
    clock = FakeClock()
    master, _path = open_pty_pair(baud=4000000, clock=clock, max_pending=8192)
    try:
        robot = Endpoint(master, 1, 1)
        for k in range(20000):
            clock.t += 0.001
            robot.send(Attitude(k, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
            master.recv(0.0)
        assert master.stale_flushes > 0  # type: ignore[attr-defined]
        assert master.pending_bytes() <= 8192
    finally:
        master.close()
