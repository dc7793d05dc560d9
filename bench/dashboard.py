"""Dashboard benchmark: refresh rate and CPU share with the robot streaming at 200 Hz.

Run ``python bench/dashboard.py``. ``sim serve`` runs in its own process, balancing and
going back and forth (goto +-0.5 m, so that both plots move), streaming its full
telemetry (BALANCE_STATE at 200 Hz and the rest, about 270 messages/s). Measured on
each ground-station process as a user runs it, for WINDOW_S after a warm-up:

1. ``groundstation record FILE`` alone: the reference, the recorder's own cost;
2. ``groundstation monitor --record FILE`` on a pseudo-terminal of 120 x 36: the
   dashboard and the recorder in one process;
3. the same with ``--rerun save=FILE.rrd``: the Rerun feed a third consumer, writing;
4. the same with ``--rerun connect=PORT`` where no viewer listens: the feed's messages
   are dropped and counted (the goal is the same: a missing viewer must cost nothing).

2 to 4 run in turn, twice: on a shared machine the load drifts between runs; the mean
and the range are printed.

The pseudo-terminal answers Textual's query for synchronized output, so every frame the
dashboard writes is framed by ``ESC [ ? 2026 h`` and can be counted: the refresh rate is
frames written to the terminal per second (goal >= 10). CPU is the process's user +
system time from /proc over the window, as a share of one core (goal <= 25 % for the
dashboard with the recorder, with or without Rerun). Every recording's counts are
printed, and the Rerun feed's: neither the dashboard nor Rerun may cost the recording
anything (0 dropped).
"""

from __future__ import annotations

import fcntl
import os
import pty
import re
import signal
import struct
import subprocess
import sys
import tempfile
import termios
import threading
import time
from dataclasses import dataclass
from itertools import pairwise
from pathlib import Path
from statistics import mean
from typing import Any

_ROOT = Path(__file__).resolve().parent.parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _ROOT / "bench"]
sys.path.insert(0, str(_ROOT))

from bench.harness import Serve, gs_command  # noqa: E402
from groundstation.session import Session  # noqa: E402
from protocol import messages as m  # noqa: E402

WARMUP_S = 5.0
WINDOW_S = 15.0
GOAL_HZ = 10.0
GOAL_CPU = 25.0
SIZE = (120, 36)
SYNC_QUERY = b"\x1b[?2026$p"
SYNC_REPLY = b"\x1b[?2026;2$y"  # "supported, off": Textual then frames each update
SYNC_START = b"\x1b[?2026h"
CLK_TCK = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of process ``pid`` so far (s)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


class Pty:
    """A process on a pseudo-terminal of SIZE that answers the synchronized-output query
    and keeps the times at which each frame started."""

    def __init__(self, args: list[str]):
        self.master, slave = pty.openpty()
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", SIZE[1], SIZE[0], 0, 0))
        self.proc = subprocess.Popen(
            args, stdin=slave, stdout=slave, stderr=slave, start_new_session=True
        )
        os.close(slave)
        self.frames: list[float] = []
        self.tail = b""
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        keep = b""
        while True:
            try:
                data = os.read(self.master, 1 << 16)
            except OSError:
                return
            if not data:
                return
            now = time.monotonic()
            chunk = keep + data
            if SYNC_QUERY in chunk:
                os.write(self.master, SYNC_REPLY)
            self.frames += [now] * chunk.count(SYNC_START)
            # Too short to hold a whole marker: one split across two reads counts once.
            keep = chunk[-(len(SYNC_START) - 1) :]
            self.tail = (self.tail + data)[-4096:]

    def type(self, keys: bytes) -> None:
        os.write(self.master, keys)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)
        os.close(self.master)
        self._thread.join(5)


def shuttle(url: str, stop: threading.Event) -> None:
    """Keep the robot moving: goto +0.5 and -0.5 m in turn, every 4 s."""
    with Session(url, command="bench shuttle") as session:
        session.wait_robot()
        k = 0
        while not stop.wait(4.0):
            session.command(m.Cmd.GOTO, 0.5 if k % 2 == 0 else -0.5)
            k += 1


def measure(proc: subprocess.Popen[Any]) -> float:
    """The process's CPU share of one core (%) over WINDOW_S, after the warm-up."""
    time.sleep(WARMUP_S)
    if proc.poll() is not None:
        raise RuntimeError(f"{proc.args} exited early ({proc.returncode})")
    c0, t0 = cpu_seconds(proc.pid), time.monotonic()
    time.sleep(WINDOW_S)
    c1, t1 = cpu_seconds(proc.pid), time.monotonic()
    return 100.0 * (c1 - c0) / (t1 - t0)


RECORDED = re.compile(rb"recorded (\d+) messages in ([\d.]+) s \((\d+)/s\), (\d+) dropped")


def recorded(text: bytes) -> str:
    found = RECORDED.search(text)
    if found is None:
        return "no summary"
    n, s, rate, dropped = found.groups()
    return f"{int(n):,} messages in {float(s):.1f} s ({int(rate)}/s), {int(dropped)} dropped"


RERUN = re.compile(rb"rerun: ([\d,]+) messages sent, ([\d,]+) dropped")


def rerun_counts(text: bytes) -> str:
    found = RERUN.search(text)
    if found is None:
        return "no summary"
    sent, dropped = (g.decode() for g in found.groups())
    return f"{sent} messages sent to Rerun, {dropped} dropped"


@dataclass
class Monitored:
    """One ``monitor`` run: its CPU share (%), the frame times in the window, its output."""

    cpu: float
    frames: list[float]
    out: bytes


def monitor(url: str, *args: str) -> Monitored:
    """``monitor ARGS`` on a terminal of SIZE, measured (see :func:`measure`), then q."""
    term = Pty(gs_command(url, "monitor", *args))
    try:
        cpu = measure(term.proc)
        end = time.monotonic()
        start = end - WINDOW_S
        frames = [t for t in term.frames if start <= t <= end]
        term.type(b"q")
        term.proc.wait(30)
        time.sleep(0.2)
        return Monitored(cpu, frames, term.tail)
    finally:
        term.close()


ROUNDS = 2
BASE = "monitor + recorder"
#: The runs of ``monitor --record FILE`` and what is added (PORT: a free port, DIR: a
#: scratch folder).
CONFIGS: dict[str, list[str]] = {
    BASE: [],
    "save=FILE.rrd": ["--rerun", "save=DIR/saved.rrd"],
    "connect=PORT, no viewer": ["--rerun", "connect=PORT"],
}


def spread(runs: list[Monitored]) -> str:
    """The range of the runs' CPU shares, as (low-high)."""
    cpus = [r.cpu for r in runs]
    return f"({min(cpus):.1f}-{max(cpus):.1f})"


def verdict(cpu: float) -> str:
    met = "met" if cpu <= GOAL_CPU else "NOT met"
    return f"goal <= {GOAL_CPU:g} %: {cpu / GOAL_CPU:.2f} of it, {met}"


def main() -> int:
    from groundstation.rerun.sink import free_port

    robot = Serve(start_s=120)
    stop = threading.Event()
    mover = threading.Thread(target=shuttle, args=(robot.url, stop), daemon=True)
    try:
        with Session(robot.url, command="bench") as session:
            session.wait_robot()
            session.command(m.Cmd.BALANCE)
        time.sleep(2.0)  # the start-up hold
        mover.start()
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp)
            # 1. The recorder alone.
            rec = subprocess.Popen(
                gs_command(robot.url, "record", str(folder / "alone.mcap")),
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
            )
            cpu_rec = measure(rec)
            rec.send_signal(signal.SIGINT)
            rec_out, _ = rec.communicate(timeout=30)
            # 2. The dashboard and the recorder in one process, on a terminal; 3, 4. and
            # the Rerun feed beside them, saving, and to a viewer that is not there. In
            # turn, ROUNDS times: on a shared machine the load drifts between runs.
            runs: dict[str, list[Monitored]] = {name: [] for name in CONFIGS}
            for k in range(ROUNDS):
                for i, (name, extra) in enumerate(CONFIGS.items()):
                    args = [a.replace("PORT", str(free_port())).replace("DIR", tmp) for a in extra]
                    runs[name].append(
                        monitor(robot.url, "--record", str(folder / f"{k}-{i}.mcap"), *args)
                    )
            rrd_mb = (folder / "saved.rrd").stat().st_size / 1e6
    finally:
        stop.set()
        mover.join(10)
        robot.stop()

    mon = runs[BASE][0]
    frames = mon.frames
    cpu_mon = mean(r.cpu for r in runs[BASE])
    hz = len(frames) / WINDOW_S
    gaps = [b - a for a, b in pairwise(frames)]
    print(f"dashboard: `monitor --record` on a {SIZE[0]}x{SIZE[1]} terminal, robot at 200 Hz")
    print(
        f"   refresh: {hz:.1f} frames/s written to the terminal over {WINDOW_S:g} s"
        f" (goal >= {GOAL_HZ:g}: {hz / GOAL_HZ:.2f}x, {'met' if hz >= GOAL_HZ else 'NOT met'});"
        f" longest gap between frames {max(gaps) * 1e3:.0f} ms"
        if gaps
        else f"   refresh: {hz:.1f} frames/s (NOT met)"
    )
    print(
        f"   CPU, share of one core: monitor + recorder {cpu_mon:.1f} % {spread(runs[BASE])}"
        f" ({verdict(cpu_mon)}); the recorder alone"
        f" {cpu_rec:.1f} %, so the dashboard adds {cpu_mon - cpu_rec:.1f} %"
        f" ({cpu_mon / cpu_rec:.1f}x the recorder alone)"
    )
    print(f"   recorded beside the dashboard: {recorded(mon.out)}")
    print(f"   recorded alone:                {recorded(rec_out)}")
    print("Rerun beside them: `monitor --record FILE --rerun MODE`, robot at 200 Hz")
    for name in CONFIGS:
        if name == BASE:
            continue
        cpu = mean(r.cpu for r in runs[name])
        hz_run = mean(len(r.frames) for r in runs[name]) / WINDOW_S
        print(
            f"   {name:<24} CPU {cpu:.1f} % {spread(runs[name])} of one core ({verdict(cpu)});"
            f" {cpu - cpu_mon:+.1f} % over monitor + recorder; refresh {hz_run:.1f} frames/s"
        )
        for r in runs[name]:
            print(f"   {'':<24} recorded: {recorded(r.out)}; {rerun_counts(r.out)}")
    print(f"   the saved .rrd: {rrd_mb:.1f} MB for about {WARMUP_S + WINDOW_S:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
