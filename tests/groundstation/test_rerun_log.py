"""``log view FILE --rerun MODE`` end to end, as a process, read back with rerun's reader.

Logs from real runs: a lockstep scenario's on-board log, and a recording of the
real-time robot over loopback UDP made from a ground-station Connection (receive times).
The command runs through the real ``groundstation`` entry point.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import psutil
import pytest

from groundstation.rerun import blueprint as bp
from groundstation.rerun import entities as e
from groundstation.rerun import robot3d
from groundstation.rerun.readback import scalar_column, summarize
from groundstation.rerun.sink import free_port
from groundstation.rerun.timebase import RECEIVE_TIME, ROBOT_TIME
from protocol import messages as m
from protocol.client import Connection
from protocol.log import LogWriter, log_records, read_log
from protocol.services import statustext_messages
from sim_robot.onboard_log import write_scenario_log
from sim_robot.realtime import running_robot
from sim_robot.scenarios import run_scenario

ENTRY = "from groundstation.cli import main; main.main()"
TIMEOUT_S = 120


def run_cli(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", ENTRY, *args],
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
        env=env,
    )


def one_error_line(result: subprocess.CompletedProcess[str]) -> str:
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr
    assert lines[0].startswith("groundstation: error: ")
    return lines[0]


@pytest.fixture(scope="module")
def scenario_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("scenario") / "fig11.mcap"
    write_scenario_log(path, run_scenario("fig11", duration=2.0, seed=0))
    return path


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The real-time robot balancing, a parameter set and a refused command, recorded."""
    path = tmp_path_factory.mktemp("recording") / "recording.mcap"
    with running_robot(seed=0) as (_server, url), Connection(url) as gcs:
        sub = gcs.subscribe()
        gcs.wait_heartbeat(10)
        params = gcs.param_list()
        with LogWriter(path, source="test", clock="unix", params=params) as rec:

            def record_for(seconds: float) -> None:
                end = time.monotonic() + seconds
                while time.monotonic() < end:
                    for item in sub.drain():
                        rec.write(item.msg, int(item.time * 1e9))
                    time.sleep(0.02)

            record_for(0.3)
            assert gcs.command(m.Cmd.BALANCE).result == m.Result.ACCEPTED
            record_for(1.5)
            gcs.param_set("KF_R", 0.2)
            assert gcs.command(m.Cmd.PITCH, 40.0).result != m.Result.ACCEPTED  # beyond limits
            record_for(0.5)
    return path


def _counts(path: Path) -> dict[str, int]:
    info = read_log(path)
    records = log_records(info)
    counts: dict[str, int] = {}
    for r in records:
        counts[r.name] = counts.get(r.name, 0) + 1
    return counts


ALL_VIEWS = set(bp.ALL_VIEWS)
STATE_ENTITIES = [s.path for s in (e.PITCH, e.PITCH_ACCEL, e.PITCH_REF, e.POSITION, e.YAW)] + [
    e.TORQUE_LEFT.path,
    e.INNOVATION_BOUND,
    e.COV_ANGLE.path,
    robot3d.ROBOT,
    robot3d.BODY,
    f"{robot3d.WHEELS['left']}/spin",
    robot3d.TARGET,
]
TRUTH_ENTITIES = [e.PITCH_TRUE.path, e.POSITION_TRUE.path, e.YAW_TRUE.path]


def test_an_onboard_log_saved_and_read_back(scenario_log: Path, tmp_path: Path) -> None:
    rrd = tmp_path / "fig11.rrd"
    result = run_cli("log", "view", str(scenario_log), "--rerun", f"save={rrd}")
    assert result.returncode == 0, result.stderr
    counts = _counts(scenario_log)
    assert f"{counts['BALANCE_STATE']:,} BALANCE_STATE" in result.stdout
    assert str(rrd) in result.stdout

    got = summarize(rrd)
    for entity in STATE_ENTITIES:
        assert got.rows[entity] == counts["BALANCE_STATE"], entity
        assert got.timelines[entity] == {ROBOT_TIME}, entity  # an on-board log: boot clock
    for entity in TRUTH_ENTITIES:
        assert got.rows[entity] == counts["BALANCE_TRUTH"], entity
    assert got.rows[e.EVENTS_STATUSTEXT] == counts["STATUSTEXT"]
    assert got.rows[e.MODE] == 2  # start-up hold, then balance
    assert {robot3d.BODY, robot3d.FLOOR, e.PITCH.path} <= got.static
    assert {name for _cls, name in got.views} == ALL_VIEWS

    # The plotted pitch is the logged one in degrees, at its own robot time.
    info = read_log(scenario_log)
    state = info.tables["BALANCE_STATE"].columns
    t, pitch = scalar_column(rrd, e.PITCH.path, ROBOT_TIME)
    np.testing.assert_array_equal(t, state["time_usec"] * 1000)
    np.testing.assert_allclose(pitch, state["pitch"] * 180 / math.pi, rtol=1e-12)


def test_a_recording_has_robot_and_receive_time(recording: Path, tmp_path: Path) -> None:
    rrd = tmp_path / "recording.rrd"
    result = run_cli("log", "view", str(recording), "--rerun", f"save={rrd}")
    assert result.returncode == 0, result.stderr
    counts = _counts(recording)
    got = summarize(rrd)
    for entity in STATE_ENTITIES:
        assert got.rows[entity] == counts["BALANCE_STATE"], entity
        assert got.timelines[entity] == {ROBOT_TIME, RECEIVE_TIME}, entity
    for entity in TRUTH_ENTITIES:
        assert got.rows[entity] == counts["BALANCE_TRUTH"], entity
    assert got.rows[e.LOOP_P99.path] == counts["BALANCE_LOOP"]
    assert got.rows[e.EVENTS_COMMANDS] == counts["COMMAND_ACK"]
    # Untimed events sit on the robot-time plots too.
    assert got.timelines[e.EVENTS_STATUSTEXT] == {ROBOT_TIME, RECEIVE_TIME}
    assert got.rows[e.EVENTS_PARAMS] == 1  # KF_R 0.15 -> 0.2; the listing is no event
    assert got.rows[e.EVENTS_STATUSTEXT] >= 2  # balancing, and the refusal's reason
    assert {name for _cls, name in got.views} == ALL_VIEWS


def test_spawn_without_a_display_saves_beside_the_log(scenario_log: Path, tmp_path: Path) -> None:
    log = tmp_path / "run.mcap"
    log.write_bytes(scenario_log.read_bytes())
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    result = run_cli("log", "view", str(log), env=env)  # spawn is the default
    assert result.returncode == 0, result.stderr
    rrd = log.with_suffix(".rrd")
    assert f"no display for a viewer: saving to {rrd}" in result.stderr
    assert summarize(rrd).rows[e.PITCH.path] == _counts(log)["BALANCE_STATE"]


def test_a_viewer_that_does_not_answer_is_one_clear_error(scenario_log: Path) -> None:
    port = free_port()  # nothing listens there
    result = run_cli("log", "view", str(scenario_log), "--rerun", f"connect=127.0.0.1:{port}")
    assert result.returncode == 3  # no answer
    line = one_error_line(result)
    assert f"no Rerun viewer answers at rerun+http://127.0.0.1:{port}/proxy" in line


def test_a_log_without_balance_state_names_what_it_has(tmp_path: Path) -> None:
    log = tmp_path / "heartbeats.mcap"
    with LogWriter(log, source="test", clock="boot") as w:
        w.write(m.Heartbeat(m.MAV_TYPE_GROUND_ROVER, m.MAV_AUTOPILOT_GENERIC, 0, 0, 0, 3), 1000)
        w.write(statustext_messages("hello", m.Severity.INFO)[0], 2000)
    rrd = tmp_path / "x.rrd"
    result = run_cli("log", "view", str(log), "--rerun", f"save={rrd}")
    assert result.returncode == 2  # a file it cannot use
    line = one_error_line(result)
    assert "no BALANCE_STATE messages" in line
    assert "the log has HEARTBEAT, STATUSTEXT" in line
    assert not rrd.exists()


def test_messages_without_the_fields_a_view_reads(tmp_path: Path) -> None:
    state = {f: 0.0 for f in ("accel_pitch", "pitch", "pitch_ref", "x", "x_ref", "yaw")}
    log = tmp_path / "old.mcap"
    with LogWriter(log, source="test", clock="boot") as w:
        w.write_fields("BALANCE_STATE", {"time_usec": 1, **state}, 1000)
    result = run_cli("log", "view", str(log), "--rerun", f"save={tmp_path / 'old.rrd'}")
    assert result.returncode == 2
    line = one_error_line(result)
    assert "BALANCE_STATE has no field yaw_ref, torque_left" in line

    # Another type without its fields is left out, with a note; the rest is shown.
    full = tmp_path / "truthless.mcap"
    with LogWriter(full, source="test", clock="boot") as w:
        w.write_fields("BALANCE_STATE", {f: 0 for f in m.BalanceState.fieldnames}, 1000)
        w.write_fields("BALANCE_TRUTH", {"time_usec": 1, "theta": 0.0}, 1000)
    rrd = tmp_path / "truthless.rrd"
    result = run_cli("log", "view", str(full), "--rerun", f"save={rrd}")
    assert result.returncode == 0, result.stderr
    assert "note:" in result.stderr and "BALANCE_TRUTH has no field x, yaw" in result.stderr
    got = summarize(rrd)
    assert got.rows[e.PITCH.path] == 1 and e.PITCH_TRUE.path not in got.rows


@pytest.mark.parametrize(
    ("content", "says"), [(None, "no such file"), (b"not a log at all\n", "not an MCAP file")]
)
def test_a_missing_or_foreign_file(tmp_path: Path, content: bytes | None, says: str) -> None:
    log = tmp_path / "x.mcap"
    if content is not None:
        log.write_bytes(content)
    result = run_cli("log", "view", str(log), "--rerun", f"save={tmp_path / 'x.rrd'}")
    assert result.returncode == 2  # a file it cannot use, as for every log command
    assert says in one_error_line(result)


def test_a_bad_mode_is_a_usage_error(scenario_log: Path) -> None:
    result = run_cli("log", "view", str(scenario_log), "--rerun", "save=out.png")
    assert result.returncode == 2
    assert "a Rerun recording is a .rrd file" in one_error_line(result)


@pytest.fixture
def served(scenario_log: Path) -> Iterator[tuple[subprocess.Popen[str], str]]:
    proc = subprocess.Popen(
        [sys.executable, "-c", ENTRY, "log", "view", str(scenario_log), "--rerun", "serve=0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        url = ""
        deadline = time.monotonic() + TIMEOUT_S
        while time.monotonic() < deadline and not url:
            line = proc.stdout.readline()
            if not line:
                break
            if line.startswith("open http://"):
                url = line.split()[1]
        assert url, proc.stderr.read() if proc.stderr else ""
        yield proc, url
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(10)
        for stream in (proc.stdout, proc.stderr):
            if stream is not None:
                stream.close()


def test_serve_hosts_the_web_viewer_on_loopback_until_interrupted(
    served: tuple[subprocess.Popen[str], str],
) -> None:
    proc, url = served
    assert url.startswith("http://127.0.0.1:")
    with urllib.request.urlopen(url, timeout=10) as page:
        assert page.status == 200
        assert b"Rerun" in page.read(4096)
    children = psutil.Process(proc.pid).children(recursive=True)
    assert children, "the server runs as a child process"
    listening = [
        c.laddr for child in children for c in child.net_connections() if c.status == "LISTEN"
    ]
    assert len(listening) >= 2  # the gRPC proxy and the web viewer
    assert {addr.ip for addr in listening} == {"127.0.0.1"}, json.dumps(listening)
    proc.send_signal(signal.SIGINT)
    assert proc.wait(30) == 0
    for child in children:
        assert not child.is_running() or child.status() == psutil.STATUS_ZOMBIE


def test_compare_overlays_each_run_under_its_own_prefix(
    scenario_log: Path, recording: Path, tmp_path: Path
) -> None:
    from groundstation.rerun.compare import RUNS

    rrd = tmp_path / "compare.rrd"
    result = run_cli("log", "compare", str(scenario_log), str(recording), "--rerun", f"save={rrd}")
    assert result.returncode == 0, result.stderr
    assert f"rerun: 2 runs overlaid ({RUNS}/fig11, {RUNS}/recording) -> {rrd}" in result.stdout
    got = summarize(rrd)
    for log, prefix in ((scenario_log, f"{RUNS}/fig11"), (recording, f"{RUNS}/recording")):
        counts = _counts(log)
        for series in (e.PITCH, e.POSITION, e.YAW, e.TORQUE_LEFT):
            assert got.rows[prefix + series.path] == counts["BALANCE_STATE"], (log, series)
            assert got.timelines[prefix + series.path] == {ROBOT_TIME}  # aligned runs only
        assert got.rows[prefix + e.PITCH_TRUE.path] == counts["BALANCE_TRUTH"]
        assert prefix + e.PITCH.path in got.static  # its own colour and legend name
        # Time from when its motors engaged: the first BALANCE_STATE with MOTORS_ON is 0.
        info = read_log(log)
        state = info.tables["BALANCE_STATE"].columns
        on = (state["flags"] & int(m.StateFlags.MOTORS_ON)) != 0
        t, pitch = scalar_column(rrd, prefix + e.PITCH.path, ROBOT_TIME)
        engaged = state["time_usec"][on][0] * 1000
        order = np.argsort(state["time_usec"], kind="stable")
        np.testing.assert_array_equal(t, state["time_usec"][order] * 1000 - engaged)
        np.testing.assert_allclose(pitch, state["pitch"][order] * 180 / math.pi, rtol=1e-12)
        assert 0 in t
    assert not any(k.startswith("/world") or "/world/" in k for k in got.rows)
    assert {name for _cls, name in got.views} >= {"Pitch [deg]", "Position [m]", "Mode"}
