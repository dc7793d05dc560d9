"""Lossy-link benchmark: the ground station through netem, beside MAVProxy's figures.

Run ``python bench/loss.py``. For 20 % and 40 % loss each way with 50 ms of jitter (and
5 % duplicates), `sim serve` runs in its own process behind :class:`protocol.netem.NetemProxy`,
and the ground station's :class:`~protocol.client.Connection` goes through it twice:

- as it is (resent every 0.25 s until a deadline: 6 s an answer, 30 s the list);
- as it was (a count of tries: 10 per missing parameter 0.5 s apart, 3 per command or
  set 1 s apart), the reference measured in the same run.

Each does: the whole parameter list, timed, several times; commands (a 10 deg turn at
360 deg/s, relative to the robot's reference), counting ACKs and, on a clean second link
that sends no heartbeat, the turns the robot completed (a turn run twice is one too
many); parameter sets of distinct values, counting those reported failed and, of those,
the ones the robot did take (it broadcasts every accepted set). MAVProxy 1.8.75's figures,
measured on such a proxy and quoted from the project's notes, are printed beside them.
"""

from __future__ import annotations

import math
import random
import statistics
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

_ROOT = Path(__file__).resolve().parent.parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _ROOT / "bench"]
sys.path.insert(0, str(_ROOT))

from bench.harness import Serve  # noqa: E402
from protocol import messages as m  # noqa: E402
from protocol.client import Connection  # noqa: E402
from protocol.endpoint import Endpoint  # noqa: E402
from protocol.errors import CommandError, ParamError  # noqa: E402
from protocol.links import open_link  # noqa: E402
from protocol.netem import Impairments, NetemProxy  # noqa: E402
from protocol.robot.modes import MOTOR_MODES  # noqa: E402
from protocol.services import StatustextAssembler, same_float32  # noqa: E402

LOSSES = (0.2, 0.4)
JITTER_S = 0.05
#: A list's time at 20 % loss runs from 0.4 s to 2 s as the drops fall (the seeded proxy
#: drops by datagram, and the robot's telemetry shares the stream): a median of five moved
#: by half a second with the telemetry's make-up, one of twenty holds to a tenth.
LISTS = 20
COMMANDS = 30
SETS = 30
SEED = 20_261_210

DEG = math.pi / 180.0

#: MAVProxy 1.8.75 on such a proxy (60 parameters; 30 sets), from the project's notes.
MAVPROXY = {
    0.2: {"list": "about 5 s", "list_s": 5.0, "acked": "60-70 %", "false": "1-6 of 30"},
    0.4: {"list": "13-25 s", "list_s": 13.0, "acked": "60-70 %", "false": "1-6 of 30"},
}

#: How the ground station resent before deadlines: a count of tries.
OLD = {"list": {"tries": 10, "request_timeout": 0.5}, "once": {"tries": 3, "timeout": 1.0}}


class Watcher:
    """The robot seen on a clean link that sends no heartbeat (so it cannot keep the
    link-loss failsafe quiet): its latest state, the worst plant pitch while its motors
    are on, whether it fell, its texts, and every PARAM_VALUE it broadcast."""

    def __init__(self, url: str):
        self.endpoint = Endpoint(open_link(url), 254, 1)
        self.state: Any = None
        self.worst_pitch_deg = 0.0
        self.fell = False
        self.texts: list[str] = []
        self.values: dict[str, list[float]] = {}
        self._assembler = StatustextAssembler()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="watcher", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        ask = m.ParamRequestRead(1, 1, b"FS_TILT", -1)
        next_ask = 0.0
        while not self._stop.is_set():
            if time.monotonic() >= next_ask:
                self.endpoint.send(ask)  # stays a peer of the robot without a heartbeat
                next_ask = time.monotonic() + 0.5
            for _peer, msg in self.endpoint.poll(0.05):
                with self._lock:
                    self._take(msg)

    def _take(self, msg: Any) -> None:
        if isinstance(msg, m.BalanceState):
            self.state = msg
            self.fell |= msg.mode == m.BalanceMode.FALLEN
        elif isinstance(msg, m.BalanceTruth):
            if self.state is not None and self.state.mode in MOTOR_MODES:
                self.worst_pitch_deg = max(self.worst_pitch_deg, abs(msg.theta) / DEG)
        elif isinstance(msg, m.Statustext):
            text = self._assembler.feed(msg)
            if text is not None:
                self.texts.append(text)
        elif isinstance(msg, m.ParamValue):
            self.values.setdefault(msg.param_id, []).append(msg.param_value)

    def latest(self) -> Any:
        with self._lock:
            return self.state

    def turns_done(self) -> list[str]:
        with self._lock:
            return [t for t in self.texts if t.startswith("turn: done")]

    def param(self, name: str) -> float | None:
        """The last value of ``name`` the robot broadcast (every accepted set is)."""
        with self._lock:
            seen = self.values.get(name)
            return seen[-1] if seen else None

    def took(self, name: str, value: float) -> bool:
        with self._lock:
            return any(same_float32(v, value) for v in self.values.get(name, []))

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5)
        if self._thread.is_alive():
            raise RuntimeError("the watcher's thread did not stop")
        self.endpoint.link.close()


@dataclass
class Figures:
    list_s: list[float]
    lists_failed: int
    acked: int
    turns: int
    resends: int
    sets_failed: int
    false_failures: int


def wait_until(pred: Callable[[], bool], timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.02)
    return pred()


def measure(loss: float, old: bool, seed: int) -> Figures:
    robot = Serve(start_s=120)
    watcher = Watcher(robot.url)
    port = int(robot.url.rpartition(":")[2])
    impairments = Impairments(loss=loss, jitter_s=JITTER_S, duplicate=0.05)
    proxy = NetemProxy(("127.0.0.1", port), impairments, seed=seed)
    list_kw: dict[str, Any] = OLD["list"] if old else {}
    once_kw: dict[str, Any] = {**OLD["once"], "deadline": None} if old else {}
    rng = random.Random(seed)
    try:
        with Connection(proxy.url) as gcs:
            gcs.wait_heartbeat(30)
            times, failed = [], 0
            for _ in range(LISTS):
                start = time.perf_counter()
                try:
                    gcs.param_list(30.0, **list_kw)
                    times.append(time.perf_counter() - start)
                except ParamError:
                    failed += 1
            gcs.command(m.Cmd.BALANCE)  # resent until acknowledged, whatever the setting
            time.sleep(1.5)  # the start-up hold
            acked = resends = 0
            for k in range(COMMANDS):
                try:
                    outcome = gcs.command(m.Cmd.TURN, 10.0, 360.0, **once_kw)
                    acked += outcome.accepted
                    resends += outcome.attempts - 1
                except CommandError:
                    pass
                wait_until(lambda k=k: len(watcher.turns_done()) >= k + 1, 0.5)
            time.sleep(1.0)  # a late second run of a turn would show by now
            sets_failed = false_failures = 0
            for _ in range(SETS):
                value = round(rng.uniform(0.1, 0.5), 4)
                try:
                    gcs.param_set("DRV_SPEED", value, **once_kw)
                except ParamError:
                    sets_failed += 1
                    if wait_until(lambda v=value: watcher.took("DRV_SPEED", v), 1.0):
                        false_failures += 1
        return Figures(
            times, failed, acked, len(watcher.turns_done()), resends, sets_failed, false_failures
        )
    finally:
        proxy.stop()
        watcher.stop()
        robot.stop()


def row(label: str, f: Figures) -> str:
    lists = (
        f"median {statistics.median(f.list_s):.1f} s, max {max(f.list_s):.1f} s"
        if f.list_s
        else "-"
    )
    if f.lists_failed:
        lists += f", {f.lists_failed} of {LISTS} failed"
    return (
        f"  {label:<22} list {lists:<46} commands acked {f.acked}/{COMMANDS}"
        f" ({f.resends} resends), run {f.turns} times; sets reported failed"
        f" {f.sets_failed}/{SETS}, of which took effect {f.false_failures}"
    )


def main() -> int:
    print(
        f"lossy link: netem {1000 * JITTER_S:g} ms jitter, 5 % duplicates; {LISTS} lists,"
        f" {COMMANDS} commands, {SETS} sets per setting"
    )
    ok = True
    for loss in LOSSES:
        new = measure(loss, old=False, seed=SEED)
        before = measure(loss, old=True, seed=SEED)
        mp = MAVPROXY[loss]
        print(f"loss {100 * loss:g} % each way:")
        print(row("ground station", new))
        print(row("as before (tries)", before))
        print(
            f"  {'MAVProxy 1.8.75':<22} list {mp['list']:<46} commands acked {mp['acked']}"
            f" (no resends); sets reported failed that took effect {mp['false']}"
        )
        ratio = statistics.median(new.list_s) / float(mp["list_s"]) if new.list_s else math.inf
        print(f"  list time / MAVProxy's (its best): {ratio:.2f}")
        duplicates = new.turns - new.acked
        met = (
            not new.lists_failed
            and new.acked == COMMANDS
            and duplicates == 0
            and new.false_failures == 0
        )
        print(
            f"  goal (every list, every command acked and run once, no false failure):"
            f" {'met' if met else 'NOT met'}; duplicate effects {duplicates}"
        )
        ok &= met
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
