"""Links with a line rate, the analyser's side: how fast an on-board log comes down, and
how much of the loop an exact replay gets from what each line carries.

Run ``python bench/links.py`` (its sections follow the telemetry's), or this file alone. For each
line `sim serve` runs in its own process:

- ``download``: a pty at 57,600, 115,200 and 921,600 baud (``--pty --baud B``; 115,200
  also signed, ``--key``) and loopback UDP, with ``--log-dir``: the robot armed for a
  moment, then its log fetched by the ground station's own download
  (:func:`groundstation.onboard_logs.download`). Rate in bytes/s and as a share of the
  line's raw capacity (baud / 10; the goal at 115,200 is 75 %, LOG_DATA's 97-byte
  payload in a 109-byte frame allowing 82.6 %; signed, 122 bytes, 73.8 %, the goal
  67 %), the robot's own BALANCE_LOOP overrun count before and after the download
  (goal: none added) beside those of an idle window of the same length just before, its
  loop's ticks against its clock over the download, and the bytes checked against the
  robot's file. Goal over UDP: >= 1 MB/s.
- ``replay``: the same ptys, the robot balancing; for ``WATCH_S`` seconds of its clock,
  the share of its loop's ticks whose filter inputs arrive (BALANCE_STATE and
  BALANCE_FILTER_INPUTS), the rate of BALANCE_STATE, and the batches' share of the line.
"""

from __future__ import annotations

import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

_ROOT = Path(__file__).resolve().parent.parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _ROOT / "bench"]
sys.path.insert(0, str(_ROOT))

from bench.harness import Serve  # noqa: E402
from groundstation.onboard_logs import download, list_logs  # noqa: E402
from groundstation.session import Session  # noqa: E402
from protocol import messages as m  # noqa: E402
from protocol.signing import write_key  # noqa: E402

BAUDS = (57600, 115200, 921600)
#: Seconds armed per line: a log of about 120 kB a second, fetched in a few tens of s.
ARMED_S = {57600: 0.5, 115200: 1.0, 921600: 5.0, None: 10.0}
WATCH_S = 8.0
IDLE_S = 3.0


@dataclass(frozen=True)
class Download:
    line: str
    capacity_bps: float | None
    size: int
    seconds: float
    requests: int
    overruns_before: int
    overruns_after: int
    """The robot's BALANCE_LOOP overrun count (since boot) just before and after."""
    idle_overruns: int
    """Overruns in a window as long as the download's just before it, the robot idle."""
    ticks: int
    robot_s: float
    """The loop's ticks and the robot's clock (s) from before to after the download."""
    same: bool

    @property
    def overruns(self) -> int:
        return self.overruns_after - self.overruns_before

    @property
    def rate(self) -> float:
        return self.size / self.seconds if self.seconds else 0.0


def _serve(folder: Path, baud: int | None, key: Path | None) -> Serve:
    signing = ("--key", str(key)) if key is not None else ()
    if baud is None:
        return Serve("--log-dir", str(folder), *signing)
    return Serve("--log-dir", str(folder), "--baud", str(baud), *signing, pty=True)


def _url(serve: Serve, baud: int | None) -> str:
    return serve.url if baud is None else f"{serve.where.split()[0]},{baud}"


def _loop(session: Session) -> m.Message:
    """The robot's next BALANCE_LOOP (overruns and ticks since boot, its clock)."""
    sub = session.subscribe(m.BalanceLoop)
    try:
        return sub.get(5.0).msg
    finally:
        session.unsubscribe(sub)


def measure_download(baud: int | None, signed: bool = False) -> Download:
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "logs"
        key = Path(tmp) / "key" if signed else None
        if key is not None:
            write_key(key)
        serve = _serve(folder, baud, key)
        try:
            with Session(_url(serve, baud), key, command="bench") as session:
                session.wait_robot(30.0)
                session.command(m.Cmd.BALANCE, *([0.0] * 6), 1.0)
                time.sleep(ARMED_S[baud])
                session.command(m.Cmd.STOP, *([0.0] * 6), 2.0)
                listing = list_logs(session)
                idle_from = _loop(session)
                time.sleep(IDLE_S)
                before = _loop(session)
                idle = before.overruns - idle_from.overruns
                out = Path(tmp) / "down.mcap"
                done = download(session, listing.entries[-1], out, listing)
                after = _loop(session)
                same = out.read_bytes() == sorted(folder.glob("*.mcap"))[-1].read_bytes()
        finally:
            serve.stop()
    line = "UDP loopback" if baud is None else f"pty {baud:,} baud"
    line += ", signed" if signed else ""
    cap = None if baud is None else baud / 10.0
    # The idle window's overruns scaled to the download's length.
    scaled = round(idle * done.seconds / IDLE_S)
    return Download(
        line,
        cap,
        done.entry.size,
        done.seconds,
        done.requests,
        int(before.overruns),
        int(after.overruns),
        scaled,
        int(after.ticks - before.ticks),
        (after.time_usec - before.time_usec) * 1e-6,
        same,
    )


def downloads() -> list[Download]:
    return [*(measure_download(b) for b in (None, *BAUDS)), measure_download(115200, True)]


def print_downloads(rows: list[Download]) -> None:
    print("log download: the robot's on-board log over MAVLink's log protocol")
    head = f"  {'line':<28} {'bytes':>9} {'s':>7} {'rate':>12} {'of line':>8}"
    print(f"{head} requests  overruns before -> after (idle)  ticks/robot s  same")
    for r in rows:
        share = f"{100 * r.rate / r.capacity_bps:.1f} %" if r.capacity_bps else "-"
        overruns = (
            f"{r.overruns_before} -> {r.overruns_after} (+{r.overruns}; idle +{r.idle_overruns})"
        )
        print(
            f"  {r.line:<28} {r.size:>9} {r.seconds:>7.2f} {r.rate / 1000:>8.1f} kB/s"
            f" {share:>8} {r.requests:>8}  {overruns:<30} {r.ticks}/{r.robot_s:.2f}  {r.same}"
        )


@dataclass(frozen=True)
class Replay:
    line: str
    robot_s: float
    ticks_covered: float
    state_hz: float
    batch_share: float


def measure_replay(baud: int) -> Replay:
    with tempfile.TemporaryDirectory() as tmp:
        serve = Serve("--baud", str(baud), pty=True, errors=Path(tmp) / "err")
        try:
            with Session(_url(serve, baud), command="bench") as session:
                session.wait_robot(30.0)
                session.command(m.Cmd.BALANCE, *([0.0] * 6), 1.0)
                time.sleep(2.0)
                sub = session.subscribe(m.BalanceState, m.BalanceFilterInputs)
                ticks: set[int] = set()
                states = 0
                batch_bytes = 0
                t0: int | None = None
                t1 = 0
                end = time.monotonic() + 4 * WATCH_S
                while time.monotonic() < end:
                    item = sub.get(5.0)
                    msg = item.msg
                    if isinstance(msg, m.BalanceState):
                        ticks.add(msg.time_usec)
                        states += 1
                        t = msg.time_usec
                    else:
                        step = round(1e6 / 200)
                        ticks.update(msg.time_usec + k * step for k in range(msg.count))
                        batch_bytes += len(msg.get_msgbuf())
                        t = msg.time_usec
                    t0 = t if t0 is None else t0
                    t1 = max(t1, t)
                    if t1 - t0 >= WATCH_S * 1e6:
                        break
                session.unsubscribe(sub)
        finally:
            serve.stop()
    assert t0 is not None
    span = (t1 - t0) * 1e-6
    want = span * 200 + 1
    inside = [t for t in ticks if t0 <= t <= t1]
    return Replay(
        f"pty {baud:,} baud",
        span,
        min(1.0, len(inside) / want),
        states / span,
        batch_bytes / span / (baud / 10.0),
    )


def replays() -> list[Replay]:
    return [measure_replay(b) for b in BAUDS]


def print_replays(rows: list[Replay]) -> None:
    print("exact replay from what each line carries (robot balancing, 200 Hz loop)")
    print(f"  {'line':<20} {'ticks with inputs':>18} {'BALANCE_STATE':>14} {'batches of line':>16}")
    for r in rows:
        print(
            f"  {r.line:<20} {100 * r.ticks_covered:>16.1f} % {r.state_hz:>10.1f} Hz"
            f" {100 * r.batch_share:>14.1f} %"
        )


#: The sections, for bench/links.py to run after its own.
SECTIONS = [lambda: print_downloads(downloads()), lambda: print_replays(replays())]


def main() -> int:
    for section in SECTIONS:
        section()
    return 0


if __name__ == "__main__":
    sys.exit(main())
