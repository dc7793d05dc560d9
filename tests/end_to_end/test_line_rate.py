"""Telemetry that fits: `sim serve` over a pty with a line rate (57,600 and 115,200
baud) and behind netem's radio line (5,760 bytes/s, with and without loss), watched by
the ground station's Connection.

The bytes are counted against the line on the robot's own clock (the time stamps of
what it sends), never as a wall-clock rate this machine must reach: in every stretch of
robot time the frames stamped in it hold no more than the line carries in that time and
the robot's burst. Commands are answered meanwhile, and SET_MESSAGE_INTERVAL is granted
at the nearest rate that fits; a grant the back-off changes is said unasked.

On the pty the bytes are also counted as a client reads them, per window of the wall
clock, against a bound derived from the pty's own UART emulation (never a rate this
machine must reach); and a recording over it holds the filter's inputs of every loop
tick, counted from its own rows, and replays exactly what the analyser says it did.
"""

from __future__ import annotations

import contextlib
import math
import os
import queue
import select
import subprocess
import termios
import time
import tty
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from analysis.load import load_log
from analysis.refilter import refilter
from analysis.replay.missing import FULL_COVER
from bench.harness import Serve, gs_command
from protocol import messages as m
from protocol.client import Connection
from protocol.links.line import BURST_S as LINE_BURST_S
from protocol.links.line import MIN_BURST as LINE_MIN_BURST
from protocol.netem import Impairments, LineRate, NetemProxy
from protocol.services.line_share import BURST_S, MIN_BURST, TELEMETRY_SHARE
from protocol.signing import load_key, write_key

#: Robot seconds watched per check.
WATCH_S = 4.0


@dataclass
class Watched:
    """What came in a stretch of the robot's time: (robot s, frame bytes, message), the
    robot s the earliest the frame can have been sent at; ``until`` the latest, frame by
    frame (the same for a frame stamped with its own time)."""

    frames: list[tuple[float, int, m.Message]]
    until: list[float]
    paused_s: float = 0.0
    """Robot seconds in the stretch while an action ran and nothing was counted."""

    def span_s(self) -> float:
        """The robot seconds in which frames were counted."""
        return self.frames[-1][0] - self.frames[0][0] - self.paused_s

    def count(self, cls: type[m.Message]) -> int:
        return sum(1 for _, _, msg in self.frames if isinstance(msg, cls))

    def worst_excess(self, rate: float) -> float:
        """The most bytes beyond ``rate`` x time over any stretch of robot time between
        two stamps, counting the frames surely sent within it (those whose earliest and
        latest times both fall inside it): never more than the robot sent then."""
        lo = np.array([t for t, _, _ in self.frames])
        hi = np.array(self.until)
        size = np.array([n for _, n, _ in self.frames], dtype=np.float64)
        stamps = np.unique(lo[lo == hi])
        worst = 0.0
        for s in stamps:
            inside = lo >= s
            order = np.argsort(hi[inside], kind="stable")
            ends = hi[inside][order]
            cum = np.concatenate([[0.0], np.cumsum(size[inside][order])])
            later = stamps[stamps >= s]
            held = cum[np.searchsorted(ends, later, side="right")]
            worst = max(worst, float(np.max(held - rate * (later - s))))
        return worst


def _robot_s(msg: m.Message) -> float | None:
    if isinstance(msg, m.BalanceState | m.BalanceTruth | m.BalanceLoop | m.BalanceLink):
        return float(msg.time_usec) * 1e-6
    if isinstance(msg, m.Attitude | m.LocalPositionNed):
        return float(msg.time_boot_ms) * 1e-3
    return None


def watch(conn: Connection, seconds: float, during: list[tuple[float, object]]) -> Watched:
    """Collect ``seconds`` of robot time; each (robot s from the start, action) of
    ``during`` runs when its time comes (a command answered while telemetry flows).
    Frames with no stamp of their own (HEARTBEAT, COMMAND_ACK, PARAM_VALUE, a
    BALANCE_FILTER_INPUTS batch, whose time is its first tick's and which may wait for
    room on the line) were sent between the stamps before and after them."""
    sub = conn.subscribe()
    frames: list[tuple[float, int, m.Message]] = []
    until: list[float] = []
    unstamped: list[int] = []  # frames since the last stamp, whose latest time is the next
    todo = sorted(during, key=lambda d: d[0])
    paused = 0.0
    paused_at: float | None = None  # the robot time an action began, until frames resume
    try:
        start: float | None = None
        last: float | None = None
        deadline = time.monotonic() + 20 * seconds + 30  # a hang guard only
        while start is None or last is None or last - start < seconds:
            assert time.monotonic() < deadline, "the robot's clock did not run"
            msg = sub.get(5.0).msg
            if msg.get_srcSystem() != m.ROBOT_SYSID:
                continue
            stamp = _robot_s(msg)
            if stamp is not None and paused_at is not None:
                paused, paused_at = paused + max(0.0, stamp - paused_at), None
            if stamp is not None:
                last = stamp
                start = stamp if start is None else start
                for k in unstamped:
                    until[k] = stamp
                unstamped.clear()
            if last is None:
                continue
            earliest = last
            if isinstance(msg, m.BalanceFilterInputs):
                # Sent once its last tick has run, maybe later: it waits for room.
                earliest = max(last, (msg.time_usec + 5000 * (msg.count - 1)) * 1e-6)
            frames.append((earliest, len(msg.get_msgbuf()), msg))
            until.append(earliest if stamp is not None else math.inf)
            if stamp is None:
                unstamped.append(len(frames) - 1)
            while todo and last - start >= todo[0][0]:
                _, action = todo.pop(0)
                assert callable(action)
                conn.unsubscribe(sub)  # the action waits; the watch resumes after it
                paused_at = last
                action()
                sub = conn.subscribe()
    finally:
        conn.unsubscribe(sub)
    return Watched(frames, until, paused)


@dataclass
class Answers:
    granted_hz: float | None = None
    param: float | None = None
    ack: m.Result | None = None


def _commands(conn: Connection, answers: Answers) -> list[tuple[float, object]]:
    def set_interval() -> None:
        sub = conn.subscribe(m.MessageInterval)
        try:
            outcome = conn.command(m.Cmd.SET_MESSAGE_INTERVAL, m.BalanceState.id, 5000.0)
            answers.ack = m.Result(outcome.result)
            # The grant's MESSAGE_INTERVAL is one frame that a lossy line may drop: asked
            # again, as a ground station does, a bounded number of times.
            for _ in range(10):
                try:
                    reply = sub.get(3.0).msg
                    break
                except queue.Empty:
                    conn.command(m.Cmd.GET_MESSAGE_INTERVAL, m.BalanceState.id)
            else:
                raise AssertionError("no MESSAGE_INTERVAL after ten asks")
            answers.granted_hz = 1e6 / reply.interval_us
        finally:
            conn.unsubscribe(sub)

    def get_param() -> None:
        answers.param = conn.param_get("FS_TILT")

    return [(1.0, set_interval), (2.0, get_param)]


def _asked_bytes(signed: bool = False) -> float:
    # By hand: each frame (ten bytes of header, the payload, two of checksum) at its
    # default rate: BALANCE_STATE 200 Hz, BALANCE_TRUTH 50 Hz, ATTITUDE and
    # LOCAL_POSITION_NED (40 B) and SYS_STATUS (55 B) 10 Hz.
    extra = 13 if signed else 0
    state = 12 + m.BalanceState.unpacker.size + extra
    truth = 12 + m.BalanceTruth.unpacker.size + extra
    return state * 200 + truth * 50 + (40 + 40 + 55 + 3 * extra) * 10


def _check(seen: Watched, answers: Answers, rate: float, *, lossy: bool = False) -> None:
    burst = max(MIN_BURST, rate * BURST_S)
    # The line is never oversubscribed, what went first (ACKs, replies) included.
    assert seen.worst_excess(rate) <= burst + 200, seen.worst_excess(rate)
    # Commands answered while telemetry is scaled; the ask granted at what fits.
    assert answers.ack == m.Result.ACCEPTED and answers.param == pytest.approx(45.0)
    # BALANCE_FILTER_INPUTS (every tick, ten a frame) goes first; the rest share what it
    # leaves of the streams' budget.
    room = TELEMETRY_SHARE * rate - 20 * (12 + m.BalanceFilterInputs.unpacker.size)
    fits = 200 * room / _asked_bytes()
    assert answers.granted_hz == pytest.approx(fits, rel=1e-3)
    # And the streams get what they are granted, counted on the robot's clock.
    # (Intervals between the states, not states: the first and last both count.)
    states = (seen.count(m.BalanceState) - 1) / seen.span_s()
    assert states <= fits * 1.05
    assert states >= fits * (0.6 if lossy else 0.85)


@pytest.fixture(scope="module", params=[57600, 115200], ids=lambda b: f"{b}-baud")
def pty_robot(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[Serve]:
    robot = Serve(baud=request.param, errors=tmp_path_factory.mktemp("pty") / "serve.stderr")
    yield robot
    robot.stop()


def test_a_pty_line_is_never_oversubscribed_and_commands_are_answered(pty_robot: Serve) -> None:
    baud = int(pty_robot.url.rsplit(",", 1)[1])
    with Connection(pty_robot.url) as conn:
        conn.wait_heartbeat(30)
        answers = Answers()
        seen = watch(conn, WATCH_S, _commands(conn, answers))
    _check(seen, answers, baud / 10)
    link = [msg for _, _, msg in seen.frames if isinstance(msg, m.BalanceLink)][-1]
    assert link.line_rate == baud / 10 and link.source == m.LineSource.BAUD


def _bytes_in_windows(path: str, windows_s: list[float]) -> list[tuple[float, int]]:
    """Bytes a client reads from the pty in windows of each length: (window s, bytes).

    Each window starts with the slave's input discarded (TCIFLUSH: the kernel's buffers
    and the line discipline's), so nothing sent before it is read in it; it lasts from a
    clock reading taken before the flush to one taken after its last read, so the
    window measured is never shorter than the one the bytes came in."""
    fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    try:
        tty.setraw(fd, termios.TCSANOW)
        out = []
        for length in windows_s:
            start = time.monotonic()
            termios.tcflush(fd, termios.TCIFLUSH)
            got = 0
            while time.monotonic() - start < length:
                ready, _, _ = select.select([fd], [], [], 0.01)
                if ready:
                    with contextlib.suppress(BlockingIOError):
                        got += len(os.read(fd, 65536))
            out.append((time.monotonic() - start, got))
        return out
    finally:
        os.close(fd)


def test_a_pty_line_carries_no_more_than_its_baud(pty_robot: Serve) -> None:
    # What a client reads off the pty, counted per window of the wall clock. The robot's
    # end writes to the pty through a UART-like transmit buffer that the line's budget
    # empties: over any stretch T at most baud/10 x T bytes and one burst
    # (protocol.links.line.ByteBudget: max(64 B, 10 ms of the line)) leave it. A chunk
    # let through just before a window began may be written just after: one burst more.
    # The transmit buffer's backlog never leaves faster than the budget, and a reader
    # that falls behind only reads less: the bound holds however loaded the machine.
    baud = int(pty_robot.url.rsplit(",", 1)[1])
    rate = baud / 10
    burst = max(LINE_MIN_BURST, int(rate * LINE_BURST_S))
    windows = _bytes_in_windows(pty_robot.where, [0.05, 0.2, 1.0, 3.0] * 2)
    for seconds, got in windows:
        assert got <= rate * seconds + 2 * burst, (seconds, got, rate * seconds)
    assert sum(got for _, got in windows) > 0  # the robot was sending meanwhile


def _ticks_covered(path: Path) -> tuple[int, int, float]:
    """From a recording alone: the loop's ticks (200 Hz) between its first and last
    BALANCE_STATE, how many of them it holds the filter inputs of (a BALANCE_STATE row,
    or a tick of a BALANCE_FILTER_INPUTS batch), and BALANCE_STATE's mean rate (Hz)."""
    log = load_log(path)
    period_us = 1e6 / 200
    state = np.asarray(log.tables["BALANCE_STATE"].columns["time_usec"], dtype=np.int64)
    ticks = set(state.tolist())
    batches = log.tables["BALANCE_FILTER_INPUTS"].columns
    for t0, count in zip(batches["time_usec"].tolist(), batches["count"].tolist(), strict=True):
        ticks.update(int(t0 + round(k * period_us)) for k in range(int(count)))
    first, last = int(state.min()), int(state.max())
    span_s = (last - first) * 1e-6
    inside = sum(1 for t in ticks if first <= t <= last)
    return round(span_s * 200) + 1, inside, (state.size - 1) / span_s


def test_a_recording_over_the_pty_replays_every_tick_as_it_claims(
    pty_robot: Serve, tmp_path: Path
) -> None:
    # The ground station as a user runs it: `record` on the pty, `balance` beside it
    # (through the holder's share of the device). What the recording holds, counted
    # from its own rows, is what the docs say the line gets (every tick of the loop,
    # docs/protocol.md; at most the batch in flight at either end missing) and what
    # the analyser says it replayed; and the replay is exact over it.
    rec = tmp_path / "line.mcap"
    recorder = subprocess.Popen(
        gs_command(pty_robot.url, "record", str(rec), "--duration", "10"),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        # The recorder holds the device and shares it once it has the parameters (its
        # banner says so): `balance` then comes through that share.
        assert recorder.stdout is not None
        ready, _, _ = select.select([recorder.stdout], [], [], 120)  # a hang guard only
        banner = recorder.stdout.readline() if ready else ""
        assert banner.startswith("recording "), banner
        balanced = subprocess.run(
            gs_command(pty_robot.url, "balance"), capture_output=True, text=True, timeout=120
        )
        assert balanced.returncode == 0, balanced.stderr
        _, err = recorder.communicate(timeout=120)
        assert recorder.returncode == 0, err
    finally:
        if recorder.poll() is None:
            recorder.kill()
            recorder.wait(10)
    stopped = subprocess.run(
        gs_command(pty_robot.url, "stop"), capture_output=True, text=True, timeout=120
    )
    assert stopped.returncode == 0, stopped.stderr
    ticks, held, state_hz = _ticks_covered(rec)
    assert ticks - held <= 2 * m.FILTER_BATCH, (ticks, held)
    # BALANCE_STATE itself carries a share of them only: the batches carry the rest.
    assert state_hz < 0.5 * 200
    data = refilter(rec).summary()
    assert data["replay_exact"] and data["replay_max_pitch_diff_rad"] <= 1e-6, data
    assert data["unexplained_restarts"] == 0
    assert f"({100 * held / ticks:.0f} % of them)" in str(data["replay_basis"]), data
    assert held / ticks >= FULL_COVER  # and the analyser calls it whole


@pytest.fixture(scope="module")
def bridged_robot(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Serve]:
    # A UDP radio bridge the robot cannot see: TEL_LINE_RATE tells it the line.
    errors = tmp_path_factory.mktemp("bridge") / "serve.stderr"
    robot = Serve("--set", "TEL_LINE_RATE=5760", errors=errors)
    yield robot
    robot.stop()


@pytest.mark.parametrize("loss", [0.0, 0.2], ids=["no-loss", "20-percent-loss"])
def test_a_radio_bridge_line_is_never_oversubscribed(bridged_robot: Serve, loss: float) -> None:
    host, port = bridged_robot.url.split(":")[1:]
    line = LineRate(5760.0)
    with NetemProxy((host, int(port)), Impairments(loss=loss), line=line, seed=16) as proxy:
        with Connection(proxy.url) as conn:
            conn.wait_heartbeat(30)
            answers = Answers()
            seen = watch(conn, WATCH_S, _commands(conn, answers))
        stats = proxy.stats()
    _check(seen, answers, 5760.0, lossy=loss > 0)
    # What the robot sent fitted the radio's buffer: nothing overflowed it.
    assert stats["down"].overflowed == 0, stats["down"]


def test_a_signing_robot_backs_off_on_its_radios_unsigned_status(tmp_path: Path) -> None:
    # No rate known to the robot (UDP, no TEL_LINE_RATE), signing required: the radio's
    # unsigned RADIO_STATUS is taken, and its filling buffer slows every stream, as
    # ArduPilot's streams slow; signed commands are answered meanwhile.
    key_file = tmp_path / "robot.key"
    write_key(key_file)
    robot = Serve("--key", str(key_file), errors=tmp_path / "serve.stderr")
    try:
        host, port = robot.url.split(":")[1:]
        line = LineRate(5760.0)
        with (
            NetemProxy(
                (host, int(port)), Impairments(), line=line, radio_status=True, seed=16
            ) as proxy,
            Connection(proxy.url, key=load_key(key_file)) as conn,
        ):
            conn.wait_heartbeat(30)
            sub = conn.subscribe(m.BalanceLink)
            try:
                report = None
                deadline = time.monotonic() + 60  # a hang guard only
                while report is None or report.slowdown < 20:
                    assert time.monotonic() < deadline, "the robot never backed off"
                    report = sub.get(10.0).msg
            finally:
                conn.unsubscribe(sub)
            assert report.source == m.LineSource.NONE and report.txbuf != 255
            slots = dict(zip(report.stream_id, report.granted, strict=True))
            # ArduPilot's back-off adds to the interval: 5 ms + the slowdown.
            assert slots[m.BalanceState.id] == pytest.approx(1000 / (5 + report.slowdown))
            assert conn.command(m.Cmd.REQUEST_MESSAGE, m.AutopilotVersion.id).accepted
    finally:
        robot.stop()


def test_a_changed_grant_is_announced_with_message_interval(tmp_path: Path) -> None:
    # The radio's filling buffer slows the streams (RADIO_STATUS txbuf, no rate known):
    # the robot says each new grant unasked, in MESSAGE_INTERVAL, and what it says is what
    # its next BALANCE_LINK reports granted. Nothing is asked of it meanwhile.
    robot = Serve(errors=tmp_path / "serve.stderr")
    try:
        host, port = robot.url.split(":")[1:]
        with (
            NetemProxy(
                (host, int(port)), Impairments(), line=LineRate(5760.0), radio_status=True, seed=16
            ) as proxy,
            Connection(proxy.url) as conn,
        ):
            sub = conn.subscribe(m.BalanceLink, m.MessageInterval)
            try:
                conn.wait_heartbeat(30)
                said: float | None = None  # the last BALANCE_STATE grant announced, us
                announced: list[float] = []
                agreed = 0
                deadline = time.monotonic() + 90  # a hang guard only
                # Three reports after an announcement that agree with it: a radio whose
                # buffer overflows may drop either, so agreement is looked for, not
                # asked of every pair.
                while agreed < 3:
                    assert time.monotonic() < deadline, (announced, agreed)
                    msg = sub.get(10.0).msg
                    if msg.get_srcSystem() != m.ROBOT_SYSID:
                        continue
                    if isinstance(msg, m.MessageInterval):
                        if msg.message_id == m.BalanceState.id:
                            said = float(msg.interval_us)
                            announced.append(said)
                        continue
                    slots = dict(zip(msg.stream_id, msg.granted, strict=True))
                    if said is not None and msg.slowdown > 0:
                        granted_us = 1e6 / slots[m.BalanceState.id]
                        if granted_us == pytest.approx(said, rel=1e-4):
                            agreed += 1
                            said = None
            finally:
                conn.unsubscribe(sub)
    finally:
        robot.stop()
    # ArduPilot's back-off: 5 ms of the loop plus a whole number of 20 ms steps.
    steps = [us >= 5000 and round((us - 5000) / 20000) * 20000 == us - 5000 for us in announced]
    assert all(steps), announced
