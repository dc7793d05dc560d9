"""A log download served by the robot's own shell on a virtual clock, over a pty paced
as a 115,200-baud serial line (both ends in this process, the slave read as a client).

Checked against the line's own capacity (baud / 10 on the same virtual clock): LOG_DATA
keeps the link's transmit buffer from running dry, so the line stays busy; what goes
first (HEARTBEAT) and the reduced streams still get through; the transmit buffer never
holds more than LOG_FILL_S of the line and a bunch, so a reply waits little behind the
download; and the bytes are the log's. Nothing here depends on the machine's speed: the
clock is the test's.
"""

from __future__ import annotations

import os
import random

from protocol import messages as m
from protocol.endpoint import Endpoint
from protocol.links import open_pty_pair
from protocol.services import LogInfo
from protocol.services.line_share import frame_bytes
from protocol.services.log_server import TO_END
from sim_robot.lockstep import Robot
from sim_robot.params import RobotParams
from sim_robot.realtime import LOG_BUNCH, LOG_FILL_S, RobotServer

BAUD = 115200
RATE = BAUD / 10


class _Store:
    def __init__(self, data: bytes) -> None:
        self.data = data

    def entries(self) -> list[LogInfo]:
        return [LogInfo(1, 1_700_000_000, len(self.data))]

    def read(self, log_id: int, ofs: int, count: int) -> bytes:
        return self.data[ofs : ofs + count]

    def erase(self) -> int:
        return 0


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


def test_a_download_over_a_serial_line_keeps_the_line_busy_and_the_replies_close() -> None:
    params = RobotParams()
    now = [0.0]
    link, path = open_pty_pair(baud=BAUD, clock=lambda: now[0])
    reader = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    try:
        server = RobotServer(
            Robot(params, 0),
            Endpoint(link, m.ROBOT_SYSID, m.ROBOT_COMPID, clock=lambda: now[0]),
            clock=lambda: now[0],
            baud=BAUD,
        )
        log = random.Random(16).randbytes(60_000)
        server.logs.store = _Store(log)
        parser = Endpoint(link, 255, 190)  # for parsing only
        peer = link.peers()[0]
        server.handle(
            peer, m.LogRequestData(m.ROBOT_SYSID, m.ROBOT_COMPID, 1, 0, TO_END), now[0]
        )
        got = bytearray(len(log))
        counts: dict[str, int] = {}
        carried = 0
        most_pending = 0
        steps = 2000  # 2 s of the line, a millisecond a step, a tick every five
        for k in range(steps):
            now[0] = k * 0.001
            if k % 5 == 0:
                server.tick(now[0])
            most_pending = max(most_pending, link.pending_bytes())
            link.recv(0.0)  # the loop's poll, which drains the line's transmit buffer
            data = _read_all(reader)
            carried += len(data)
            for msg in parser.feed(peer, data):
                counts[msg.get_type()] = counts.get(msg.get_type(), 0) + 1
                if isinstance(msg, m.LogData) and msg.count:
                    got[msg.ofs : msg.ofs + msg.count] = bytes(msg.data[: msg.count])
        frame = frame_bytes(m.LogData.id, signed=False)
        # Never more than the line carries, and the line kept busy from the first tick on.
        assert carried <= RATE * steps * 0.001 + 115
        assert carried >= 0.97 * RATE * (steps - 5) * 0.001
        # LOG_DATA took what the rest left: at most a second's HEARTBEAT, BALANCE_LOOP,
        # BALANCE_LINK and the streams reduced to 5 % of the line.
        assert counts["LOG_DATA"] * frame >= 0.88 * carried
        assert counts["HEARTBEAT"] >= 1 and counts.get("BALANCE_STATE", 0) >= 1
        # A reply waits behind at most LOG_FILL_S of the line and one bunch of LOG_DATA.
        assert most_pending <= LOG_FILL_S * RATE + (LOG_BUNCH + 1) * frame
        done = counts["LOG_DATA"] * 90
        assert bytes(got[:done]) == log[:done]
    finally:
        os.close(reader)
        link.close()
