"""Faults benchmark: what a kill, a restart or an unplugged cable costs, measured end to end.

Run ``python bench/faults.py``. Every part is a real process on real sockets and ptys:

- a recording (`groundstation record`) killed with SIGKILL, several times: the seconds
  between the kill and the last message in the file (goal <= 1 s; the recorder flushes
  every 0.5 s);
- `groundstation drive` killed with SIGKILL while the robot drives (in a pseudo-terminal,
  a key held): the time from the kill to the robot standing still, from the robot's own
  telemetry on a link that sends no heartbeat, against FS_MAN_TIMEOUT plus the braking
  time; with no other ground station, the time to the robot's "GCS lost" text, against
  FS_GCS_TIMEOUT;
- the robot killed with SIGKILL and started again while a recording runs: the frames
  missing inside each segment of the file (their MAVLink sequence numbers; goal 0 on
  loopback), and the last state before the kill beside the last one a second receiver got;
- a serial device (the robot on a pty, reached through a symlink) unplugged and plugged
  back: the time from the symlink pointing at the new device to the first frame of the
  new segment in the recording (goal <= 3 s: the link retries at most every 2 s).

The tests (``tests/end_to_end/test_faults.py``) run the same scenarios once and assert
the goals; this prints the figures over several runs.
"""

from __future__ import annotations

import base64
import contextlib
import itertools
import json
import os
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

_ROOT = Path(__file__).resolve().parent.parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _ROOT / "bench"]
sys.path.insert(0, str(_ROOT))

from mcap.reader import make_reader  # noqa: E402

from bench.harness import Command, Serve, Terminal, gs_command  # noqa: E402
from protocol import messages as m  # noqa: E402
from protocol.endpoint import Endpoint  # noqa: E402
from protocol.links import open_link  # noqa: E402
from protocol.log import RAW_TOPIC, log_records, read_log  # noqa: E402
from protocol.services import StatustextAssembler  # noqa: E402

#: Small failsafe timeouts keep the runs short (FS_GCS_TIMEOUT's least value is 1.5 s).
FS_MAN_TIMEOUT_S = 0.3
FS_GCS_TIMEOUT_S = 1.5
#: A quick brake, so that stopping is mostly the failsafe's own delay.
DRV_ACCEL = 2.0
DRV_SPEED = 0.3
#: Standing still: the reference at rest and the wheels slower than this.
STILL_M_S = 0.05
#: What the robot's loop, braking to a stand and the observer add to a timeout.
MARGIN_S = 0.6
FAILSAFE_SETS = (
    f"FS_MAN_TIMEOUT={FS_MAN_TIMEOUT_S}",
    f"FS_GCS_TIMEOUT={FS_GCS_TIMEOUT_S}",
    f"DRV_ACCEL={DRV_ACCEL}",
    f"DRV_SPEED={DRV_SPEED}",
)


@dataclass
class Seen:
    """A BALANCE_STATE as the timeline saw it: its arrival (monotonic s) and fields."""

    at: float
    state: Any


class Timeline:
    """The robot on a link that sends no heartbeat (so it keeps no failsafe quiet):
    every BALANCE_STATE and STATUSTEXT with its arrival time (monotonic seconds)."""

    def __init__(self, url: str):
        self.endpoint = Endpoint(open_link(url), 254, 1)
        self.states: list[Seen] = []
        self.texts: list[tuple[float, str]] = []
        self._assembler = StatustextAssembler()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="timeline", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        ask = m.ParamRequestRead(1, 1, b"FS_TILT", -1)
        next_ask = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_ask:
                self.endpoint.send(ask)  # stays a peer of the robot without a heartbeat
                next_ask = now + 0.5
            for _peer, msg in self.endpoint.poll(0.02):
                at = time.monotonic()
                with self._lock:
                    if isinstance(msg, m.BalanceState):
                        self.states.append(Seen(at, msg))
                    elif isinstance(msg, m.Statustext):
                        text = self._assembler.feed(msg)
                        if text is not None:
                            self.texts.append((at, text))

    def latest(self) -> Any:
        with self._lock:
            return self.states[-1].state if self.states else None

    def wait_robot_s(self, seconds: float, timeout: float = 60.0) -> None:
        """Until the robot's own clock has run ``seconds`` past the newest state seen
        now (the first one, if none has come yet): a span of the robot's stream, however
        fast this machine runs. Bounded by ``timeout``."""
        end = time.monotonic() + timeout
        while (start := self.latest()) is None:
            if time.monotonic() > end:
                raise RuntimeError("the robot sent no BALANCE_STATE")
            time.sleep(0.02)
        due = start.time_usec + round(seconds * 1e6)
        while (latest := self.latest()) is None or latest.time_usec < due:
            if time.monotonic() > end:
                raise RuntimeError(f"the robot's clock did not run {seconds} s")
            time.sleep(0.02)

    def since(self, t: float) -> list[Seen]:
        with self._lock:
            return [s for s in self.states if s.at >= t]

    def texts_since(self, t: float) -> list[tuple[float, str]]:
        with self._lock:
            return [x for x in self.texts if x[0] >= t]

    def wait(self, pred: Any, timeout: float) -> Any:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            s = self.latest()
            if s is not None and pred(s):
                return s
            time.sleep(0.02)
        return None

    def stop(self) -> None:
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join(5)
        if self._thread.is_alive():
            raise RuntimeError("the timeline's thread did not stop")
        self.endpoint.link.close()


def still_from(seen: list[Seen]) -> float | None:
    """The arrival of the first state from which on the robot stands still: out of
    MANUAL, its reference at rest and its wheels slower than STILL_M_S to the end."""
    start = None
    for prev, cur in itertools.pairwise(seen):
        s = cur.state
        still = (
            s.mode != m.BalanceMode.MANUAL
            and s.x_ref == prev.state.x_ref
            and abs(s.velocity) < STILL_M_S
        )
        if not still:
            start = None
        elif start is None:
            start = cur.at
    return start


# ---------------------------------------------------------------- the scenarios
@dataclass
class RecordKill:
    lost_s: float
    """Wall seconds between the kill and the last message in the file."""
    messages: int


def record_kill(tmp: Path, serve: Serve, hold_s: float) -> RecordKill:
    """`record` for ``hold_s`` s, then SIGKILL; what the file kept."""
    path = tmp / f"killed-{time.monotonic_ns()}.mcap"
    with contextlib.ExitStack() as stack:
        rec = Command(serve.url, "record", str(path), out=path.with_suffix(".out"))
        stack.callback(rec.close)
        rec.wait_for("recording")
        time.sleep(hold_s)
        killed_at = rec.kill()
    contents = read_log(path)
    records = log_records(contents)
    last = max(r.log_time_ns for r in records) * 1e-9
    return RecordKill(killed_at - last, len(records))


@dataclass
class DriveKill:
    man_timeout_s: float
    gcs_timeout_s: float
    speed_m_s: float
    """The robot's speed when the drive was killed."""
    to_still_s: float | None
    """From the kill to the robot standing still (its own telemetry)."""
    to_gcs_lost_s: float | None
    """From the kill to the robot's "GCS lost" text (None: none came)."""
    gcs_silence_s: float | None
    """The silence the robot had counted on its own clock when it said the ground station
    was lost (from its text; None: none came)."""
    manual_lost: bool
    """The robot said its remote was gone (FS_MAN_TIMEOUT)."""
    fell: bool
    after: list[Seen] = field(default_factory=list)

    @property
    def still_bound_s(self) -> float:
        """FS_MAN_TIMEOUT, the braking from the speed it had, and a margin."""
        return self.man_timeout_s + self.speed_m_s / DRV_ACCEL + MARGIN_S


def _silence(text: str) -> float:
    """The seconds of silence a "GCS lost: no ground station heartbeat for X s" names."""
    found = re.search(r"for ([0-9.]+) s", text)
    assert found, text
    return float(found.group(1))


def drive_kill(tmp: Path, *, other_gcs: bool, watch_s: float = 4.0) -> DriveKill:
    """`drive` killed with -9 while the robot drives forward; ``other_gcs`` keeps a
    `status --watch` connected meanwhile."""
    with contextlib.ExitStack() as stack:  # each stopped, whatever the others do
        serve = Serve(*[a for s in FAILSAFE_SETS for a in ("--set", s)])
        stack.callback(serve.stop)
        timeline = Timeline(serve.url)
        stack.callback(timeline.stop)
        subprocess.run(
            gs_command(serve.url, "balance", "--wait"), check=True, capture_output=True, timeout=90
        )
        if other_gcs:
            other = Command(
                serve.url, "status", "--watch", "--interval", "0.5", out=tmp / "status.out"
            )
            stack.callback(other.finish)
            other.wait_for("mode")
        term = Terminal("--connect", serve.url, "drive")
        stack.callback(term.close)
        term.wait_for("HOLDING")
        end = time.monotonic() + 20
        while time.monotonic() < end:  # the key held until it drives
            term.type(b"w")
            time.sleep(1 / 30)
            s = timeline.latest()
            if s is not None and s.mode == m.BalanceMode.MANUAL and s.velocity > 0.4 * DRV_SPEED:
                break
        speed = timeline.latest().velocity
        t_kill = time.monotonic()
        os.kill(term.proc.pid, signal.SIGKILL)  # keys still "held": nothing centres the sticks
        term.proc.wait(10)
        time.sleep(max(watch_s, FS_GCS_TIMEOUT_S + 2.0))
        after = timeline.since(t_kill)
        texts = timeline.texts_since(t_kill)
    still = still_from(after)
    lost = [at for at, text in texts if text.startswith("GCS lost")]
    lost_texts = [text for _, text in texts if text.startswith("GCS lost")]
    return DriveKill(
        FS_MAN_TIMEOUT_S,
        FS_GCS_TIMEOUT_S,
        speed,
        None if still is None else still - t_kill,
        lost[0] - t_kill if lost else None,
        _silence(lost_texts[0]) if lost_texts else None,
        any(text.startswith("manual: no MANUAL_CONTROL") for _, text in texts),
        any(s.state.mode == m.BalanceMode.FALLEN for s in after),
        after,
    )


def robot_seqs(path: Path) -> list[tuple[int, int]]:
    """(log time ns, MAVLink sequence) of the robot's frames in the file, in order."""
    parser = m.MAVLink(None)
    out = []
    with open(path, "rb") as f:
        for _, _, message in make_reader(f).iter_messages(topics=[RAW_TOPIC], log_time_order=False):
            frame = base64.b64decode(json.loads(message.data)["frame"])
            msg = parser.decode(bytearray(frame))
            if msg.get_srcSystem() == m.ROBOT_SYSID:
                out.append((message.log_time, msg.get_seq()))
    return out


def gaps_by_segment(path: Path) -> tuple[list[int], list[int]]:
    """Frames missing inside each segment (sequence numbers), and frames per segment."""
    contents = read_log(path)
    starts = sorted(int(d["log_time_ns"]) for n, d in contents.metadata if n == "segment")
    seqs = robot_seqs(path)
    bounds = [0, *starts, 2**63]
    gaps, counts = [], []
    for lo, hi in itertools.pairwise(bounds):
        part = [s for t, s in seqs if lo <= t < hi]
        gaps.append(sum((b - a - 1) % 256 for a, b in itertools.pairwise(part)))
        counts.append(len(part))
    return gaps, counts


@dataclass
class RobotRestart:
    gaps: list[int]
    """Frames missing inside each segment."""
    frames: list[int]
    tail_missing_ms: float
    """The second receiver's last state before the kill less the file's, in robot ms."""
    segments: int


def robot_restart(tmp: Path, listen: str = "udpin:127.0.0.1:0") -> RobotRestart:
    """`record` on while the robot is killed with -9 and started again at its address
    (``listen``: UDP, where the recorder's heartbeats find the new robot, or TCP, where
    the recorder reconnects)."""
    path = tmp / f"restart-{time.monotonic_ns()}.mcap"
    with contextlib.ExitStack() as stack:  # each stopped, whatever the others do
        first = Serve(listen=listen)
        stack.callback(first.stop)
        rec = Command(first.url, "record", str(path), out=path.with_suffix(".out"))
        stack.callback(rec.close)
        timeline = Timeline(first.url)
        stack.callback(timeline.stop)
        rec.wait_for("recording")
        timeline.wait_robot_s(2.0)
        first.kill()
        time.sleep(0.3)
        timeline.stop()
        last_seen = timeline.latest().time_usec
        second = Serve(listen=first.where)
        stack.callback(second.stop)
        rec.wait_for("new segment", timeout=30)
        after = Timeline(second.url)
        stack.callback(after.stop)
        after.wait_robot_s(1.5)
        rec.finish()
    contents = read_log(path)
    records = log_records(contents)
    starts = [int(d["log_time_ns"]) for n, d in contents.metadata if n == "segment"]
    before = [
        r.fields["time_usec"]
        for r in records
        if r.name == "BALANCE_STATE" and (not starts or r.log_time_ns < starts[0])
    ]
    gaps, frames = gaps_by_segment(path)
    return RobotRestart(gaps, frames, (last_seen - max(before)) / 1000, len(starts))


@dataclass
class Replug:
    pickup_s: float
    """From the symlink pointing at the new device to the new segment's first frame."""
    segments: int
    second_part: int
    """BALANCE_STATE messages recorded from the second device."""
    shared: bool
    """A `status` on the same path afterwards went through the recorder's relay."""
    status_error: str


def serial_replug(tmp: Path) -> Replug:
    """`record` on a symlink to the robot's pty; the robot stopped (the device gone) and a
    new one started on a new pty, the symlink pointed at it."""
    link = tmp / f"ttyROBOT-{time.monotonic_ns()}"
    path = tmp / f"replug-{time.monotonic_ns()}.mcap"
    with contextlib.ExitStack() as stack:  # each stopped, whatever the others do
        first = Serve(pty=True)
        stack.callback(first.stop)
        link.symlink_to(first.where)
        rec = Command(f"{link},115200", "record", str(path), out=path.with_suffix(".out"))
        stack.callback(rec.close)
        rec.wait_for("recording")
        # The device that comes back gets another node (as a USB adapter may come back
        # as ttyUSB1): the second robot's pty is opened while the first still holds its.
        second = Serve(pty=True)
        stack.callback(second.stop)
        time.sleep(1.5)
        first.kill()  # the cable pulled: the device goes away
        time.sleep(0.5)
        fresh = link.with_suffix(".new")
        fresh.symlink_to(second.where)
        plugged_at = time.time()
        os.replace(fresh, link)  # the same path, a new device behind it
        rec.wait_for("new segment", timeout=30)
        # Another ground station given the same path finds the recorder's relay.
        status = subprocess.run(
            gs_command(f"{link},115200", "status"), capture_output=True, text=True, timeout=90
        )
        time.sleep(0.5)
        rec.finish()
    contents = read_log(path)
    records = log_records(contents)
    starts = [int(d["log_time_ns"]) for n, d in contents.metadata if n == "segment"]
    after = [
        r for r in records if r.name == "BALANCE_STATE" and starts and r.log_time_ns >= starts[0]
    ]
    pickup = starts[0] * 1e-9 - plugged_at if starts else float("nan")
    shared = status.returncode == 0 and "shared by another ground station" in status.stdout
    return Replug(pickup, len(starts), len(after), shared, status.stderr.strip())


# ---------------------------------------------------------------- the report
@contextlib.contextmanager
def scratch() -> Iterator[Path]:
    with tempfile.TemporaryDirectory(prefix="bench-faults-") as d:
        yield Path(d)


def main() -> int:
    kills, drives, restarts, replugs = 6, 3, 3, 3
    with scratch() as tmp:
        serve = Serve()
        try:
            lost = [record_kill(tmp, serve, 1.0 + 0.37 * k).lost_s for k in range(kills)]
        finally:
            serve.stop()
        alone = [drive_kill(tmp, other_gcs=False) for _ in range(drives)]
        shared = [drive_kill(tmp, other_gcs=True) for _ in range(drives)]
        rs = [robot_restart(tmp) for _ in range(restarts)]
        rs += [robot_restart(tmp, "tcpin:127.0.0.1:0") for _ in range(restarts)]
        rp = [serial_replug(tmp) for _ in range(replugs)]

    def span(xs: list[float]) -> str:
        return f"median {statistics.median(xs):.2f} s, max {max(xs):.2f} s"

    print(f"faults: recording killed -9 ({kills} kills): lost {span(lost)} (goal <= 1 s)")
    for label, runs in (("alone", alone), ("with status --watch", shared)):
        still = [r.to_still_s if r.to_still_s is not None else float("inf") for r in runs]
        bound = max(r.still_bound_s for r in runs)
        print(
            f"faults: drive killed -9 at {statistics.median(r.speed_m_s for r in runs):.2f} m/s,"
            f" {label}: standing still after {span(still)}"
            f" (FS_MAN_TIMEOUT {FS_MAN_TIMEOUT_S} s; goal <= {bound:.2f} s with braking and"
            f" margin); fell {sum(r.fell for r in runs)} of {len(runs)}"
        )
        lost_gcs = [r.to_gcs_lost_s for r in runs if r.to_gcs_lost_s is not None]
        print(
            f"faults:   GCS lost text in {len(lost_gcs)} of {len(runs)} runs"
            + (f", {span(lost_gcs)} after the kill" if lost_gcs else "")
            + f" (FS_GCS_TIMEOUT {FS_GCS_TIMEOUT_S} s; expected "
            + ("none: another ground station is there)" if runs is shared else "in every run)")
        )
    gaps = [g for r in rs for g in r.gaps]
    print(
        f"faults: robot killed -9 and restarted ({len(rs)} runs, UDP and TCP):"
        f" {sum(gaps)} frames missing"
        f" inside {len(gaps)} segments (goal 0),"
        f" {statistics.median(f for r in rs for f in r.frames)}"
        f" frames per segment; last state before the kill missing from the file by"
        f" {max(r.tail_missing_ms for r in rs):.0f} ms at most (goal <= 10 ms: two ticks)"
    )
    print(
        f"faults: serial device replugged ({replugs} runs):"
        f" picked up {span([r.pickup_s for r in rp])}"
        f" after the device came back (goal <= 3 s), {min(r.second_part for r in rp)} states"
        f" recorded from it at least; a second ground station on the path shared it in"
        f" {sum(r.shared for r in rp)} of {replugs}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
