"""Links with a line rate: what share of each line the robot's telemetry uses.

Run ``python bench/links.py``. For each line, `sim serve` runs in its own process and
the ground station's :class:`~protocol.client.Connection` listens for ``WATCH_S`` seconds
of the robot's own clock:

- a pty at 57,600, 115,200 and 921,600 baud (``sim serve --pty --baud B``);
- a UDP radio bridge of 5,760 bytes/s (``protocol.netem`` with a line rate) that the
  robot is told of with ``TEL_LINE_RATE``;
- the same bridge sending RADIO_STATUS as a SiK radio, the robot told nothing (ArduPilot's
  back-off alone).

For each: the bytes received per second of robot time, as a share of the line's raw
capacity (baud / 10), the telemetry streams' share, BALANCE_STATE's rate, and the
messages held back or lost.

Then which rate of exact replay each line gets: over the ptys and loopback UDP, the
robot balancing, ``groundstation record`` as a user runs it; from the recording alone,
the share of the loop's ticks whose filter inputs it holds (BALANCE_STATE and
BALANCE_FILTER_INPUTS: :func:`analysis.replay.batches.decimation`), so the ticks a
second the replay gets, and ``log refilter``'s verdict on it (exact, the largest pitch
difference). Each section is a function that returns rows; a section per measurement
of a link keeps this file the one benchmark of links.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

_ROOT = Path(__file__).resolve().parent.parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _ROOT / "bench"]
sys.path.insert(0, str(_ROOT))

from analysis.load import load_log  # noqa: E402
from analysis.refilter import refilter  # noqa: E402
from analysis.replay.batches import BATCH_TABLE, decimation  # noqa: E402
from bench import links_logs  # noqa: E402
from bench.harness import Serve, gs_command  # noqa: E402
from protocol import messages as m  # noqa: E402
from protocol.client import Connection  # noqa: E402
from protocol.netem import Impairments, LineRate, NetemProxy  # noqa: E402
from sim_robot import realtime  # noqa: E402

WATCH_S = 10.0
BAUDS = (57600, 115200, 921600)
RADIO_RATE = 5760.0
SEED = 16
#: The streams, as the robot schedules them (with what rides on them): everything else
#: goes first.
STREAMS = frozenset(realtime.STREAMS) | {k for v in realtime.SYSID_RIDERS.values() for k in v}


@dataclass(frozen=True)
class TelemetryShare:
    """What a line carried of the robot in ``robot_s`` seconds of its clock."""

    line: str
    capacity_bps: float
    robot_s: float
    bytes_per_s: float
    telemetry_per_s: float
    state_hz: float
    held_back: int

    @property
    def share(self) -> float:
        return self.bytes_per_s / self.capacity_bps

    @property
    def telemetry_share(self) -> float:
        return self.telemetry_per_s / self.capacity_bps


def _robot_s(msg: m.Message) -> float | None:
    if isinstance(msg, m.BalanceState | m.BalanceTruth | m.BalanceLoop | m.BalanceLink):
        return float(msg.time_usec) * 1e-6
    return None


def listen(conn: Connection, line: str, capacity: float) -> TelemetryShare:
    """``WATCH_S`` s of the robot's clock through ``conn``."""
    sub = conn.subscribe()
    total = telemetry = states = 0
    held = 0
    start = last = None
    try:
        deadline = time.monotonic() + 10 * WATCH_S + 30
        while start is None or last is None or last - start < WATCH_S:
            if time.monotonic() > deadline:
                raise SystemExit(f"{line}: the robot's clock did not run")
            msg = sub.get(5.0).msg
            if msg.get_srcSystem() != m.ROBOT_SYSID:
                continue
            stamp = _robot_s(msg)
            if stamp is not None:
                start = stamp if start is None else start
                last = stamp
            if start is None:
                continue
            n = len(msg.get_msgbuf())
            total += n
            if msg.get_msgId() in STREAMS:
                telemetry += n
            if isinstance(msg, m.BalanceState):
                states += 1
            if isinstance(msg, m.BalanceLink):
                held = int(msg.held_back)
    finally:
        conn.unsubscribe(sub)
    assert start is not None and last is not None
    span = last - start
    return TelemetryShare(line, capacity, span, total / span, telemetry / span, states / span, held)


@contextmanager
def _bridge(robot: Serve, radio_status: bool) -> Iterator[NetemProxy]:
    host, port = robot.url.split(":")[1:]
    with NetemProxy(
        (host, int(port)),
        Impairments(),
        line=LineRate(RADIO_RATE),
        radio_status=radio_status,
        seed=SEED,
    ) as proxy:
        yield proxy


def telemetry_shares() -> list[TelemetryShare]:
    """The share of each line the robot's telemetry uses."""
    rows = []
    for baud in BAUDS:
        robot = Serve(baud=baud)
        try:
            with Connection(robot.url) as conn:
                conn.wait_heartbeat(30)
                rows.append(listen(conn, f"pty {baud:,} baud", baud / 10))
        finally:
            robot.stop()
    for told, radio_status in ((True, False), (False, True)):
        args = ("--set", f"TEL_LINE_RATE={RADIO_RATE:g}") if told else ()
        robot = Serve(*args)
        try:
            with _bridge(robot, radio_status) as proxy, Connection(proxy.url) as conn:
                conn.wait_heartbeat(30)
                name = (
                    "UDP radio bridge, TEL_LINE_RATE"
                    if told
                    else "UDP radio bridge, RADIO_STATUS only"
                )
                row = listen(conn, name, RADIO_RATE)
                overflowed = proxy.stats()["down"].overflowed
                rows.append(row)
                print(f"  ({name}: {overflowed} datagrams overflowed the radio's buffer)")
        finally:
            robot.stop()
    return rows


def print_shares(rows: list[TelemetryShare]) -> None:
    print("share of the line the robot uses (counted on the robot's clock)")
    print(
        f"  {'line':<36} {'capacity':>10} {'used':>10} {'share':>7} {'telemetry':>10}"
        f" {'BALANCE_STATE':>14} {'held back':>10}"
    )
    for r in rows:
        print(
            f"  {r.line:<36} {r.capacity_bps:>8.0f}/s {r.bytes_per_s:>8.0f}/s"
            f" {100 * r.share:>6.1f}% {100 * r.telemetry_share:>9.1f}%"
            f" {r.state_hz:>11.1f} Hz {r.held_back:>10}"
        )


#: Seconds of each exact-replay recording, after the start-up hold.
RECORD_S = 10.0


@dataclass(frozen=True)
class ReplayRate:
    """What a recording over ``line`` gives the analyser's exact replay."""

    line: str
    loop_hz: float
    state_hz: float
    covered: float
    """Share of the loop's ticks whose filter inputs the recording holds."""
    exact: bool
    max_pitch_diff_rad: float

    @property
    def replay_hz(self) -> float:
        """Ticks a second the replay steps through."""
        return self.covered * self.loop_hz


def measure_replay_rate(baud: int | None) -> ReplayRate:
    """A recording of the robot balancing over a pty of ``baud`` (None: loopback UDP)."""
    with tempfile.TemporaryDirectory() as tmp:
        robot = Serve(baud=baud) if baud is not None else Serve()
        rec = Path(tmp) / "line.mcap"
        try:
            recorder = subprocess.Popen(
                gs_command(robot.url, "record", str(rec), "--duration", f"{RECORD_S:g}"),
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
            assert recorder.stdout is not None
            recorder.stdout.readline()  # the banner: the parameters are in, the device shared
            subprocess.run(gs_command(robot.url, "balance"), capture_output=True, check=True)
            recorder.communicate(timeout=10 * RECORD_S + 60)
            subprocess.run(gs_command(robot.url, "stop"), capture_output=True, check=True)
        finally:
            robot.stop()
        log = load_log(rec)
        d = decimation(log.table("BALANCE_STATE"), log.tables.get(BATCH_TABLE), log.params)
        check = refilter(rec).summary()
    line = f"pty {baud:,} baud" if baud is not None else "UDP loopback"
    return ReplayRate(
        line,
        d.loop_hz,
        d.state_hz,
        d.covered,
        bool(check["replay_exact"]),
        float(check["replay_max_pitch_diff_rad"]),
    )


def replay_rates() -> list[ReplayRate]:
    return [measure_replay_rate(b) for b in (*BAUDS, None)]


def print_replay_rates(rows: list[ReplayRate]) -> None:
    print("exact replay each line gets (robot balancing; a `groundstation record` of it)")
    print(
        f"  {'line':<20} {'BALANCE_STATE':>14} {'ticks held':>11} {'replayed':>12}"
        f" {'refilter':>9} {'max diff':>10}"
    )
    for r in rows:
        print(
            f"  {r.line:<20} {r.state_hz:>11.1f} Hz {100 * r.covered:>9.1f} %"
            f" {r.replay_hz:>8.1f} Hz {'exact' if r.exact else 'not':>9}"
            f" {r.max_pitch_diff_rad:>10.1e}"
        )


#: The benchmark's sections, run in order: each measures and prints.
SECTIONS: list[Callable[[], None]] = [
    lambda: print_shares(telemetry_shares()),
    lambda: print_replay_rates(replay_rates()),
    # The on-board log's side of the same lines: downloads.
    lambda: links_logs.print_downloads(links_logs.downloads()),
]


def main(argv: list[str] | None = None) -> int:
    """All sections, or those named: ``shares``, ``replay``, ``downloads``."""
    names = ("shares", "replay", "downloads")
    wanted = argv if argv else list(names)
    for name in wanted:
        if name not in names:
            print(f"links.py: no section {name!r}; sections: {', '.join(names)}")
            return 2
    for name, section in zip(names, SECTIONS, strict=True):
        if name in wanted:
            section()
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
