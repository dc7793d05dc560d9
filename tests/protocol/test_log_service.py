"""MAVLink's log protocol, both sides sans-I/O: the robot's LogServer and the ground
station's LogListOp and LogDownloadOp, joined by a seeded lossy wire that packs and
parses every frame. Checked against the store's own bytes (a round trip) and against
what design-notes section 8 says ArduPilot sends."""

from __future__ import annotations

import random
from collections import deque
from typing import Any

import pytest

from protocol import messages as m
from protocol.services import LogDownloadOp, LogInfo, LogListOp, LogServer, NoLogs
from protocol.services.log_server import TO_END

ROBOT = (m.ROBOT_SYSID, m.ROBOT_COMPID)
GCS_PEER = ("gcs", 1)
ROBOT_PEER = ("robot", 1)


class Store:
    """Logs in memory, ids 1..n oldest first, as the robot's folder lists them."""

    def __init__(self, *logs: bytes) -> None:
        self.logs = list(logs)

    def entries(self) -> list[LogInfo]:
        return [LogInfo(i + 1, 1_700_000_000 + i, len(b)) for i, b in enumerate(self.logs)]

    def read(self, log_id: int, ofs: int, count: int) -> bytes:
        if not 1 <= log_id <= len(self.logs):
            return b""
        return self.logs[log_id - 1][ofs : ofs + count]

    def erase(self) -> int:
        n = len(self.logs)
        self.logs = []
        return n


class Wire:
    """Both directions through real MAVLink framing, each dropping ``loss`` of frames."""

    def __init__(self, loss: float, rng: random.Random) -> None:
        self.loss = loss
        self.rng = rng
        self.robot_mav = m.MAVLink(None, *ROBOT)
        self.gcs_mav = m.MAVLink(None, m.GCS_SYSID, m.GCS_COMPID)
        self.to_gcs: deque[Any] = deque()
        self.to_robot: deque[Any] = deque()
        self.sent_to_gcs = 0

    def _carry(self, msg: Any, mav: Any, rx: Any, out: deque[Any]) -> None:
        frame = msg.pack(mav)
        if self.rng.random() < self.loss:
            return
        out.append(rx.decode(bytearray(frame)))

    def robot_send(self, msg: Any, peer: Any) -> None:
        assert peer in (GCS_PEER, None)
        self.sent_to_gcs += 1
        self._carry(msg, self.robot_mav, self.gcs_mav, self.to_gcs)

    def gcs_send(self, msg: Any, peer: Any) -> None:
        self._carry(msg, self.gcs_mav, self.robot_mav, self.to_robot)


def run(server: LogServer, op: Any, wire: Wire, blocks_per_tick: int = 40) -> float:
    """Drive both sides at 200 Hz of simulated time until ``op`` ends; the time (s)."""
    t = 0.0
    while not op.done and op.error is None and t < 120.0:
        while wire.to_robot:
            server.on_message(GCS_PEER, wire.to_robot.popleft(), t)
        server.tick(t, blocks_per_tick)
        while wire.to_gcs:
            op.on_message(ROBOT_PEER, wire.to_gcs.popleft(), t)
        op.tick(t)
        t += 0.005
    return t


def _log(rng: random.Random, n: int) -> bytes:
    return bytes(rng.getrandbits(8) for _ in range(n))


def test_list_is_one_log_entry_per_log_and_ids_run_oldest_first(rng: random.Random) -> None:
    store = Store(_log(rng, 100), _log(rng, 5000), _log(rng, 90))
    wire = Wire(0.0, rng)
    server = LogServer(store, wire.robot_send, system_id=ROBOT[0], component_id=ROBOT[1])
    op = LogListOp(wire.gcs_send, 0.0, target=ROBOT)
    run(server, op, wire)
    assert op.done
    assert [(e.id, e.size, e.time_utc) for e in op.sorted_entries()] == [
        (e.id, e.size, e.time_utc) for e in store.entries()
    ]


def test_no_logs_is_one_log_entry_of_id_0() -> None:
    wire = Wire(0.0, random.Random(1))
    server = LogServer(NoLogs(), wire.robot_send, system_id=ROBOT[0], component_id=ROBOT[1])
    op = LogListOp(wire.gcs_send, 0.0, target=ROBOT)
    run(server, op, wire)
    assert op.done and op.entries == {} and op.num_logs == 0
    assert wire.sent_to_gcs == 1


def test_list_through_loss_asks_again_for_the_entries_it_lost(rng: random.Random) -> None:
    store = Store(*[_log(rng, 10) for _ in range(30)])
    wire = Wire(0.3, rng)
    server = LogServer(store, wire.robot_send, system_id=ROBOT[0], component_id=ROBOT[1])
    op = LogListOp(wire.gcs_send, 0.0, target=ROBOT)
    run(server, op, wire)
    assert op.done and sorted(op.entries) == list(range(1, 31))


@pytest.mark.parametrize("loss", [0.0, 0.2])
@pytest.mark.parametrize("size", [0, 1, 90, 91, 20_000])
def test_download_gets_the_same_bytes_through_loss_each_way(
    rng: random.Random, loss: float, size: int
) -> None:
    data = _log(rng, size)
    store = Store(_log(rng, 50), data)
    wire = Wire(loss, rng)
    server = LogServer(store, wire.robot_send, system_id=ROBOT[0], component_id=ROBOT[1])
    out = bytearray(size)

    def write(ofs: int, chunk: bytes) -> None:
        out[ofs : ofs + len(chunk)] = chunk

    op = LogDownloadOp(wire.gcs_send, 0.0, store.entries()[1], write, target=ROBOT)
    run(server, op, wire)
    assert op.done, op.error
    assert bytes(out) == data
    assert op.received == size
    assert not server.transferring(1e9)


def test_a_resumed_download_asks_only_for_the_blocks_it_lacks(rng: random.Random) -> None:
    data = _log(rng, 9000)  # 100 blocks
    store = Store(data)
    wire = Wire(0.0, rng)
    server = LogServer(store, wire.robot_send, system_id=ROBOT[0], component_id=ROBOT[1])
    have = set(range(0, 100, 2))
    out = bytearray(data[i] if (i // 90) in have else 0 for i in range(9000))

    def write(ofs: int, chunk: bytes) -> None:
        assert ofs // 90 not in have
        out[ofs : ofs + len(chunk)] = chunk

    op = LogDownloadOp(
        wire.gcs_send, 0.0, store.entries()[0], write, target=ROBOT, have=set(have)
    )
    run(server, op, wire)
    assert op.done and bytes(out) == data
    assert wire.sent_to_gcs == 50  # the 50 odd blocks, nothing twice


def test_requests_queue_behind_the_running_one_as_mavproxy_sends_them(
    rng: random.Random,
) -> None:
    """MAVProxy asks for up to 20 missing ranges at once: all are served, in order (an
    ArduPilot would serve only the last)."""
    data = _log(rng, 90 * 40)
    sent: list[Any] = []
    server = LogServer(
        Store(data), lambda msg, peer: sent.append(msg), system_id=1, component_id=1
    )
    for first in (3, 10, 20):
        server.on_message(GCS_PEER, m.LogRequestData(1, 1, 1, first * 90, 2 * 90), 0.0)
    server.on_message(GCS_PEER, m.LogRequestData(1, 1, 1, 3 * 90, 90), 0.0)  # queued already
    server.tick(0.0, 100)
    assert [d.ofs // 90 for d in sent] == [3, 4, 10, 11, 20, 21]
    assert all(bytes(d.data[: d.count]) == data[d.ofs : d.ofs + d.count] for d in sent)


def test_a_request_past_the_end_gets_an_empty_log_data_and_an_unknown_id_nothing(
    rng: random.Random,
) -> None:
    sent: list[Any] = []
    server = LogServer(
        Store(_log(rng, 100)), lambda msg, peer: sent.append(msg), system_id=1, component_id=1
    )
    server.on_message(GCS_PEER, m.LogRequestData(1, 1, 1, 100, TO_END), 0.0)
    assert [(d.id, d.ofs, d.count) for d in sent] == [(1, 100, 0)]
    sent.clear()
    server.on_message(GCS_PEER, m.LogRequestData(1, 1, 7, 0, TO_END), 0.0)
    server.tick(0.0, 10)
    assert sent == []


def test_erase_during_a_download_ends_it(rng: random.Random) -> None:
    data = _log(rng, 90 * 200)
    store = Store(data)
    sent: list[Any] = []
    server = LogServer(store, lambda msg, peer: sent.append(msg), system_id=1, component_id=1)
    server.on_message(GCS_PEER, m.LogRequestData(1, 1, 1, 0, TO_END), 0.0)
    server.tick(0.0, 10)
    server.on_message(GCS_PEER, m.LogErase(1, 1), 0.005)
    server.tick(0.01, 10)
    assert len(sent) == 10 and store.logs == []
    assert not server.transferring(10.0)


def test_a_download_with_no_answer_fails_saying_how_much_it_held(rng: random.Random) -> None:
    entry = LogInfo(1, 0, 900)
    op = LogDownloadOp(lambda msg, peer: None, 0.0, entry, lambda o, d: None, target=ROBOT)
    t = 0.0
    while op.error is None and t < 60.0:
        op.tick(t)
        t += 0.1
    assert op.error is not None and "0 of 900 bytes" in op.error
    assert op.requests > 10  # asked again every idle spell


def test_a_log_that_grew_since_it_was_listed_downloads_as_listed(rng: random.Random) -> None:
    """The log being written (``--unfinished``): the size listed is what is fetched."""
    data = _log(rng, 1000)
    store = Store(data)
    entry = store.entries()[0]
    store.logs[0] = data + _log(rng, 500)  # written on meanwhile
    wire = Wire(0.0, rng)
    server = LogServer(store, wire.robot_send, system_id=ROBOT[0], component_id=ROBOT[1])
    out = bytearray(entry.size)

    def write(ofs: int, chunk: bytes) -> None:
        out[ofs : ofs + len(chunk)] = chunk

    op = LogDownloadOp(wire.gcs_send, 0.0, entry, write, target=ROBOT)
    run(server, op, wire)
    assert op.done and bytes(out) == data
