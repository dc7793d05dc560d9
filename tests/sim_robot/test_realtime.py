"""The real-time robot as a user runs it: `groundstation sim serve` in its own process,
reached over real loopback UDP, TCP and a pty by the ground station's Connection."""

from __future__ import annotations

import os
import re
import select
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from protocol import messages as m
from protocol.client import Connection
from protocol.endpoint import Endpoint
from protocol.errors import CommandError, ParamError
from protocol.links import open_link, reaching_url
from protocol.log import log_records, read_log
from protocol.robot.modes import custom_mode
from protocol.signing import load_key, write_key
from sim_robot.realtime import battery_mv

SERVE_WAIT_S = 60.0


class Served:
    """A `sim serve` process, stopped by its own handle.

    Its stderr goes to a file (a pipe nobody drains could fill and stall it); the banner
    line on stdout is read with a deadline, so a robot that hangs fails the test.
    """

    def __init__(self, args: list[str], tmp: Path):
        self.log = tmp / f"onboard-{len(list(tmp.glob('onboard-*')))}.mcap"
        self.errors = tmp / f"{self.log.stem}.stderr"
        cmd = [sys.executable, "-m", "groundstation.cli", "sim", "serve", "--log", str(self.log)]
        with open(self.errors, "w") as err:
            self.proc = subprocess.Popen(
                [*cmd, *args], stdout=subprocess.PIPE, stderr=err, text=True, env=dict(os.environ)
            )
        assert self.proc.stdout is not None
        ready, _, _ = select.select([self.proc.stdout], [], [], SERVE_WAIT_S)
        line = self.proc.stdout.readline() if ready else ""
        if not line:
            self.stop()
            raise AssertionError(f"sim serve did not start: {self.errors.read_text()}")
        self.banner = line.strip()
        # Port 0 lets the system choose; the banner names what was bound.
        where = re.search(r"serving on (\S+)", self.banner)
        self.where = where.group(1) if where else ""

    @property
    def url(self) -> str:
        """The URL a ground station reaches this robot at."""
        return reaching_url(self.where)

    def stop(self) -> str:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.communicate(timeout=5)
        return self.errors.read_text()


@pytest.fixture
def serve(tmp_path: Path) -> Iterator[Callable[..., Served]]:
    started: list[Served] = []

    def start(*args: str) -> Served:
        s = Served(list(args), tmp_path)
        started.append(s)
        return s

    yield start
    for s in started:
        s.stop()


def wait_for(pred: Callable[[], Any], timeout: float = SERVE_WAIT_S, what: str = "") -> Any:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = pred()
        if value:
            return value
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")


def latest(conn: Connection, cls: type[m.Message], timeout: float = 5.0) -> Any:
    sub = conn.subscribe(cls)
    try:
        return sub.get(timeout).msg
    finally:
        conn.unsubscribe(sub)


def wait_mode(conn: Connection, mode: m.BalanceMode, timeout: float = 20.0) -> None:
    sub = conn.subscribe(m.BalanceState)
    try:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if sub.get(timeout).msg.mode == mode:
                return
        raise AssertionError(f"mode {mode.name} not reached")
    finally:
        conn.unsubscribe(sub)


def test_udp_robot_speaks_standard_mavlink_and_runs_commands(serve: Callable[..., Served]) -> None:
    robot = serve("--listen", "udpin:127.0.0.1:0")
    assert re.fullmatch(r"udpin:127\.0\.0\.1:[1-9][0-9]*", robot.where), robot.banner
    with Connection(robot.url) as gcs:
        hb = gcs.wait_heartbeat(SERVE_WAIT_S)
        assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
        assert hb.type == m.MAV_TYPE_GROUND_ROVER and hb.autopilot == m.MAV_AUTOPILOT_GENERIC
        assert hb.custom_mode == custom_mode(m.BalanceMode.IDLE)

        # BALANCE_STATE at the loop rate: consecutive samples are one tick apart.
        sub = gcs.subscribe(m.BalanceState)
        stamps = [sub.get(5).msg.time_usec for _ in range(100)]
        gcs.unsubscribe(sub)
        steps = np.diff(stamps)
        assert np.median(steps) == 5000

        out = gcs.command(m.Cmd.BALANCE)
        assert out.result == m.Result.ACCEPTED
        wait_mode(gcs, m.BalanceMode.BALANCE)
        att = latest(gcs, m.Attitude)
        state = latest(gcs, m.BalanceState)
        assert abs(att.pitch) < 0.05 and abs(state.pitch) < 0.05

        # Parameters: full list, a verified set, a refusal with the robot's reason.
        params = gcs.param_list()
        assert params["BAL_K1"] == pytest.approx(110.5) and len(params) >= 40
        assert gcs.param_set("POS_KD", 8.0) == pytest.approx(8.0)
        with pytest.raises(
            ParamError, match=r"LOOP_RATE: 50000 is outside the range 100 \.\. 1000"
        ):
            gcs.param_set("LOOP_RATE", 50000)
        # A restart-only parameter is accepted, with a note that is not a refusal.
        assert gcs.param_set("LOOP_RATE", 100) == 100

        # A refused command comes back with its reason.
        refused = gcs.command(m.Cmd.DO_SET_MODE, 1, 99)
        assert refused.result == m.Result.DENIED and "99" in refused.reason

        out = gcs.command(m.Cmd.GOTO, 0.3)
        assert out.result == m.Result.ACCEPTED
        wait_for(lambda: abs(latest(gcs, m.BalanceState).x - 0.3) < 0.03, 30, "arrival at 0.3 m")

        loop = latest(gcs, m.BalanceLoop, 5)
        assert loop.rate == 200 and loop.ticks > 0
    robot.stop()
    info = read_log(robot.log)
    records = log_records(info)
    assert not info.truncated
    assert info.info["source"] == "sim_robot"
    state = info.tables["BALANCE_STATE"].columns
    # The on-board log is at the full loop rate, every tick.
    assert set(np.diff(state["time_usec"]).tolist()) == {5000}
    changes = [r.fields for r in records if r.name == "PARAM_VALUE"]
    assert any(
        c["param_id"] == "POS_KD" and c["param_value"] == pytest.approx(8.0) for c in changes
    )
    assert info.params["POS_KD"] == pytest.approx(7.5)


def test_two_clients_share_the_robot(serve: Callable[..., Served]) -> None:
    robot = serve("--listen", "udpin:127.0.0.1:0")
    with Connection(robot.url) as a, Connection(robot.url) as b:
        a.wait_heartbeat(SERVE_WAIT_S)
        b.wait_heartbeat(SERVE_WAIT_S)
        assert a.command(m.Cmd.BALANCE).accepted
        # b sees what a did, and can command too.
        wait_mode(b, m.BalanceMode.BALANCE)
        assert b.command(m.Cmd.STOP).accepted
        wait_mode(a, m.BalanceMode.IDLE)


def test_the_battery_reading_follows_the_supply(serve: Callable[..., Served]) -> None:
    robot = serve("--listen", "udpin:127.0.0.1:0", "--set", "MOT_VSUP=12")
    with Connection(robot.url) as gcs:
        gcs.wait_heartbeat(SERVE_WAIT_S)
        assert latest(gcs, m.SysStatus).voltage_battery == 12000  # mV
        # MOT_VSUP changes live; a SYS_STATUS sent before the change may still arrive.
        assert gcs.param_set("MOT_VSUP", 18.5) == 18.5
        wait_for(lambda: latest(gcs, m.SysStatus).voltage_battery == 18500, 20, "18.5 V")
    # uint16 mV: the top value means unknown, so a supply beyond it reads just below.
    assert battery_mv(24.0) == 24000 and battery_mv(100.0) == 0xFFFE


def test_signed_robot_ignores_unsigned_commands(
    serve: Callable[..., Served], tmp_path: Path
) -> None:
    key_file = tmp_path / "robot.key"
    write_key(key_file)
    key = load_key(key_file)
    robot = serve("--listen", "udpin:127.0.0.1:0", "--key", str(key_file))
    assert "signed" in robot.banner
    with Connection(robot.url, key=key) as signed:
        signed.wait_heartbeat(SERVE_WAIT_S)
        with Connection(robot.url) as plain, pytest.raises(CommandError):
            plain.command(m.Cmd.BALANCE, tries=2, timeout=0.5)
        assert latest(signed, m.BalanceState).mode == m.BalanceMode.IDLE
        assert signed.command(m.Cmd.BALANCE).accepted


def test_pty_robot(serve: Callable[..., Served]) -> None:
    robot = serve("--pty")
    match = re.search(r"(/dev/pts/\d+)", robot.banner)
    assert match, robot.banner
    with Connection(f"{match.group(1)},115200") as gcs:
        gcs.wait_heartbeat(SERVE_WAIT_S)
        assert gcs.param_get("KF_Q_BIAS") == pytest.approx(0.004)
        assert gcs.command(m.Cmd.BALANCE).accepted


def test_tcp_robot(serve: Callable[..., Served]) -> None:
    robot = serve("--listen", "tcpin:127.0.0.1:0")
    with Connection(robot.url) as gcs:
        gcs.wait_heartbeat(SERVE_WAIT_S)
        assert gcs.command(m.Cmd.BALANCE).accepted


def test_losing_the_ground_station_while_driving_stops_the_robot(
    serve: Callable[..., Served],
) -> None:
    robot = serve("--listen", "udpin:127.0.0.1:0", "--set", "FS_GCS_TIMEOUT=2")
    with Connection(robot.url) as gcs:
        gcs.wait_heartbeat(SERVE_WAIT_S)
        assert gcs.command(m.Cmd.BALANCE).accepted
        wait_mode(gcs, m.BalanceMode.BALANCE)
        assert gcs.command(m.Cmd.DRIVE, 0.3, 0.0).accepted
        wait_mode(gcs, m.BalanceMode.DRIVE)
    # The ground station is gone: no more heartbeats (they came at 1 Hz, well inside the
    # 2 s timeout). A passive observer, which sends no heartbeat, watches the robot notice.
    observer = Endpoint(open_link(robot.url), 254, 1)
    try:
        ask = m.ParamRequestRead(1, 1, b"FS_TILT", -1)

        def stopped() -> bool:
            observer.send(ask)  # any frame makes the robot send us its telemetry
            states = [x for _p, x in observer.poll(0.1) if isinstance(x, m.BalanceState)]
            return any(
                s.flags & m.StateFlags.GCS_LOST
                and s.mode == m.BalanceMode.BALANCE
                and abs(s.velocity) < 0.02
                for s in states
            )

        wait_for(stopped, 20, "the robot to stop and hold after losing the ground station")
    finally:
        observer.link.close()
    robot.stop()
    info = read_log(robot.log)
    records = log_records(info)
    state = info.tables["BALANCE_STATE"].columns
    modes = state["mode"]
    drove = np.flatnonzero(modes == m.BalanceMode.DRIVE)
    assert drove.size, "never drove"
    after = modes[drove[-1] + 1 :]
    assert after.size and (after == m.BalanceMode.BALANCE).all()
    assert state["velocity"][drove].max() > 0.2
    texts = [r.fields["text"] for r in records if r.name == "STATUSTEXT"]
    assert any("ground station" in t.lower() or "gcs" in t.lower() for t in texts), texts


def serve_error(args: list[str]) -> str:
    """The one line `sim serve` prints on stderr when it refuses ``args``."""
    proc = subprocess.run(
        [sys.executable, "-m", "groundstation.cli", "sim", "serve", "--duration", "1", *args],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode != 0
    assert "Traceback" not in proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    return lines[0]


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--listen", "bogus:1:2:3"], "bogus"),
        (["--listen", "udpin:127.0.0.1:99999"], "99999"),
        (["--listen", "/dev/does-not-exist,57600"], "/dev/does-not-exist"),
        (["--key", "/nonexistent/key"], "/nonexistent/key"),
        (["--set", "BAL_K1=inf"], "BAL_K1"),
    ],
)
def test_bad_input_is_one_line_and_no_traceback(args: list[str], needle: str) -> None:
    assert needle in serve_error(args)


def test_port_in_use_and_short_key(tmp_path: Path) -> None:
    short = tmp_path / "short.key"
    short.write_bytes(b"0123")
    assert "short.key" in serve_error(["--key", str(short)])
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        assert "already in use" in serve_error(["--listen", f"udpin:127.0.0.1:{port}"])
