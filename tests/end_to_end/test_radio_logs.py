"""What a 115,200-baud serial line carries for the analyser: `sim serve --pty --baud
115200 --log-dir`, the ground station on the pty as a user runs it.

- A recording over the line (`groundstation record`) has BALANCE_STATE slowed to fit
  and BALANCE_FILTER_INPUTS beside it: `log refilter` replays the robot's estimate
  within 1e-6 rad tick by tick, and `log tune` tunes it. Checked against the logged
  estimate (the replay identity).
- `log download` over the same line is the robot's file, byte for byte (the replay
  and the tuning run in this process: the commands' own output is tested elsewhere).
- While a download runs, the robot's BALANCE_LINK says so and `status` says that the
  telemetry is reduced (to 5 % of the line); its loop ran a tick for every period of its
  own clock meanwhile (BALANCE_LOOP's ticks against its time stamps). Whether a tick
  started late (an overrun) depends on how loaded this machine is, so the overrun count
  is not asserted here: bench/links_logs.py prints it before and after each download.
"""

from __future__ import annotations

import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from analysis.refilter import refilter
from analysis.tune import tune
from bench.harness import Serve, gs_command
from groundstation.cli.status import line_lines
from groundstation.onboard_logs import Downloaded, download, list_logs
from groundstation.session import Session
from groundstation.telemetry import TelemetryModel
from protocol import messages as m
from protocol.client import Received

BAUD = 115200


@pytest.fixture(scope="module")
def line(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, Path]]:
    tmp = tmp_path_factory.mktemp("line")
    serve = Serve(
        "--log-dir", str(tmp / "logs"), "--baud", str(BAUD), pty=True, errors=tmp / "err"
    )
    try:
        yield f"{serve.where.split()[0]},{BAUD}", tmp / "logs"
    finally:
        serve.stop()


def _gs(url: str, *args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run(gs_command(url, *args), capture_output=True, text=True, timeout=timeout)


def test_a_115200_recording_replays_exactly_and_tunes(
    line: tuple[str, Path], tmp_path: Path
) -> None:
    url, _ = line
    rec = tmp_path / "radio.mcap"
    recorder = subprocess.Popen(
        gs_command(url, "record", str(rec), "--duration", "9"),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(5.0)  # the recorder lists the parameters first, at the line's pace
    done = _gs(url, "balance")
    assert done.returncode == 0, done.stderr
    _, err = recorder.communicate(timeout=120)
    assert recorder.returncode == 0, err
    _gs(url, "stop")
    _gs(url, "sim", "reset")  # stood up again for the next test
    data = refilter(rec).summary()
    assert data["replay_basis"] and "BALANCE_FILTER_INPUTS" in data["replay_basis"]
    assert data["replay_exact"], data
    assert data["replay_max_pitch_diff_rad"] <= 1e-6
    assert data["unexplained_restarts"] == 0
    assert tune(rec, "als", with_surface=False).samples > 600


def test_a_download_over_115200_is_the_robots_file(line: tuple[str, Path], tmp_path: Path) -> None:
    url, folder = line
    with Session(url, command="test") as session:
        session.wait_robot(30.0)
        session.command(m.Cmd.BALANCE, *([0.0] * 6), 101.0)
        time.sleep(0.5)
        session.command(m.Cmd.STOP, *([0.0] * 6), 102.0)
    out = tmp_path / "down.mcap"
    ran = _gs(url, "log", "download", "--latest", "--out", str(out))
    assert ran.returncode == 0, ran.stderr
    assert out.read_bytes() == sorted(folder.glob("*.mcap"))[-1].read_bytes()


def _next(session: Session, cls: type[m.Message]) -> m.Message:
    sub = session.subscribe(cls)
    try:
        return sub.get(10.0).msg
    finally:
        session.unsubscribe(sub)


def test_a_download_over_115200_says_telemetry_is_reduced_and_every_tick_runs(
    line: tuple[str, Path], tmp_path: Path
) -> None:
    url, folder = line
    with Session(url, command="test") as session:
        session.wait_robot(30.0)
        session.command(m.Cmd.BALANCE, *([0.0] * 6), 201.0)
        time.sleep(0.5)
        session.command(m.Cmd.STOP, *([0.0] * 6), 202.0)
        listing = list_logs(session)
        before = _next(session, m.BalanceLoop)
        heard: list[Received] = []
        sub = session.subscribe()
        done: list[Downloaded] = []
        out = tmp_path / "down.mcap"
        fetch = threading.Thread(
            target=lambda: done.append(download(session, listing.entries[-1], out, listing))
        )
        fetch.start()
        while fetch.is_alive():
            heard += sub.drain()
            time.sleep(0.05)
        fetch.join()
        session.unsubscribe(sub)
        heard += sub.drain()
        after = _next(session, m.BalanceLoop)
    assert done and out.read_bytes() == sorted(folder.glob("*.mcap"))[-1].read_bytes()
    # Every period of the robot's clock had its tick while the download ran.
    period_us = 1e6 / 200
    assert after.ticks - before.ticks == round((after.time_usec - before.time_usec) / period_us)
    # The robot's own report says a download runs, and status says what that means.
    model = TelemetryModel()
    said = []
    for item in heard:
        model.feed(item.time, item.msg)
        if isinstance(item.msg, m.BalanceLink) and item.msg.log_data > 0:
            said.append(line_lines(model.snapshot(item.time))[-1])
    assert said, "no BALANCE_LINK said a download runs"
    assert all("telemetry reduced to 576 B/s (5 % of the line)" in text for text in said), said
