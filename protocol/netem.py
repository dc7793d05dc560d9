"""A lossy link between a UDP client and a UDP service on this machine, for testing.

Like Linux netem, in user space and for one service: it listens on a port of its own,
relays every datagram a client sends to the service from a socket of its own per client
(so the service sees each client as a peer of its own, as it would without the proxy),
and relays the service's replies back to that client. Each direction applies the same
impairments, independently, from its own seeded random stream:

- ``loss``: each datagram is dropped with this probability;
- ``delay_s`` and ``jitter_s``: each datagram waits ``delay_s + U(0, jitter_s)`` seconds;
  datagrams overtake each other when the jitter exceeds their spacing (netem does the
  same);
- ``duplicate``: a second copy is sent, delayed on its own;
- ``reorder``: this share of datagrams skips the delay and jitter and goes at once,
  ahead of those waiting (netem's ``reorder``, which needs a delay to act);
- ``corrupt``: one random bit of the datagram is flipped.

With a line rate (``rate``, bytes/s) each direction is also a radio's air link: a datagram
first waits in the radio's buffer (``queue`` bytes; one that does not fit is dropped, as a
radio's full buffer overflows), leaves when the line has carried it and all before it,
and then meets the impairments above. With ``radio_status`` the proxy is also the pair of
radios a SiK link is: once a second each side's radio inserts RADIO_STATUS (sysid 51,
unsigned) towards its own host, its ``txbuf`` the free share of the buffer of what that
host sends, ``rxerrors`` the datagrams lost on their way to it, ``rssi``/``remrssi``/
``noise``/``remnoise`` fixed, ``fixed`` 0 (no error correction).

On the project's UDP links one datagram carries one MAVLink frame, so all of this acts on
frames; a log download's LOG_DATA go several to a datagram (as ArduPilot's do), so there
it acts on bunches of up to twelve blocks. From a shell, between a ground station and
``sim serve`` (or a real robot's UDP endpoint)::

    python -m protocol.netem --to 127.0.0.1:14550 --loss 20 --jitter 50
    python -m protocol.netem --to 127.0.0.1:14550 --rate 5760 --radio-status   # a 57,600 radio
    groundstation --connect udpout:127.0.0.1:PORT status     # PORT: printed by netem

:class:`Impairer` is the pure core (datagram in, what to send when out); :class:`NetemProxy`
runs it on sockets in a thread of its own.
"""

from __future__ import annotations

import argparse
import copy
import heapq
import itertools
import math
import random
import selectors
import socket
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from types import TracebackType
from typing import Any, Final, NoReturn

from protocol import messages as m
from protocol.errors import LinkError, ProtocolError
from protocol.links.line import Line, uart_buffer
from protocol.shutdown import stop_on_signals

Clock = Callable[[], float]

#: Longest delay or jitter accepted (s): beyond it a test would only wait.
MAX_DELAY_S: Final = 10.0
#: A client silent this long (s) loses its upstream socket.
CLIENT_IDLE_S: Final = 60.0
#: Clients served at once (each holds a socket).
MAX_CLIENTS: Final = 64
_READ_SIZE: Final = 65536
_BURST: Final = 256  # datagrams read per socket per wake-up, so one cannot starve another
#: How often each radio inserts RADIO_STATUS (s), and the fixed levels it reports.
RADIO_STATUS_PERIOD_S: Final = 1.0
RADIO_RSSI: Final = 180
RADIO_NOISE: Final = 40


class NetemError(ProtocolError):
    """The emulator could not be set up (a bad setting, an address that cannot be bound)."""


@dataclass(frozen=True)
class Impairments:
    """What happens to the datagrams of one direction. Probabilities are 0 .. 1."""

    loss: float = 0.0
    delay_s: float = 0.0
    jitter_s: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    corrupt: float = 0.0

    def __post_init__(self) -> None:
        for name in ("loss", "duplicate", "reorder", "corrupt"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= 1.0):
                raise NetemError(f"{name} {value:g} is not a probability from 0 to 1")
        for name in ("delay_s", "jitter_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= MAX_DELAY_S):
                raise NetemError(f"{name} {value:g} is not from 0 to {MAX_DELAY_S:g} s")

    def describe(self) -> str:
        """One line for humans: ``loss 20 %, delay 0 ms, jitter 50 ms, ...``."""
        return (
            f"loss {100 * self.loss:g} %, delay {1000 * self.delay_s:g} ms,"
            f" jitter {1000 * self.jitter_s:g} ms, duplicate {100 * self.duplicate:g} %,"
            f" reorder {100 * self.reorder:g} %, corrupt {100 * self.corrupt:g} %"
        )


@dataclass(frozen=True)
class LineRate:
    """A radio's air link: ``rate`` bytes/s each way behind a buffer of ``queue`` bytes
    (default half a second of the rate, at least 1 KiB)."""

    rate: float
    queue: int | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate) and self.rate > 0):
            raise NetemError(f"rate {self.rate:g} bytes/s: a line carries more than nothing")
        if self.queue is not None and self.queue < 1:
            raise NetemError(f"queue {self.queue} bytes: want at least 1")

    @property
    def queue_bytes(self) -> int:
        return self.queue if self.queue is not None else uart_buffer(self.rate)

    def line(self) -> Line:
        try:
            return Line(self.rate, self.queue_bytes)
        except LinkError as exc:
            raise NetemError(str(exc)) from None

    def describe(self) -> str:
        return f"{self.rate:g} bytes/s each way behind {self.queue_bytes} bytes of buffer"


def radio_status_frame(mav: Any, txbuf: int, rxerrors: int) -> bytes:
    """One RADIO_STATUS as a SiK radio inserts it (unsigned, sysid 51): ``txbuf`` the free
    share of its buffer (%), ``rxerrors`` the packets it lost (wraps at 65536)."""
    msg = m.RadioStatus(
        RADIO_RSSI, RADIO_RSSI, txbuf, RADIO_NOISE, RADIO_NOISE, rxerrors & 0xFFFF, 0
    )
    frame: bytes = msg.pack(mav)
    mav.seq = (mav.seq + 1) % 256
    return frame


@dataclass
class DirectionStats:
    """Counts of one direction, in datagrams."""

    received: int = 0
    dropped: int = 0
    duplicated: int = 0
    """Extra copies made."""
    corrupted: int = 0
    reordered: int = 0
    """Datagrams sent at once, ahead of those waiting out the delay."""
    sent: int = 0
    """Datagrams handed to the socket (copies included)."""
    overflowed: int = 0
    """Datagrams dropped because the line's buffer was full (with a line rate)."""
    line_bytes: int = 0
    """Bytes the line carried (with a line rate)."""

    @property
    def loss_percent(self) -> float:
        """Share of the datagrams received that were dropped, in percent."""
        return 100.0 * self.dropped / self.received if self.received else 0.0

    def describe(self) -> str:
        line = f", {self.overflowed} overflowed the line's buffer" if self.line_bytes else ""
        return (
            f"{self.received} received, {self.dropped} dropped ({self.loss_percent:.1f} %),"
            f" {self.duplicated} duplicated, {self.corrupted} corrupted,"
            f" {self.reordered} reordered, {self.sent} sent{line}"
        )


class Impairer:
    """The impairments of one direction applied to datagrams, from a seeded generator.

    :meth:`admit` says, for one datagram received at clock time ``now`` (s), which
    datagrams to send and when: nothing (dropped), the datagram, or two copies, each
    possibly corrupted, each at its own time. The same seed and the same datagrams give
    the same decisions.
    """

    def __init__(self, impairments: Impairments, rng: random.Random):
        self.impairments = impairments
        self._rng = rng
        self.stats = DirectionStats()

    def admit(self, data: bytes, now: float) -> list[tuple[float, bytes]]:
        imp = self.impairments
        rng = self._rng
        stats = self.stats
        stats.received += 1
        if imp.loss and rng.random() < imp.loss:
            stats.dropped += 1
            return []
        copies = 1
        if imp.duplicate and rng.random() < imp.duplicate:
            copies = 2
            stats.duplicated += 1
        out: list[tuple[float, bytes]] = []
        for _ in range(copies):
            payload = data
            if imp.corrupt and data and rng.random() < imp.corrupt:
                bit = rng.randrange(8 * len(data))
                flipped = bytearray(data)
                flipped[bit >> 3] ^= 1 << (bit & 7)
                payload = bytes(flipped)
                stats.corrupted += 1
            if imp.reorder and rng.random() < imp.reorder:
                at = now
                stats.reordered += 1
            else:
                at = now + imp.delay_s + (rng.uniform(0.0, imp.jitter_s) if imp.jitter_s else 0.0)
            out.append((at, payload))
        return out


class _Client:
    """One client of the proxy and the socket that speaks for it to the service."""

    __slots__ = ("addr", "last_seen", "sock")

    def __init__(self, addr: Any, sock: socket.socket, now: float):
        self.addr = addr
        self.sock = sock
        self.last_seen = now


def _udp_socket(family: int) -> socket.socket:
    sock = socket.socket(family, socket.SOCK_DGRAM)
    sock.setblocking(False)
    return sock


class NetemProxy:
    """:class:`Impairer` on loopback sockets: clients send to :attr:`port`, the service
    is at ``upstream`` (host, port).

    ``up`` impairs what clients send, ``down`` (the same as ``up`` if None) what the
    service sends back; ``line`` gives both directions a line rate and buffer, and
    ``radio_status`` makes the proxy insert RADIO_STATUS both ways as a pair of SiK radios
    do (module docstring). ``listen`` is the address to bind (loopback, and a port the system
    chooses, unless told otherwise). ``seed`` seeds both directions' generators. Runs a
    thread from construction until :meth:`stop` (or the end of a ``with`` block).
    Raises NetemError if an address cannot be resolved or bound.
    """

    def __init__(
        self,
        upstream: tuple[str, int],
        up: Impairments,
        down: Impairments | None = None,
        *,
        listen: tuple[str, int] = ("127.0.0.1", 0),
        seed: int | str = 0,
        clock: Clock = time.monotonic,
        line: LineRate | None = None,
        radio_status: bool = False,
    ):
        self._clock = clock
        self.line = line
        self._up_line = line.line() if line is not None else None
        self._down_line = line.line() if line is not None else None
        self._radio_status = radio_status
        # Each radio's own MAVLink sequence: the robot's side and the clients' side.
        self._radio_mav = (
            m.MAVLink(None, m.RADIO_SYSID, m.RADIO_COMPID),
            m.MAVLink(None, m.RADIO_SYSID, m.RADIO_COMPID),
        )
        self._status_due = clock()
        self.upstream: Any
        try:
            family, _, _, _, self.upstream = socket.getaddrinfo(
                upstream[0], upstream[1], 0, socket.SOCK_DGRAM
            )[0]
            listen_family, _, _, _, listen_addr = socket.getaddrinfo(
                listen[0], listen[1], 0, socket.SOCK_DGRAM
            )[0]
        except (socket.gaierror, UnicodeError) as exc:
            raise NetemError(f"cannot resolve {upstream[0]!r} or {listen[0]!r}: {exc}") from None
        self._family = family
        front = _udp_socket(listen_family)
        try:
            front.bind(listen_addr)
        except OSError as exc:
            front.close()
            raise NetemError(
                f"cannot listen on {listen[0]}:{listen[1]}: {exc.strerror or exc}"
            ) from None
        self.front = front
        self.host, self.port = front.getsockname()[:2]
        self.up = Impairer(up, random.Random(f"{seed}:up"))
        self.down = Impairer(down if down is not None else up, random.Random(f"{seed}:down"))
        self._clients: dict[Any, _Client] = {}
        self._by_fd: dict[int, _Client] = {}
        # (due clock s, tie-break, socket, address or None for a connected socket, data)
        self._due: list[tuple[float, int, socket.socket, Any, bytes]] = []
        self._order = itertools.count()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._sel = selectors.DefaultSelector()
        self._sel.register(front, selectors.EVENT_READ)
        self._thread = threading.Thread(target=self._run, name="netem", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        """What a client opens to go through the proxy (``udpout:HOST:PORT``)."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"udpout:{host}:{self.port}"

    def stats(self) -> dict[str, DirectionStats]:
        """A snapshot of both directions' counts: ``{"up": ..., "down": ...}``."""
        with self._lock:
            return {"up": copy.copy(self.up.stats), "down": copy.copy(self.down.stats)}

    def clients(self) -> int:
        with self._lock:
            return len(self._clients)

    def send_to_clients(self, data: bytes) -> int:
        """Send ``data`` to every client now, as if from the service, past the
        impairments (a test's way to put garbage into a client). Returns how many."""
        with self._lock:
            addrs = [c.addr for c in self._clients.values()]
        sent = 0
        for addr in addrs:
            try:
                self.front.sendto(data, addr)
                sent += 1
            except OSError:
                pass  # a full buffer: UDP loses it
        return sent

    # -- the thread --------------------------------------------------------------------------

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                with self._lock:
                    wait = 0.05
                    if self._radio_status:
                        wait = min(wait, max(self._status_due - self._clock(), 0.0))
                    if self._due:
                        wait = min(wait, max(self._due[0][0] - self._clock(), 0.0))
                events = self._sel.select(wait)
                with self._lock:
                    now = self._clock()
                    for key, _ in events:
                        if key.fileobj is self.front:
                            self._from_clients(now)
                        else:
                            client = self._by_fd.get(key.fd)
                            if client is not None:
                                self._from_service(client, now)
                    self._send_due(self._clock())
                    self._forget_idle(now)
                    if self._radio_status and now >= self._status_due:
                        self._status_due = now + RADIO_STATUS_PERIOD_S
                        self._send_radio_status(now)
        finally:
            self._sel.close()

    def _from_clients(self, now: float) -> None:
        for _ in range(_BURST):
            try:
                data, addr = self.front.recvfrom(_READ_SIZE)
            except BlockingIOError:
                return
            except OSError:
                continue  # an ICMP error from an earlier reply: the datagram is gone
            client = self._clients.get(addr) or self._new_client(addr, now)
            if client is None:
                continue
            client.last_seen = now
            leaves = self._through_line(self._up_line, self.up.stats, data, now)
            if leaves is None:
                continue
            for at, payload in self.up.admit(data, leaves):
                heapq.heappush(self._due, (at, next(self._order), client.sock, None, payload))

    def _new_client(self, addr: Any, now: float) -> _Client | None:
        if len(self._clients) >= MAX_CLIENTS:
            return None
        sock = _udp_socket(self._family)
        try:
            sock.connect(self.upstream)
        except OSError:
            sock.close()
            return None
        client = _Client(addr, sock, now)
        self._clients[addr] = client
        self._by_fd[sock.fileno()] = client
        self._sel.register(sock, selectors.EVENT_READ)
        return client

    def _from_service(self, client: _Client, now: float) -> None:
        for _ in range(_BURST):
            try:
                data = client.sock.recv(_READ_SIZE)
            except BlockingIOError:
                return
            except OSError:
                continue  # the service's port is closed (it restarts, say)
            leaves = self._through_line(self._down_line, self.down.stats, data, now)
            if leaves is None:
                continue
            for at, payload in self.down.admit(data, leaves):
                heapq.heappush(self._due, (at, next(self._order), self.front, client.addr, payload))

    @staticmethod
    def _through_line(
        line: Line | None, stats: DirectionStats, data: bytes, now: float
    ) -> float | None:
        """When ``data`` has crossed the line (``now`` without one), or None if the
        line's buffer is full and it is dropped."""
        if line is None:
            return now
        leaves = line.admit(len(data), now)
        if leaves is None:
            stats.overflowed += 1
        else:
            stats.line_bytes += len(data)
        return leaves

    def line_fill(self) -> dict[str, int]:
        """Bytes in each direction's line buffer now (0 without a line rate)."""
        with self._lock:
            now = self._clock()
            return {
                "up": self._up_line.fill(now) if self._up_line is not None else 0,
                "down": self._down_line.fill(now) if self._down_line is not None else 0,
            }

    def _send_radio_status(self, now: float) -> None:
        # The robot's radio reports the buffer of what the robot sends (down) and what it
        # lost of what came to it (up); the clients' radio the other way round.
        def txbuf(line: Line | None) -> int:
            return line.free_percent(now) if line is not None else 100

        to_service = radio_status_frame(
            self._radio_mav[0], txbuf(self._down_line), self.up.stats.dropped
        )
        to_clients = radio_status_frame(
            self._radio_mav[1], txbuf(self._up_line), self.down.stats.dropped
        )
        for client in self._clients.values():
            try:
                client.sock.send(to_service)
                self.front.sendto(to_clients, client.addr)
            except OSError:
                pass  # a full buffer or a vanished peer: the next report comes in a second

    def _send_due(self, now: float) -> None:
        due = self._due
        while due and due[0][0] <= now:
            _, _, sock, addr, data = heapq.heappop(due)
            direction = self.up if addr is None else self.down
            try:
                if addr is None:
                    sock.send(data)
                else:
                    sock.sendto(data, addr)
            except OSError:
                continue  # a full buffer or a vanished peer: UDP loses it, as a radio would
            direction.stats.sent += 1

    def _forget_idle(self, now: float) -> None:
        for addr in [a for a, c in self._clients.items() if now - c.last_seen > CLIENT_IDLE_S]:
            self._drop_client(self._clients[addr])

    def _drop_client(self, client: _Client) -> None:
        self._clients.pop(client.addr, None)
        self._by_fd.pop(client.sock.fileno(), None)
        self._sel.unregister(client.sock)
        client.sock.close()

    # -- lifetime --------------------------------------------------------------------------

    def stop(self, timeout: float = 5.0) -> None:
        """Stop the thread and close every socket. Idempotent."""
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout)
            if self._thread.is_alive():
                raise NetemError(f"the netem thread did not stop within {timeout:g} s")
        with self._lock:
            for client in list(self._clients.values()):
                client.sock.close()
            self._clients.clear()
            self._by_fd.clear()
            self._due.clear()
        self.front.close()

    def __enter__(self) -> NetemProxy:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()


# -- command line ------------------------------------------------------------------------------


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        # One line, as every command of the project reports bad input.
        self.exit(2, f"netem: error: {message} (see --help)\n")


def _address(text: str, *, any_port: bool) -> tuple[str, int]:
    host, sep, port = text.strip().rpartition(":")
    host = host.strip("[]")
    low = 0 if any_port else 1
    if not sep or not host or not port.isascii() or not port.isdigit():
        raise argparse.ArgumentTypeError(f"{text!r} is not HOST:PORT")
    if not low <= int(port) <= 65535:
        raise argparse.ArgumentTypeError(f"port {port} of {text!r} is not from {low} to 65535")
    return host, int(port)


def _percent(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(value) and 0.0 <= value <= 100.0):
        raise argparse.ArgumentTypeError(f"{text} is not a percentage from 0 to 100")
    return value / 100.0


def _millis(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(value) and 0.0 <= value <= 1000 * MAX_DELAY_S):
        raise argparse.ArgumentTypeError(f"{text} ms is not from 0 to {1000 * MAX_DELAY_S:g}")
    return value / 1000.0


def _rate(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(
            f"{text} bytes/s: a line carries more than nothing (a 57,600-baud radio: 5760)"
        )
    return value


def _queue(text: str) -> int:
    if not text.strip().isascii() or not text.strip().isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number of bytes, at least 1")
    return int(text)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="python -m protocol.netem",
        description="Relay UDP datagrams between clients and a service, losing, delaying,"
        " duplicating, reordering and corrupting them. Clients send to the port it prints.",
    )
    p.add_argument(
        "--to",
        required=True,
        type=lambda t: _address(t, any_port=False),
        metavar="HOST:PORT",
        help="the service (a robot's udpin endpoint)",
    )
    p.add_argument(
        "--listen",
        default=("127.0.0.1", 0),
        type=lambda t: _address(t, any_port=True),
        metavar="HOST:PORT",
        help="where clients send (default 127.0.0.1:0, a free port)",
    )
    p.add_argument(
        "--loss",
        type=_percent,
        default=0.0,
        metavar="PCT",
        help="drop this share of datagrams, each way",
    )
    p.add_argument(
        "--delay", type=_millis, default=0.0, metavar="MS", help="delay every datagram by this much"
    )
    p.add_argument(
        "--jitter",
        type=_millis,
        default=0.0,
        metavar="MS",
        help="and by up to this much more, uniformly (datagrams then overtake)",
    )
    p.add_argument(
        "--duplicate",
        type=_percent,
        default=0.0,
        metavar="PCT",
        help="send this share of datagrams twice",
    )
    p.add_argument(
        "--reorder",
        type=_percent,
        default=0.0,
        metavar="PCT",
        help="send this share at once, ahead of the delayed ones (needs --delay)",
    )
    p.add_argument(
        "--corrupt",
        type=_percent,
        default=0.0,
        metavar="PCT",
        help="flip one random bit in this share of datagrams",
    )
    p.add_argument(
        "--rate",
        type=_rate,
        default=None,
        metavar="BYTES/S",
        help="carry at most this many bytes a second each way, as a radio (baud / 10)",
    )
    p.add_argument(
        "--queue",
        type=_queue,
        default=None,
        metavar="BYTES",
        help="the radio's buffer before the line (needs --rate; default half a second of it)",
    )
    p.add_argument(
        "--radio-status",
        action="store_true",
        help="insert RADIO_STATUS once a second each way, as a SiK radio (sysid 51)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the random decisions")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the emulator until SIGINT or SIGTERM; print both directions' counts at the end."""
    args = _parser().parse_args(argv)
    if args.reorder and not args.delay:
        print("netem: error: --reorder needs a --delay for datagrams to overtake", file=sys.stderr)
        return 2
    if args.queue is not None and args.rate is None:
        print("netem: error: --queue is the buffer of a --rate line: give --rate", file=sys.stderr)
        return 2
    impairments = Impairments(
        args.loss, args.delay, args.jitter, args.duplicate, args.reorder, args.corrupt
    )
    line = LineRate(args.rate, args.queue) if args.rate is not None else None
    with stop_on_signals() as stop:
        try:
            proxy = NetemProxy(
                args.to,
                impairments,
                listen=args.listen,
                seed=args.seed,
                line=line,
                radio_status=args.radio_status,
            )
        except NetemError as exc:
            print(f"netem: error: {exc}", file=sys.stderr)
            return 3
        to = f"{args.to[0]}:{args.to[1]}"
        through = impairments.describe()
        if line is not None:
            through += f", {line.describe()}"
        if args.radio_status:
            through += ", RADIO_STATUS each second"
        print(
            f"netem: clients reach {to} at {proxy.url} through {through} (seed {args.seed})",
            flush=True,
        )
        try:
            stop.wait()
        finally:
            proxy.stop()
        stats = proxy.stats()
        print(f"netem: up (to {to}): {stats['up'].describe()}")
        print(f"netem: down (to the clients): {stats['down'].describe()}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
