"""Ground-station benchmark: ingest into MCAP, command round trip, CLI start-up.

Run ``python bench/ingest.py``. Three figures, each printed beside a reference measured
in the same run:

1. Ingest: frames/s that the receive path, decoding and MCAP recording sustain with
   nothing dropped. A sender process paces the robot's telemetry (the frames of
   bench/protocol.py) over loopback UDP into a ground station (Connection + Recorder
   on its own thread, writing a real MCAP file) at rising rates, for a few seconds each;
   a rate is sustained when every frame sent was received in sequence and written.
   Goal >= 5,000 frames/s (25 times the robot's 200 Hz state stream). Beside it: the
   same pipeline without the socket, as fast as it goes, against pymavlink's bare
   ``parse_buffer`` on the same frames.
2. Command round trip: ``goto`` sent through a Session to ``sim serve`` (its own process,
   streaming at 200 Hz) until its COMMAND_ACK, p50/p99/max over a few hundred commands;
   goal p99 <= 20 ms. Beside it: a bare UDP echo on loopback, and the whole
   ``groundstation goto`` process as a user runs it.
3. Start-up: ``groundstation status --help`` as a process, median of several runs;
   goal <= 0.5 s. Beside it: ``python -c pass``.
"""

from __future__ import annotations

import multiprocessing as mp
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

_ROOT = Path(__file__).resolve().parent.parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _ROOT / "bench"]
sys.path.insert(0, str(_ROOT))

# bench/protocol.py is named like the package it measures.
from bench import protocol as bench_protocol  # noqa: E402
from bench.harness import Serve  # noqa: E402
from groundstation.recorder import Recorder, open_recording  # noqa: E402
from groundstation.session import Session  # noqa: E402
from protocol import messages as m  # noqa: E402
from protocol.client import Connection, Received  # noqa: E402
from protocol.endpoint import Endpoint  # noqa: E402
from protocol.links import Peer, open_link  # noqa: E402

RATES = (5_000, 10_000, 20_000, 40_000)
SECONDS = 3.0
GOAL_INGEST = 5_000
COMMANDS = 300
GOAL_RTT_MS = 20.0
STARTS = 7
GOAL_START_S = 0.5


# -- 1. ingest ------------------------------------------------------------------------------


def _send(port: int, rate: int, seconds: float, ready: Any) -> None:
    """The sender process: the robot's frames at ``rate`` a second, paced every 2 ms."""
    import random

    frames = bench_protocol.build_frames(False, random.Random(1))
    frames = frames[: len(frames) // 256 * 256]  # sequence numbers run on across the wrap
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.connect(("127.0.0.1", port))
    ready.set()
    start = time.perf_counter()
    sent = 0
    total = int(rate * seconds)
    while sent < total:
        due = min(total, int((time.perf_counter() - start) * rate))
        while sent < due:
            sock.send(frames[sent % len(frames)])
            sent += 1
        time.sleep(0.002)
    sock.close()


def ingest_at(rate: int, folder: Path) -> dict[str, float]:
    """Send ``rate`` frames/s for SECONDS into a recording ground station; the counts."""
    path = folder / f"ingest-{rate}.mcap"
    with Connection("udpin:127.0.0.1:0") as conn:
        port = int(conn.link.url.rpartition(":")[2])
        sub = conn.subscribe(maxsize=200_000)
        recorder = Recorder(open_recording(path, source="bench", params=None), robot_system=1)
        from groundstation.session import Pump

        pump = Pump(sub, recorder, "bench")
        ctx = mp.get_context("spawn")
        ready = ctx.Event()
        sender = ctx.Process(target=_send, args=(port, rate, SECONDS, ready))
        sender.start()
        ready.wait(30)
        sender.join(SECONDS + 30)
        expected = int(rate * SECONDS)
        deadline = time.monotonic() + 30
        while pump.fed + pump.dropped < sum(s.frames_ok for s in conn.stats().values()):
            if time.monotonic() > deadline:
                break
            time.sleep(0.05)
        time.sleep(0.2)
        stats = list(conn.stats().values())
        pump.stop()
        recorder.close(dropped=pump.dropped)
    received = sum(s.frames_ok for s in stats)
    lost = sum(s.seq_lost for s in stats)
    return {
        "sent": expected,
        "received": received,
        "lost": lost,
        "dropped": pump.dropped,
        "written": recorder.messages,
        "ok": float(received == expected and lost == 0 and recorder.messages == expected),
    }


def pipeline_rate(frames: list[bytes], folder: Path) -> float:
    """Frames/s of decoding and recording without the socket: Endpoint.feed, Recorder.feed."""
    link = open_link("udpin:127.0.0.1:0")
    try:
        endpoint = Endpoint(link, 255, 190)
        peer = Peer("udp", "127.0.0.1:14550")
        recorder = Recorder(
            open_recording(folder / "pipeline.mcap", source="bench", params=None), robot_system=1
        )
        start = time.perf_counter()
        for frame in frames:
            for msg in endpoint.feed(peer, frame):
                recorder.feed(Received(time.time(), peer, msg))
        recorder.close()
        return len(frames) / (time.perf_counter() - start)
    finally:
        link.close()


def bare_parse_rate(frames: list[bytes]) -> float:
    parser = m.MAVLink(None, 255, 190)
    parser.robust_parsing = True
    start = time.perf_counter()
    for frame in frames:
        parser.parse_buffer(frame)
    return len(frames) / (time.perf_counter() - start)


# -- 2. command round trip ----------------------------------------------------------------


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(q / 100 * (len(ordered) - 1)))]


def command_round_trips(url: str) -> list[float]:
    """Seconds from sending goto to its ACK, COMMANDS times, the robot streaming."""
    with Session(url, command="bench") as session:
        session.wait_robot()
        session.command(m.Cmd.BALANCE)
        time.sleep(1.5)  # the start-up hold
        times = []
        for k in range(COMMANDS):
            start = time.perf_counter()
            session.command(m.Cmd.GOTO, 0.01 * (k % 2))
            times.append(time.perf_counter() - start)
        return times


def udp_echo_round_trips(n: int) -> list[float]:
    """A bare loopback UDP echo (a thread), the floor of any round trip here."""
    server = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    server.bind(("127.0.0.1", 0))
    server.settimeout(0.5)
    stop = threading.Event()

    def echo() -> None:
        while not stop.is_set():
            try:
                data, addr = server.recvfrom(2048)
            except TimeoutError:
                continue
            server.sendto(data, addr)

    thread = threading.Thread(target=echo, daemon=True)
    thread.start()
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.connect(server.getsockname())
    times = []
    try:
        for _ in range(n):
            start = time.perf_counter()
            client.send(b"x" * 40)
            client.recv(2048)
            times.append(time.perf_counter() - start)
    finally:
        stop.set()
        thread.join(2)
        client.close()
        server.close()
    return times


def process_seconds(args: list[str], runs: int) -> list[float]:
    out = []
    for _ in range(runs):
        start = time.perf_counter()
        subprocess.run(args, capture_output=True, check=True, timeout=60)
        out.append(time.perf_counter() - start)
    return out


def main() -> int:
    import random

    frames = bench_protocol.build_frames(False, random.Random(1))
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        print("1. ingest: loopback UDP -> endpoint -> decoding -> MCAP recorder (frames/s)")
        print(f"   {'rate':>8} {'received':>9} {'lost':>6} {'dropped':>8} {'written':>8}  verdict")
        sustained = 0
        for rate in RATES:
            r = ingest_at(rate, folder)
            verdict = "no drops" if r["ok"] else "drops"
            print(
                f"   {rate:>8,} {int(r['received']):>9,} {int(r['lost']):>6} {int(r['dropped']):>8}"
                f" {int(r['written']):>8,}  {verdict}"
            )
            if not r["ok"]:
                break
            sustained = rate
        pipe = pipeline_rate(frames, folder)
        bare = bare_parse_rate(frames)
        print(
            f"   sustained without drops: {sustained:,} frames/s = {sustained / GOAL_INGEST:.1f}x"
            f" the goal of {GOAL_INGEST:,} ({'met' if sustained >= GOAL_INGEST else 'NOT met'})"
        )
        print(
            f"   without the socket: decoding + recording {pipe:,.0f} frames/s,"
            f" pymavlink's bare parse_buffer {bare:,.0f} frames/s (ratio {pipe / bare:.2f})"
        )

    print("2. command round trip: goto -> COMMAND_ACK, robot streaming at 200 Hz (ms)")
    robot = Serve(start_s=120)
    try:
        rtt = [t * 1e3 for t in command_round_trips(robot.url)]
        cli = process_seconds(
            [sys.executable, "-m", "groundstation.cli", "--connect", robot.url, "goto", "0"], 5
        )
    finally:
        robot.stop()
    echo = [t * 1e3 for t in udp_echo_round_trips(COMMANDS)]
    p99 = percentile(rtt, 99)
    print(
        f"   goto via Session: p50 {percentile(rtt, 50):.2f}, p99 {p99:.2f}, max {max(rtt):.2f}"
        f" over {len(rtt)} commands; goal p99 <= {GOAL_RTT_MS:g}:"
        f" {p99 / GOAL_RTT_MS:.2f} of it ({'met' if p99 <= GOAL_RTT_MS else 'NOT met'})"
    )
    print(
        f"   bare UDP echo on loopback: p50 {percentile(echo, 50):.3f}, p99"
        f" {percentile(echo, 99):.3f} (goto p99 / echo p99 = {p99 / percentile(echo, 99):.0f}x)"
    )
    print(
        f"   `groundstation goto 0` as a process, start to exit: median"
        f" {statistics.median(cli) * 1e3:.0f} ms"
    )

    print("3. start-up of the CLI (s, median of {STARTS} runs)".replace("{STARTS}", str(STARTS)))
    help_s = statistics.median(
        process_seconds([sys.executable, "-m", "groundstation.cli", "status", "--help"], STARTS)
    )
    bare_s = statistics.median(process_seconds([sys.executable, "-c", "pass"], STARTS))
    print(
        f"   groundstation status --help {help_s:.3f}, python -c pass {bare_s:.3f}"
        f" ({help_s / bare_s:.1f}x); goal <= {GOAL_START_S:g}:"
        f" {help_s / GOAL_START_S:.2f} of it ({'met' if help_s <= GOAL_START_S else 'NOT met'})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
