"""A loopback UDP tap between one ground-station tool and the robot, counting both ways.

The tool talks to the tap's port as it would to the robot; every datagram is passed on
unchanged and decoded on the side, so the figures (commands asked, COMMAND_ACKs by
result, PINGs) are the robot's real answers, not what the tool chose to print.
"""

from __future__ import annotations

import select
import socket
import threading
from collections import Counter
from dataclasses import dataclass

from protocol import messages as m

_BUFSIZE = 65535


def _command_name(command: int) -> str:
    entry = m.dialect.enums["MAV_CMD"].get(command)
    return entry.name.removeprefix("MAV_CMD_") if entry is not None else str(command)


def _result_name(result: int) -> str:
    try:
        return m.Result(result).name
    except ValueError:
        return str(result)


@dataclass(frozen=True)
class TapCounts:
    """What passed the tap: message types each way, commands asked, the robot's ACKs."""

    sent: Counter[str]
    received: Counter[str]
    commands: Counter[str]
    acks: Counter[tuple[str, str]]
    unanswered_pings: int

    def acks_by_result(self) -> Counter[str]:
        out: Counter[str] = Counter()
        for (_command, result), n in self.acks.items():
            out[result] += n
        return out

    def not_accepted(self) -> dict[str, int]:
        """``"COMMAND RESULT" -> count`` of every ACK that was not ACCEPTED."""
        return {f"{c} {r}": n for (c, r), n in self.acks.items() if r != "ACCEPTED"}


class UdpTap:
    """Listens on 127.0.0.1 (``port`` after start) and relays to the robot's UDP port."""

    def __init__(self, robot_port: int):
        self._client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._client.bind(("127.0.0.1", 0))
        self.port: int = self._client.getsockname()[1]
        self._robot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._robot.connect(("127.0.0.1", robot_port))
        self._peer: tuple[str, int] | None = None
        self._up = m.MAVLink(None)
        self._down = m.MAVLink(None)
        self._up.robust_parsing = self._down.robust_parsing = True
        self._lock = threading.Lock()
        self.sent: Counter[str] = Counter()  # message types from the tool
        self.received: Counter[str] = Counter()  # message types from the robot
        self.commands: Counter[str] = Counter()  # COMMAND_LONG / COMMAND_INT by command
        self.acks: Counter[tuple[str, str]] = Counter()  # (command, result)
        self.unanswered_pings = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="udp-tap", daemon=True)

    def __enter__(self) -> UdpTap:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(5)
        self._client.close()
        self._robot.close()

    def _run(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self._client, self._robot], [], [], 0.1)
            for sock in ready:
                try:
                    data, addr = sock.recvfrom(_BUFSIZE)
                except OSError:
                    continue
                if sock is self._client:
                    self._peer = addr
                    self._count(data, up=True)
                    self._robot.send(data)
                elif self._peer is not None:
                    self._count(data, up=False)
                    self._client.sendto(data, self._peer)

    def _count(self, data: bytes, *, up: bool) -> None:
        parser = self._up if up else self._down
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:  # a tool's odd frame must not stop the relay
            return
        with self._lock:
            for msg in msgs:
                kind = msg.get_type()
                if up:
                    self.sent[kind] += 1
                    if kind in ("COMMAND_LONG", "COMMAND_INT"):
                        self.commands[_command_name(msg.command)] += 1
                    elif kind == "PING" and msg.target_system == 0:
                        self.unanswered_pings += 1
                else:
                    self.received[kind] += 1
                    if kind == "COMMAND_ACK":
                        self.acks[(_command_name(msg.command), _result_name(msg.result))] += 1
                    elif kind == "PING" and msg.target_system != 0:
                        self.unanswered_pings -= 1

    def snapshot(self) -> TapCounts:
        with self._lock:
            return TapCounts(
                Counter(self.sent),
                Counter(self.received),
                Counter(self.commands),
                Counter(self.acks),
                self.unanswered_pings,
            )
