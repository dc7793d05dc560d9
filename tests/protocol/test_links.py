"""Links on real loopback sockets and real ptys: URLs, peers, reconnects, back-pressure."""

from __future__ import annotations

import contextlib
import os
import socket
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from protocol.endpoint import Endpoint
from protocol.errors import LinkError, UrlError
from protocol.links import Link, LinkSpec, Peer, open_link, open_pty_pair, parse_url
from protocol.links.url import MAX_BAUD
from protocol.messages import Attitude, Heartbeat, Message, message_classes


def wait_for(
    condition: Callable[[], bool], pump: Callable[[], object], limit: float = 10.0
) -> None:
    """Call ``pump`` until ``condition`` holds; fail after ``limit`` s (a hang guard only)."""
    deadline = time.monotonic() + limit
    while not condition():
        assert time.monotonic() < deadline, "condition not reached"
        pump()


def drain(link: Link, into: list[tuple[Peer, bytes]], timeout: float = 0.02) -> None:
    into.extend(link.recv(timeout))


@pytest.fixture
def links() -> Iterator[Callable[[str], Link]]:
    """open_link, with every link closed at the end of the test."""
    opened: list[Link] = []

    def make(url: str) -> Link:
        link = open_link(url)
        opened.append(link)
        return link

    yield make
    for link in opened:
        link.close()


def port_of(link: Link) -> int:
    return int(link.url.rpartition(":")[2])


# -- URLs ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("url", "spec"),
    [
        ("udpin:127.0.0.1:14550", LinkSpec("udpin", "127.0.0.1", 14550)),
        ("udpin::14550", LinkSpec("udpin", "127.0.0.1", 14550)),  # loopback unless told
        ("tcpin::5760", LinkSpec("tcpin", "127.0.0.1", 5760)),
        ("udp:0.0.0.0:14550", LinkSpec("udpin", "0.0.0.0", 14550)),
        ("udpout:localhost:14550", LinkSpec("udpout", "localhost", 14550)),
        ("tcp:10.0.0.2:5760", LinkSpec("tcp", "10.0.0.2", 5760)),
        ("tcpin:127.0.0.1:0", LinkSpec("tcpin", "127.0.0.1", 0)),
        ("UDPOUT:[::1]:14550", LinkSpec("udpout", "::1", 14550)),
        ("/dev/ttyUSB0,57600", LinkSpec("serial", device="/dev/ttyUSB0", baud=57600)),
        ("/dev/ttyACM0,921600", LinkSpec("serial", device="/dev/ttyACM0", baud=921600)),
        ("/dev/ttyS1", LinkSpec("serial", device="/dev/ttyS1", baud=57600)),
        ("COM3,115200", LinkSpec("serial", device="COM3", baud=115200)),
    ],
)
def test_parse_url_accepts_the_pymavlink_forms(url: str, spec: LinkSpec) -> None:
    assert parse_url(url) == spec
    assert parse_url(spec.url) == spec  # the canonical URL parses back to the same link


@pytest.mark.parametrize(
    ("url", "what"),
    [
        ("", "empty"),
        ("udpin:127.0.0.1", "missing :PORT"),
        ("udpout:127.0.0.1:abc", "port 'abc'"),
        ("udpout:127.0.0.1:70000", "port '70000'"),
        ("udpout::14550", "needs a host"),
        ("tcp:127.0.0.1:0", "needs a port"),
        ("udpot:127.0.0.1:14550", "unknown link type 'udpot'"),
        ("udpout:::1:14550", "brackets"),
        ("/dev/ttyUSB0,fast", "baud rate 'fast'"),
        ("/dev/ttyUSB0,0", "baud rate '0'"),
        ("ttyUSB0", "not a link URL"),
        # Digits to str.isdigit, but not ASCII ones: int() refuses '²' and reads '٣' as 3.
        ("udpin:127.0.0.1:²", "port '²'"),
        ("udpin:127.0.0.1:٣", "port '٣'"),
        ("tcp:127.0.0.1:5７60", "port '5７60'"),
        ("/dev/ttyUSB0,５7600", "baud rate '５7600'"),
        ("/dev/ttyUSB0,²", "baud rate '²'"),
        ("COM٣", "not a link URL"),
    ],
)
def test_malformed_urls_raise_one_clear_line(url: str, what: str) -> None:
    with pytest.raises(LinkError) as info:
        parse_url(url)
    message = str(info.value)
    assert "\n" not in message
    assert repr(url) in message and what in message
    assert "udpin:HOST:PORT" in message and "/dev/ttyUSB0,57600" in message


def test_a_baud_rate_beyond_what_a_serial_port_takes_is_a_malformed_url() -> None:
    # On a real pty pair: the largest rate the serial layer takes opens; one beyond it
    # is refused by the parser (a UrlError, one line), not by pyserial's OverflowError.
    master, path = open_pty_pair()
    try:
        link = open_link(f"{path},{MAX_BAUD}")
        link.close()
        for baud in (MAX_BAUD + 1, 4_000_000_000, 99999999999999999999):
            with pytest.raises(UrlError, match=rf"baud rate {baud} is beyond what a serial port"):
                open_link(f"{path},{baud}")
    finally:
        master.close()


# -- errors when opening -------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["udpin", "tcpin"])
def test_port_in_use(links: Callable[[str], Link], kind: str) -> None:
    first = links(f"{kind}:127.0.0.1:0")
    url = f"{kind}:127.0.0.1:{port_of(first)}"
    with pytest.raises(LinkError, match=rf"^cannot listen on {url}: address already in use$"):
        open_link(url)


def test_missing_serial_device(tmp_path: Path) -> None:
    device = tmp_path / "ttyUSB9"
    with pytest.raises(LinkError) as info:
        open_link(f"{device},57600")
    assert str(info.value) == f"cannot open serial device {device}: no such file or directory"


def test_unresolvable_host() -> None:
    # A name the IDNA codec refuses fails before any resolver is asked: tests send
    # nothing beyond loopback, not even a DNS query.
    with pytest.raises(LinkError, match=r"^cannot resolve host 'x\.\.y'"):
        open_link("udpout:x..y:14550")


def _open_fds() -> int:
    return len(os.listdir("/proc/self/fd"))


@pytest.mark.parametrize(
    ("url", "times"),
    [
        # Names the IDNA codec refuses: no DNS query leaves the machine.
        ("tcp:x..y:1", 50),
        ("udpout:x..y:1", 50),
        ("udpin:x..y:0", 50),
        ("tcpin:x..y:0", 50),
    ],
)
def test_failed_opens_leak_no_descriptors(url: str, times: int) -> None:
    with pytest.raises(LinkError):
        open_link(url)  # once first: a resolver may open what it keeps
    before = _open_fds()
    for _ in range(times):
        with pytest.raises(LinkError, match="cannot resolve host"):
            open_link(url)
    assert _open_fds() == before


@pytest.mark.parametrize("kind", ["udpin", "tcpin"])
def test_a_port_in_use_leaks_no_descriptors(links: Callable[[str], Link], kind: str) -> None:
    url = f"{kind}:127.0.0.1:{port_of(links(f'{kind}:127.0.0.1:0'))}"
    before = _open_fds()
    for _ in range(50):
        with pytest.raises(LinkError, match="address already in use"):
            open_link(url)
    assert _open_fds() == before


def _open_as_nobody(url: str) -> str:
    """The LinkError message of open_link(url) in a child process running as 'nobody'."""
    read_end, write_end = os.pipe()
    pid = os.fork()
    if pid == 0:  # child: drop root, try, report, exit without running any cleanup
        try:
            os.close(read_end)
            os.setgid(65534)
            os.setuid(65534)
            try:
                open_link(url).close()
                message = "opened"
            except LinkError as exc:
                message = str(exc)
            os.write(write_end, message.encode())
        finally:
            os._exit(0)
    os.close(write_end)
    try:
        with os.fdopen(read_end, "rb") as pipe:
            message = pipe.read().decode()
    finally:
        deadline = time.monotonic() + 10
        while os.waitpid(pid, os.WNOHANG) == (0, 0):
            if time.monotonic() > deadline:
                os.kill(pid, 9)
                os.waitpid(pid, 0)
                break
            time.sleep(0.01)
    return message


def test_serial_permission_denied(tmp_path: Path) -> None:
    device = tmp_path / "ttyS9"
    device.write_bytes(b"")
    device.chmod(0)
    url = f"{device},57600"
    if os.geteuid() == 0:  # root opens anything: try as an ordinary user
        message = _open_as_nobody(url)
    else:
        with pytest.raises(LinkError) as info:
            open_link(url)
        message = str(info.value)
    assert message.startswith(f"cannot open serial device {device}: permission denied")


# -- UDP: one robot endpoint, several ground stations --------------------------------------


def test_udpin_serves_two_clients(links: Callable[[str], Link]) -> None:
    robot = links("udpin:127.0.0.1:0")
    target = f"udpout:127.0.0.1:{port_of(robot)}"
    a, b = links(target), links(target)
    a.send(b"hello from a")
    b.send(b"hello from b")
    got: list[tuple[Peer, bytes]] = []
    wait_for(lambda: len(got) == 2, lambda: drain(robot, got))
    by_data = {data: peer for peer, data in got}
    peer_a, peer_b = by_data[b"hello from a"], by_data[b"hello from b"]
    assert peer_a != peer_b and set(robot.peers()) == {peer_a, peer_b}

    robot.send(b"telemetry")  # broadcast
    robot.send(b"reply to a", peer_a)
    robot.send(b"reply to b", peer_b)
    got_a: list[tuple[Peer, bytes]] = []
    got_b: list[tuple[Peer, bytes]] = []
    wait_for(lambda: len(got_a) == 2, lambda: drain(a, got_a))
    wait_for(lambda: len(got_b) == 2, lambda: drain(b, got_b))
    assert [d for _, d in got_a] == [b"telemetry", b"reply to a"]
    assert [d for _, d in got_b] == [b"telemetry", b"reply to b"]
    assert a.recv(0.05) == [] and b.recv(0.05) == []


def test_udpin_forgets_silent_peers() -> None:
    now = [100.0]
    robot = open_link("udpin:127.0.0.1:0", peer_timeout=10.0, clock=lambda: now[0])
    client = open_link(f"udpout:127.0.0.1:{port_of(robot)}")
    try:
        client.send(b"x")
        got: list[tuple[Peer, bytes]] = []
        wait_for(lambda: len(got) == 1, lambda: drain(robot, got))
        assert robot.peers() == [got[0][0]]
        now[0] += 9.0
        assert robot.peers() == [got[0][0]]
        now[0] += 2.0
        assert robot.peers() == []
        robot.send(b"to nobody")  # no peer left: nothing to send to, nothing raised
        robot.send(b"to a forgotten peer", got[0][0])
        assert robot.dropped_bytes == len(b"to a forgotten peer")
    finally:
        client.close()
        robot.close()


def test_udp_endpoints_broadcast_to_all_and_reply_to_one(links: Callable[[str], Link]) -> None:
    robot_link = links("udpin:127.0.0.1:0")
    robot = Endpoint(robot_link, 1, 1)
    target = f"udpout:127.0.0.1:{port_of(robot_link)}"
    gcs_a = Endpoint(links(target), 255, 190)
    gcs_b = Endpoint(links(target), 254, 190)
    beat = Heartbeat(6, 8, 0, 0, 4, 3)
    gcs_a.send(beat)
    gcs_b.send(beat)
    heard: list[tuple[Peer, Message]] = []
    wait_for(lambda: len(heard) == 2, lambda: heard.extend(robot.poll(0.02)))
    peer_of = {msg.get_srcSystem(): peer for peer, msg in heard}

    robot.send(Attitude(1, 0.0, -0.1, 0.0, 0.0, 0.0, 0.0))
    robot.send(Attitude(2, 0.0, -0.2, 0.0, 0.0, 0.0, 0.0), peer_of[255])
    robot.send(Attitude(3, 0.0, -0.3, 0.0, 0.0, 0.0, 0.0), peer_of[254])
    for gcs, mine in ((gcs_a, 2), (gcs_b, 3)):
        got: list[tuple[Peer, Message]] = []
        wait_for(lambda got=got: len(got) == 2, lambda gcs=gcs, got=got: got.extend(gcs.poll(0.02)))
        assert [m.time_boot_ms for _, m in got] == [1, mine]
    stats = robot.stats()
    assert stats[peer_of[255]].frames_out == 2 and stats[peer_of[254]].frames_out == 2
    assert stats[peer_of[255]].frames_ok == 1


# -- TCP -----------------------------------------------------------------------------------


def test_tcpin_accepts_many_connections(links: Callable[[str], Link]) -> None:
    server = links("tcpin:127.0.0.1:0")
    target = f"tcp:127.0.0.1:{port_of(server)}"
    clients = [links(target) for _ in range(3)]
    got: list[tuple[Peer, bytes]] = []
    for k, client in enumerate(clients):
        wait_for(
            lambda c=client: bool(c.peers()), lambda c=client: (c.recv(0.01), drain(server, got, 0))
        )
        client.send(f"client {k}".encode())
    wait_for(lambda: len(got) == 3, lambda: drain(server, got))
    assert len(server.peers()) == 3
    server.send(b"all")
    server.send(b"only 1", got[[d for _, d in got].index(b"client 1")][0])
    for k, client in enumerate(clients):
        want = b"all" + (b"only 1" if k == 1 else b"")
        data = bytearray()
        wait_for(
            lambda d=data, w=want: len(d) >= len(w),
            lambda c=client, d=data: d.extend(b"".join(x for _, x in c.recv(0.02))),
        )
        assert bytes(data) == want


def test_tcp_client_reconnects_when_the_server_comes_back() -> None:
    server = open_link("tcpin:127.0.0.1:0")
    url = server.url
    client = open_link("tcp:" + url.split(":", 1)[1])
    try:
        got: list[tuple[Peer, bytes]] = []
        wait_for(lambda: bool(client.peers()), lambda: (client.recv(0.01), server.recv(0)))
        client.send(b"first")
        wait_for(lambda: len(got) == 1, lambda: drain(server, got))
        server.close()
        wait_for(lambda: not client.peers(), lambda: client.recv(0.02))
        assert "reconnect" in client.describe() or "connecting" in client.describe()
        client.send(b"lost while down")  # dropped, never blocks, never raises
        assert client.dropped_bytes >= len(b"lost while down")
        for _ in range(5):  # a few failed attempts while nobody listens
            client.recv(0.05)
        server = open_link(url)
        wait_for(lambda: bool(client.peers()), lambda: (client.recv(0.02), server.recv(0)))
        client.send(b"second")
        got.clear()
        wait_for(lambda: len(got) == 1, lambda: drain(server, got))
        assert got[0][1] == b"second"
        server.send(b"back")
        data: list[tuple[Peer, bytes]] = []
        wait_for(lambda: len(data) == 1, lambda: drain(client, data))
        assert data[0][1] == b"back"
    finally:
        client.close()
        server.close()


# -- ptys and serial -----------------------------------------------------------------------


def test_pty_link_both_ways() -> None:
    master, path = open_pty_pair()
    serial_link = open_link(f"{path},115200")
    try:
        robot = Endpoint(master, 1, 1)
        gcs = Endpoint(serial_link, 255, 190)
        # Every byte value must pass unchanged: raw mode, no echo, no CR/LF translation.
        payload = bytes(range(256)) * 4
        serial_link.send(payload)
        got = bytearray()
        wait_for(
            lambda: len(got) >= len(payload),
            lambda: got.extend(b"".join(d for _, d in master.recv(0.02))),
        )
        assert bytes(got) == payload
        assert serial_link.recv(0.05) == []  # nothing echoed back

        for k in range(50):
            robot.send(Attitude(k, 0.0, -0.01 * k, 0.0, 0.0, 0.0, 0.0))
            gcs.send(Heartbeat(6, 8, 0, 0, 4, 3))
        to_gcs: list[tuple[Peer, Message]] = []
        to_robot: list[tuple[Peer, Message]] = []
        wait_for(
            lambda: len(to_gcs) == 50 and len(to_robot) == 50,
            lambda: (to_gcs.extend(gcs.poll(0.01)), to_robot.extend(robot.poll(0.01))),
        )
        assert [m.time_boot_ms for _, m in to_gcs] == list(range(50))
        assert all(isinstance(m, Heartbeat) for _, m in to_robot)
        assert to_gcs[0][0] == Peer("serial", path) and to_robot[0][0] == Peer("pty", path)
    finally:
        serial_link.close()
        master.close()


def test_serial_reopens_a_device_that_vanishes_and_comes_back(tmp_path: Path) -> None:
    # A stable name for a device that changes, as udev gives a USB adapter.
    alias = tmp_path / "ttyROBOT"
    master, path = open_pty_pair()
    alias.symlink_to(path)
    client = open_link(f"{alias},57600")
    try:
        master.send(b"before")
        got: list[tuple[Peer, bytes]] = []
        wait_for(lambda: len(got) == 1, lambda: drain(client, got))
        master.close()  # the device goes away
        alias.unlink()
        wait_for(lambda: not client.peers(), lambda: client.recv(0.02))
        assert "waiting for the device" in client.describe()
        for _ in range(3):
            client.recv(0.05)
        master, path = open_pty_pair()  # and comes back
        alias.symlink_to(path)
        wait_for(lambda: bool(client.peers()), lambda: client.recv(0.02))
        master.send(b"after")
        got.clear()
        wait_for(lambda: len(got) == 1, lambda: drain(client, got))
        assert got[0][1] == b"after"
        client.send(b"reply")
        back: list[tuple[Peer, bytes]] = []
        wait_for(lambda: len(back) == 1, lambda: drain(master, back))
        assert back[0][1] == b"reply"
    finally:
        client.close()
        master.close()


# -- a peer that never reads ---------------------------------------------------------------


_PAYLOAD = [(7 * k + 1) % 256 for k in range(253)]
EncapsulatedData = message_classes()["ENCAPSULATED_DATA"]


def _frame(endpoint: Endpoint, k: int) -> bytes:
    # Large frames (265 bytes) fill the socket buffers in few sends.
    return endpoint.pack(EncapsulatedData(k % 65536, _PAYLOAD))


def _flood(link: Link, endpoint: Endpoint, limit_bytes: int) -> tuple[int, int]:
    """Send frames until some are dropped; return (frames sent, frame size)."""
    sent = 0
    size = len(_frame(endpoint, 0))
    while link.dropped_bytes == 0:
        assert sent * size < limit_bytes, "no back-pressure seen"
        link.send(_frame(endpoint, sent))
        sent += 1
    for k in range(200):  # well past the point of dropping
        link.send(_frame(endpoint, sent + k))
    return sent + 200, size


def test_a_tcp_peer_that_never_reads_never_blocks_send() -> None:
    server = open_link("tcpin:127.0.0.1:0")
    stuck = socket.create_connection(("127.0.0.1", port_of(server)))
    try:
        wait_for(lambda: bool(server.peers()), lambda: server.recv(0.01))
        packer = Endpoint(server, 1, 1)
        sent, size = _flood(server, packer, limit_bytes=256 * 1024 * 1024)
        assert server.dropped_bytes % size == 0  # whole frames only, never a torn one
        dropped = server.dropped_bytes // size
        # Now read everything: the stream must hold exactly the frames not dropped, intact.
        reader = Endpoint(server, 255, 190)
        peer = Peer("tcp", "reader")
        stuck.setblocking(False)
        frames: list[Message] = []
        idle_since = time.monotonic()
        while len(frames) < sent - dropped:
            server.recv(0.01)  # lets the server flush what it still holds
            with contextlib.suppress(BlockingIOError):
                data = stuck.recv(1 << 20)
                if data:
                    frames.extend(reader.feed(peer, data))
                    idle_since = time.monotonic()
            assert time.monotonic() - idle_since < 10, "stream stalled"
        stats = reader.stats()[peer]
        assert len(frames) == sent - dropped
        assert stats.bad_crc == 0 and stats.junk_bytes == 0
        stamps = [m.seqnr for m in frames]
        assert stamps == sorted(set(stamps)) and stamps[0] == 0  # in order, none twice
    finally:
        stuck.close()
        server.close()


def test_a_pty_nobody_reads_never_blocks_send() -> None:
    master, _path = open_pty_pair(max_pending=8192)
    try:
        packer = Endpoint(master, 1, 1)
        _, size = _flood(master, packer, limit_bytes=64 * 1024 * 1024)
        assert master.dropped_bytes % size == 0
        # Whether anything is still pending depends on how fast the kernel's tty worker
        # moved data on after the stale queue was flushed (machine load): only the bound
        # is an invariant.
        assert master.pending_bytes() <= 8192
    finally:
        master.close()


def test_a_late_pty_reader_starts_near_the_present() -> None:
    # The robot holds the slave open, so nobody reading means the kernel's queue and then
    # the pending buffer fill up. A client that opens the slave later must get the newest
    # frames, whole, not what was sent when the queue filled.
    master, path = open_pty_pair(max_pending=8192)
    reader_fd = -1
    try:
        packer = Endpoint(master, 1, 1)
        total = 3000  # about 800 KB, far more than the kernel and the buffer hold
        for k in range(total):
            master.send(_frame(packer, k))
        reader_fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        reader = Endpoint(master, 255, 190)  # used for parsing only
        peer = Peer("pty", "late reader")
        frames: list[Message] = []
        quiet = 0
        deadline = time.monotonic() + 10  # a hang guard only
        while quiet < 3:  # until the master holds nothing and the reader finds nothing
            assert time.monotonic() < deadline, "the pty did not drain"
            master.recv(0.02)  # lets the master flush its pending buffer
            try:
                data = os.read(reader_fd, 65536)
            except BlockingIOError:
                data = b""
            if data:
                frames.extend(reader.feed(peer, data))
                quiet = 0
            elif master.pending_bytes() == 0:
                quiet += 1
        numbers = [m.seqnr for m in frames]
        assert numbers[-1] == total - 1  # the newest frames were kept
        # At most the kernel's queue (64 KiB on any Linux) and the buffer: the present.
        assert numbers[0] >= total - (65536 + 8192) // len(_frame(packer, 0))
        assert numbers == list(range(numbers[0], total))  # in order, no gap, no repeat
        stats = reader.stats()[peer]
        assert stats.bad_crc == 0 and stats.junk_bytes == 0  # no torn frame at the cut
    finally:
        if reader_fd >= 0:
            os.close(reader_fd)
        master.close()


def test_closed_link_refuses_use(links: Callable[[str], Link]) -> None:
    link = links("udpin:127.0.0.1:0")
    link.close()
    link.close()  # idempotent
    with pytest.raises(LinkError, match="closed"):
        link.send(b"x")
    with pytest.raises(LinkError, match="closed"):
        link.recv(0)
