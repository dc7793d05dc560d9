"""A line rate: what a serial line or a radio carries per second, and its buffer.

A serial line carries at most baud / 10 bytes a second each way (8N1: a start bit, eight
data bits, a stop bit). Two pure models of it, clocked by the caller (seconds):

- :class:`ByteBudget` says how many bytes a byte stream may write or read now (a pty that
  behaves as a line of that rate): the bytes the line has carried since it was last
  busy, never more than :attr:`ByteBudget.burst` at once (a UART's FIFO, and the slack
  a loop that wakes every few milliseconds needs to keep the line full).
- :class:`Line` is a queue of whole datagrams in front of a line (a radio's buffer in
  front of its air rate): a datagram that fits the queue leaves when the line has sent
  everything before it and itself; one that does not fit is dropped.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Final

from protocol.errors import LinkError

#: The rates the serial layer takes (Linux termios names them, B50 .. B4000000).
STANDARD_BAUDS: Final = (
    50, 75, 110, 134, 150, 200, 300, 600, 1200, 1800, 2400, 4800, 9600, 19200, 38400,
    57600, 115200, 230400, 460800, 500000, 576000, 921600, 1000000, 1152000, 1500000,
    2000000, 2500000, 3000000, 3500000, 4000000,
)  # fmt: skip
#: Bits on the line per byte: 8N1.
BITS_PER_BYTE: Final = 10
#: Longest a byte stream bursts (s of the line's rate): a loop that wakes every 5 ms
#: must find the line's bytes of that time to keep it full.
BURST_S: Final = 0.01
MIN_BURST: Final = 64


def line_rate(baud: int) -> float:
    """Bytes a second a serial line of ``baud`` carries each way (8N1)."""
    return baud / BITS_PER_BYTE


def check_baud(baud: int) -> int:
    """``baud`` if the serial layer takes it (:data:`STANDARD_BAUDS`); LinkError naming the
    nearest standard rates otherwise."""
    if baud in STANDARD_BAUDS:
        return baud
    below = [b for b in STANDARD_BAUDS if b < baud]
    above = [b for b in STANDARD_BAUDS if b > baud]
    near = " or ".join(str(b) for b in (below[-1:] + above[:1]))
    raise LinkError(
        f"baud {baud} is not a rate the serial layer takes (nearest: {near};"
        f" standard rates are {STANDARD_BAUDS[0]} .. {STANDARD_BAUDS[-1]})"
    )


def uart_buffer(rate: float) -> int:
    """The transmit buffer (bytes) a line of ``rate`` bytes/s gets by default: half a
    second of the line, at least 1 KiB (what a serial device's link holds too)."""
    return max(1024, int(rate // 2))


class ByteBudget:
    """The bytes a line of ``rate`` bytes/s lets through, clocked by the caller.

    :meth:`available` is what may pass at clock time ``now`` (s); :meth:`spend` takes
    what did. Over any stretch of time ``T`` at most ``rate * T + burst`` bytes pass.
    """

    __slots__ = ("_credit", "_last", "burst", "rate")

    def __init__(self, rate: float, now: float, *, burst: int | None = None):
        if not (math.isfinite(rate) and rate > 0):
            raise LinkError(f"line rate {rate:g} bytes/s: want a positive number")
        self.rate = rate
        self.burst = burst if burst is not None else max(MIN_BURST, int(rate * BURST_S))
        self._credit = float(self.burst)
        self._last = now

    def available(self, now: float) -> int:
        """Whole bytes that may pass now."""
        if now > self._last:
            self._credit = min(float(self.burst), self._credit + (now - self._last) * self.rate)
            self._last = now
        return int(self._credit)

    def spend(self, n: int) -> None:
        """``n`` bytes passed (at most :meth:`available`)."""
        self._credit -= n

    def wait(self, want: int) -> float:
        """Seconds from the last :meth:`available` until ``want`` bytes (at most the
        burst) may pass."""
        short = min(want, self.burst) - self._credit
        return max(short, 0.0) / self.rate


class Line:
    """Datagrams through a line of ``rate`` bytes/s behind a queue of ``queue`` bytes.

    :meth:`admit` at clock time ``now`` (s) returns when the datagram has been carried
    (s), or None when the queue cannot hold it (a radio's buffer overflowing: dropped).
    :meth:`fill` is the bytes waiting or on the line, as a radio reports its buffer.
    """

    def __init__(self, rate: float, queue: int):
        if not (math.isfinite(rate) and rate > 0):
            raise LinkError(f"line rate {rate:g} bytes/s: want a positive number")
        if queue <= 0:
            raise LinkError(f"queue of {queue} bytes: want at least 1")
        self.rate = rate
        self.queue = queue
        self._free_at = -math.inf  # when the line has carried all it holds
        self._held: deque[tuple[float, int]] = deque()  # (carried at, bytes), oldest first
        self._fill = 0
        #: Datagrams and bytes dropped because the queue was full.
        self.overflowed = 0
        self.overflowed_bytes = 0
        #: Bytes carried (admitted).
        self.carried_bytes = 0

    def fill(self, now: float) -> int:
        """Bytes admitted and not yet carried at ``now``."""
        held = self._held
        while held and held[0][0] <= now:
            self._fill -= held.popleft()[1]
        return self._fill

    def free_percent(self, now: float) -> int:
        """The queue's free share, 0 .. 100 (RADIO_STATUS.txbuf)."""
        return max(0, min(100, round(100.0 * (1.0 - self.fill(now) / self.queue))))

    def admit(self, size: int, now: float) -> float | None:
        if self.fill(now) + size > self.queue:
            self.overflowed += 1
            self.overflowed_bytes += size
            return None
        done = max(self._free_at, now) + size / self.rate
        self._free_at = done
        self._held.append((done, size))
        self._fill += size
        self.carried_bytes += size
        return done
