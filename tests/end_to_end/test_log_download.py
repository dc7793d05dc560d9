"""The robot's on-board logs over MAVLink, as a user fetches them: `sim serve --log-dir`
(one log per arming), `groundstation log list|download|erase` as processes, on loopback
UDP and through `protocol.netem` at 20 % loss each way.

Checked against the robot's own files in its log folder: every download is the same
bytes. The bad inputs each give one line and their exit status, and lose nothing: a
log id that does not exist, a download killed (-9) part way that a second run resumes,
a full disk (a file-size limit on the ground station) that leaves the partial file to
resume, `log erase` while a download runs, and a download while the robot is armed.
"""

from __future__ import annotations

import contextlib
import json
import resource
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from bench.harness import Serve, gs_command
from groundstation.onboard_logs import erase
from groundstation.session import Session
from protocol import messages as m

ARMED_S = 4.0  # each arming's log: about 200 kB
#: A radio's line (B/s) slow enough that a download outlasts any stall of the machine.
SLOW_LINE_B_S = 3000


class Robot:
    """A `sim serve --log-dir` robot with two finished logs, and a session to drive it."""

    def __init__(self, folder: Path, errors: Path) -> None:
        self.folder = folder
        self.serve = Serve("--log-dir", str(folder), errors=errors)
        self.url = self.serve.url
        self.session = Session(self.url, command="test")
        self._instance = 0
        self.session.connection.wait_heartbeat(30)

    def _command(self, cmd: m.Cmd) -> None:
        # A new instance number in param7 each time: the same command again is not a resend.
        self._instance += 1
        self.session.command(cmd, *([0.0] * 6), float(self._instance))

    def arm(self) -> None:
        self._command(m.Cmd.BALANCE)

    def disarm(self) -> None:
        self._command(m.Cmd.STOP)
        # Disarmed on a tick of its own (the log ends there), before the next arming:
        # a loaded robot may take several commands within one tick.
        sub = self.session.subscribe(m.Heartbeat)
        try:
            end = time.monotonic() + 10
            while time.monotonic() < end:
                beat = sub.get(5.0).msg
                if beat.get_srcSystem() == m.ROBOT_SYSID and not (
                    beat.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED
                ):
                    break
        finally:
            self.session.unsubscribe(sub)
        # A stopped robot falls over: lift it (the simulator's hands) for the next arming.
        self._command(m.Cmd.RESET)

    def files(self) -> list[Path]:
        return sorted(self.folder.glob("*.mcap"))

    def close(self) -> None:
        self.session.close()
        self.serve.stop()


@pytest.fixture(scope="module")
def robot(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Robot]:
    tmp = tmp_path_factory.mktemp("robot")
    r = Robot(tmp / "logs", tmp / "serve.stderr")
    try:
        for _ in range(2):
            r.arm()
            time.sleep(ARMED_S)
            r.disarm()
        yield r
    finally:
        r.close()


class Ran:
    """A finished command: exit status, stdout, stderr (as the end-to-end ``gs``)."""

    def __init__(self, proc: subprocess.CompletedProcess[str]) -> None:
        self.code, self.out, self.err = proc.returncode, proc.stdout, proc.stderr

    def one_error(self) -> str:
        assert "Traceback" not in self.err, self.err
        lines = [ln for ln in self.err.splitlines() if ln.strip()]
        assert len(lines) == 1, self.err
        assert lines[0].startswith("groundstation: error:"), lines[0]
        return lines[0]

    def ok(self) -> str:
        assert self.code == 0, f"exit {self.code}: {self.out}\n{self.err}"
        return self.out


def run_gs(url: str, *args: str, **popen: Any) -> Ran:
    return Ran(
        subprocess.run(
            gs_command(url, *args), capture_output=True, text=True, timeout=120, **popen
        )
    )


def _download(url: str, out: Path, *args: str, **popen: Any) -> Ran:
    return run_gs(url, "log", "download", *args, "--out", str(out), **popen)


def _holds_blocks(state: Path) -> bool:
    """Whether a partial file's state claims blocks (its first checkpoint may hold none)."""
    try:
        return bool(json.loads(state.read_text())["blocks"])
    except (OSError, ValueError, KeyError):
        return False


def test_list_shows_one_log_per_arming(robot: Robot) -> None:
    out = run_gs(robot.url, "log", "list").ok()
    rows = [ln.split() for ln in out.splitlines()[1:]]
    files = robot.files()
    assert [(r[0], int(r[3])) for r in rows] == [
        (str(i), f.stat().st_size) for i, f in enumerate(files, start=1)
    ]
    assert len(files) == 2


def test_download_is_the_robots_file_byte_for_byte(robot: Robot, tmp_path: Path) -> None:
    out = tmp_path / "one.mcap"
    ran = _download(robot.url, out, "1")
    assert "downloaded log 1" in ran.ok()
    assert out.read_bytes() == robot.files()[0].read_bytes()
    assert not list(tmp_path.glob("*.part*"))


def test_a_log_id_that_does_not_exist_is_one_line_and_exit_1(
    robot: Robot, tmp_path: Path
) -> None:
    ran = _download(robot.url, tmp_path / "x.mcap", "9")
    assert ran.code == 1
    assert "no log 9 on the robot: it has logs 1-2" in ran.one_error()
    assert list(tmp_path.iterdir()) == []


def test_through_20_percent_loss_each_way_the_same_bytes(
    robot: Robot, tmp_path: Path, seed: int, netem: Any
) -> None:
    link = netem(robot.url, "--loss", "20", "--seed", str(seed))
    try:
        out = tmp_path / "lossy.mcap"
        ran = _download(link.url, out, "--latest")
        assert "downloaded log 2" in ran.ok()
        assert out.read_bytes() == robot.files()[1].read_bytes()
    finally:
        link.stop()


@contextlib.contextmanager
def slow_line(robot: Robot, netem: Any, seed: int) -> Iterator[Any]:
    """A radio's rate as well as its loss, and the robot told it (TEL_LINE_RATE): the
    200 kB log takes a minute or more through it, so a download outlasts any stall of
    the machine. The robot is told of no line again at the end."""
    link = netem(robot.url, "--loss", "20", "--rate", str(SLOW_LINE_B_S), "--seed", str(seed))
    robot.session.param_set("TEL_LINE_RATE", SLOW_LINE_B_S)
    try:
        yield link
    finally:
        robot.session.param_set("TEL_LINE_RATE", 0)
        link.stop()


def test_a_download_killed_part_way_resumes(
    robot: Robot, tmp_path: Path, seed: int, netem: Any
) -> None:
    out = tmp_path / "resumed.mcap"
    state = tmp_path / "resumed.mcap.part.json"
    with slow_line(robot, netem, seed) as link:
        proc = subprocess.Popen(
            gs_command(link.url, "log", "download", "1", "--out", str(out)),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        end = time.monotonic() + 60
        while not _holds_blocks(state) and proc.poll() is None and time.monotonic() < end:
            time.sleep(0.01)
        proc.kill()
        proc.wait(10)
    assert not out.exists() and state.exists()
    # The rest at full speed, the link as lossy.
    link = netem(robot.url, "--loss", "20", "--seed", str(seed))
    try:
        ran = _download(link.url, out, "1")
        assert "resumed at" in ran.ok()
        assert out.read_bytes() == robot.files()[0].read_bytes()
    finally:
        link.stop()


def test_a_full_disk_keeps_the_partial_file_to_resume(robot: Robot, tmp_path: Path) -> None:
    out = tmp_path / "full.mcap"
    limit = 100_000  # bytes a file may grow to: the disk is "full" there

    def small_disk() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    ran = _download(robot.url, out, "1", preexec_fn=small_disk)
    assert ran.code == 1
    assert "the disk is full" in ran.one_error()
    assert "run the same command to resume" in ran.err
    assert not out.exists() and (tmp_path / "full.mcap.part").exists()
    ran = _download(robot.url, out, "1")
    assert "resumed at" in ran.ok()
    assert out.read_bytes() == robot.files()[0].read_bytes()


def test_a_download_while_armed_takes_the_newest_finished_log(
    robot: Robot, tmp_path: Path
) -> None:
    robot.arm()
    try:
        time.sleep(1.0)
        listed = run_gs(robot.url, "log", "list").ok()
        assert "3" in listed and "being written (the robot is armed)" in listed
        out = tmp_path / "armed.mcap"
        ran = _download(robot.url, out, "--latest")
        assert "downloaded log 2" in ran.ok()
        assert "the robot is armed" in ran.err
        assert out.read_bytes() == robot.files()[1].read_bytes()
        refused = _download(robot.url, tmp_path / "writing.mcap", "3")
        assert refused.code == 1 and "is being written" in refused.one_error()
    finally:
        robot.disarm()


def test_erase_while_a_download_runs_ends_it_and_keeps_the_partial_file(
    robot: Robot, tmp_path: Path, seed: int, netem: Any
) -> None:
    with slow_line(robot, netem, seed) as link:
        out = tmp_path / "erased.mcap"
        state = tmp_path / "erased.mcap.part.json"
        proc = subprocess.Popen(
            gs_command(link.url, "log", "download", "1", "--out", str(out)),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        end = time.monotonic() + 60
        while not state.exists() and proc.poll() is None and time.monotonic() < end:
            time.sleep(0.01)
        # `log erase`'s own code, in this process: a second process would start too late.
        finished = len(robot.files())
        assert erase(robot.session) == (finished, 0)
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == 1, err
        assert "gone from the robot" in err and "kept" in err
        assert (tmp_path / "erased.mcap.part").exists()
        assert robot.files() == []
        assert run_gs(robot.url, "log", "erase").ok().strip() == "erased 0 logs"
        assert run_gs(robot.url, "log", "list").ok().strip() == "no logs on the robot"
