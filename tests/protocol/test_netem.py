"""The lossy link emulator: its decisions against their closed-form statistics, and the
proxy and its command line over real loopback sockets.

Counts are checked against binomial bounds (five standard deviations: a seeded run that
fails them is a real bias, not bad luck); the proxy against an echo server that sees
each client as its own peer.
"""

from __future__ import annotations

import math
import random
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator

import pytest

from protocol.netem import Impairer, Impairments, LineRate, NetemError, NetemProxy

N = 20_000


def within_binomial(count: int, n: int, p: float) -> bool:
    return abs(count - n * p) <= 5 * math.sqrt(n * p * (1 - p)) + 1


def test_loss_duplication_and_corruption_follow_their_rates(rng: random.Random) -> None:
    imp = Impairer(Impairments(loss=0.2, duplicate=0.1, corrupt=0.05), rng)
    data = bytes(range(40))
    out = [imp.admit(data, 0.0) for _ in range(N)]
    dropped = sum(1 for o in out if not o)
    doubled = sum(1 for o in out if len(o) == 2)
    copies = [payload for o in out for _, payload in o]
    flipped = [c for c in copies if c != data]
    assert within_binomial(dropped, N, 0.2)
    assert within_binomial(doubled, N - dropped, 0.1)
    assert within_binomial(len(flipped), len(copies), 0.05)
    # netem's corruption: exactly one bit differs.
    for c in flipped:
        assert sum(bin(a ^ b).count("1") for a, b in zip(c, data, strict=True)) == 1
    s = imp.stats
    assert (s.received, s.dropped, s.duplicated, s.corrupted) == (
        N,
        dropped,
        doubled,
        len(flipped),
    )
    assert s.loss_percent == pytest.approx(100 * dropped / N)


def test_delay_and_jitter_are_uniform_and_reorder_skips_them(rng: random.Random) -> None:
    imp = Impairer(Impairments(delay_s=0.1, jitter_s=0.05, reorder=0.25), rng)
    times = [at for _ in range(N) for at, _ in imp.admit(b"x", 10.0)]
    at_once = [t for t in times if t == 10.0]
    delayed = [t - 10.0 for t in times if t != 10.0]
    assert within_binomial(len(at_once), N, 0.25)
    assert imp.stats.reordered == len(at_once)
    assert all(0.1 <= d <= 0.15 for d in delayed)
    # U(0.1, 0.15): mean 0.125, standard deviation 0.05 / sqrt(12).
    sd = 0.05 / math.sqrt(12) / math.sqrt(len(delayed))
    assert abs(sum(delayed) / len(delayed) - 0.125) < 5 * sd


def test_the_same_seed_gives_the_same_decisions() -> None:
    settings = Impairments(loss=0.3, jitter_s=0.05, duplicate=0.1, corrupt=0.1)
    a, b = Impairer(settings, random.Random(7)), Impairer(settings, random.Random(7))
    frames = [bytes([k % 256]) * 20 for k in range(500)]
    assert [a.admit(f, k * 0.01) for k, f in enumerate(frames)] == [
        b.admit(f, k * 0.01) for k, f in enumerate(frames)
    ]


@pytest.mark.parametrize(
    ("field", "value"),
    [("loss", 1.5), ("duplicate", -0.1), ("corrupt", math.nan), ("delay_s", 11.0)],
)
def test_bad_settings_are_refused(field: str, value: float) -> None:
    with pytest.raises(NetemError, match=field):
        Impairments(**{field: value})


class Echo:
    """A UDP service that answers every datagram with its peer's address and the data."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port: int = self.sock.getsockname()[1]
        self.peers: set[tuple[str, int]] = set()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            self.peers.add(addr)
            self.sock.sendto(data, addr)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5)
        assert not self._thread.is_alive()
        self.sock.close()


@pytest.fixture
def echo() -> Iterator[Echo]:
    server = Echo()
    yield server
    server.stop()


def client_socket() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    sock.settimeout(1.0)
    return sock


def collect(sock: socket.socket, until: float) -> list[bytes]:
    got: list[bytes] = []
    while time.monotonic() < until:
        try:
            got.append(sock.recv(65536))
        except TimeoutError:
            break
    return got


def test_the_proxy_jitters_and_keeps_each_client_apart(echo: Echo, seed: int) -> None:
    with NetemProxy(("127.0.0.1", echo.port), Impairments(jitter_s=0.03), seed=seed) as proxy:
        a, b = client_socket(), client_socket()
        with a, b:
            for k in range(300):
                a.sendto(b"a%04d" % k, ("127.0.0.1", proxy.port))
                b.sendto(b"b%04d" % k, ("127.0.0.1", proxy.port))
                time.sleep(0.0005)
            got_a = collect(a, time.monotonic() + 5)
            got_b = collect(b, time.monotonic() + 5)
        assert sorted(got_a) == [b"a%04d" % k for k in range(300)]  # nothing lost
        assert sorted(got_b) == [b"b%04d" % k for k in range(300)]
        assert got_a != sorted(got_a)  # 30 ms of jitter against 1 ms spacing: overtaking
        assert len(echo.peers) == 2 and proxy.clients() == 2
        stats = proxy.stats()
        assert stats["up"].sent == stats["down"].received == 600
        assert stats["down"].sent == 600


def test_the_proxy_duplicates_and_drops_each_way(echo: Echo, seed: int) -> None:
    settings = Impairments(loss=0.5, duplicate=1.0)
    with NetemProxy(("127.0.0.1", echo.port), settings, seed=seed) as proxy:
        with client_socket() as c:
            for k in range(400):
                c.sendto(b"%04d" % k, ("127.0.0.1", proxy.port))
                time.sleep(0.0005)
            got = collect(c, time.monotonic() + 5)
        stats = proxy.stats()
    up, down = stats["up"], stats["down"]
    assert up.received == 400 and within_binomial(up.dropped, 400, 0.5)
    assert up.sent == 2 * (400 - up.dropped)  # every datagram that passed went twice
    assert down.received == up.sent
    assert len(got) == down.sent == 2 * (down.received - down.dropped)


def run_netem(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "protocol.netem", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def test_the_command_line_relays_until_interrupted_and_counts(echo: Echo, seed: int) -> None:
    proc = run_netem("--to", f"127.0.0.1:{echo.port}", "--loss", "30", "--seed", str(seed))
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        found = re.search(r"at udpout:127\.0\.0\.1:(\d+) through loss 30 %", line)
        assert found, line
        with client_socket() as c:
            for k in range(200):
                c.sendto(b"%04d" % k, ("127.0.0.1", int(found.group(1))))
                time.sleep(0.001)
            got = collect(c, time.monotonic() + 3)
    finally:
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    up = re.search(r"up \(to [^)]*\): 200 received, (\d+) dropped", out)
    down = re.search(r"down \(to the clients\): (\d+) received, (\d+) dropped", out)
    assert up and down, out
    assert int(down.group(1)) == 200 - int(up.group(1))
    assert len(got) == int(down.group(1)) - int(down.group(2))


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--loss", "20"], "--to"),
        (["--to", "127.0.0.1:9", "--loss", "120"], "percentage"),
        (["--to", "nowhere"], "HOST:PORT"),
        (["--to", "127.0.0.1:9", "--reorder", "10"], "--delay"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(args: list[str], says: str) -> None:
    proc = run_netem(*args)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("netem: error:") and says in lines[0], err


# -- a line rate and a radio's RADIO_STATUS ------------------------------------------------


def test_a_line_rate_carries_no_more_than_its_bytes_and_overflows_its_buffer(echo: Echo) -> None:
    line = LineRate(2000.0, queue=1000)
    with NetemProxy(("127.0.0.1", echo.port), Impairments(), line=line) as proxy:
        with client_socket() as c:
            start = time.monotonic()
            for k in range(30):  # 3000 bytes at once: the buffer holds 1000
                c.sendto(b"%04d" % k + bytes(96), ("127.0.0.1", proxy.port))
            got: list[tuple[float, bytes]] = []
            while len(got) < 10:
                data = c.recv(65536)
                got.append((time.monotonic() - start, data))
        stats = proxy.stats()
    assert [d[:4] for _, d in got] == [b"%04d" % k for k in range(10)]  # the first, in order
    assert stats["up"].overflowed == 20 and stats["up"].line_bytes == 1000
    # The k-th datagram has crossed the line up (and back down) no earlier than the line
    # allows: k * 100 bytes at 2000 bytes/s. A slow machine only makes it later.
    for k, (at, _) in enumerate(got):
        assert at >= (k + 1) * 100 / 2000.0 + 100 / 2000.0 - 1e-3


def test_radio_status_reports_the_buffer_and_the_losses_as_a_sik_radio(echo: Echo) -> None:
    from protocol.endpoint import Endpoint
    from protocol.links import open_link

    line = LineRate(4000.0, queue=2000)
    settings = Impairments(loss=0.5)
    with NetemProxy(
        ("127.0.0.1", echo.port), settings, line=line, radio_status=True, seed=3
    ) as proxy:
        link = open_link(proxy.url)
        client = Endpoint(link, 255, 190)
        try:
            status = []
            deadline = time.monotonic() + 10  # a hang guard only
            while not status:
                assert time.monotonic() < deadline, "no RADIO_STATUS came"
                # 100 bytes each 10 ms, more than the line carries: its buffer fills.
                link.send(bytes(100))
                status = [
                    (p, msg) for p, msg in client.poll(0.01) if msg.get_type() == "RADIO_STATUS"
                ]
        finally:
            link.close()
        stats = proxy.stats()
    _, msg = status[0]
    assert (msg.get_srcSystem(), msg.get_srcComponent()) == (51, 68)
    assert not msg._signed  # a radio does not sign
    assert 0 <= msg.txbuf < 100  # what the client sent waits in its radio's buffer
    assert msg.rxerrors <= stats["down"].dropped and msg.fixed == 0
    assert msg.rssi == msg.remrssi == 180


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--to", "127.0.0.1:9", "--rate", "0"], "--rate"),
        (["--to", "127.0.0.1:9", "--rate", "-5"], "more than nothing"),
        (["--to", "127.0.0.1:9", "--rate", "nan"], "more than nothing"),
        (["--to", "127.0.0.1:9", "--queue", "100"], "--rate"),
        (["--to", "127.0.0.1:9", "--rate", "5760", "--queue", "0"], "whole number"),
    ],
)
def test_a_line_rate_of_nothing_is_one_line_and_exit_2(args: list[str], says: str) -> None:
    test_bad_input_is_one_line_and_exit_2(args, says)


def test_the_command_line_says_its_line_rate(echo: Echo) -> None:
    proc = run_netem("--to", f"127.0.0.1:{echo.port}", "--rate", "5760", "--radio-status")
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        assert "5760 bytes/s each way behind 2880 bytes of buffer" in line, line
        assert "RADIO_STATUS each second" in line, line
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=10)
    assert proc.returncode == 0
