"""Exit statuses of bad input beyond the output paths: a value that is not a number or is
malformed, an input that is missing or not a log, and a scheduler, each by its class
(groundstation/errors.py): 2 usage error, 3 no answer."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from groundstation.cli.main import app

runner = CliRunner()

# Every log command that reads a file, with what else it needs to get that far.
READERS = [
    ["log", "info"],
    ["log", "summary"],
    ["log", "refilter"],
    ["log", "tune"],
    ["log", "plot"],
    ["log", "compare"],
    ["log", "view", "--rerun", "save={tmp}/x.rrd"],
    ["log", "export", "--format", "csv", "--out", "{tmp}/exported"],
    ["log", "recover", "--out", "{tmp}/recovered.mcap"],
]


def _gs(*argv: str) -> subprocess.CompletedProcess[str]:
    """The command as a user runs it (the console script's own usage-error line)."""
    return subprocess.run(
        [sys.executable, "-m", "groundstation.cli", *argv],
        capture_output=True,
        text=True,
        timeout=120,
    )


def _one_line(proc: subprocess.CompletedProcess[str]) -> str:
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert lines[0].startswith("groundstation: error:"), lines[0]
    return lines[0]


@pytest.mark.parametrize("command", READERS, ids=lambda c: " ".join(c[:2]))
@pytest.mark.parametrize("kind", ["missing", "not MCAP"])
def test_an_input_missing_or_not_a_log_is_a_usage_error(
    tmp_path: Path, command: list[str], kind: str
) -> None:
    log = tmp_path / "in.mcap"
    if kind == "not MCAP":
        log.write_bytes(b"not a log at all\n" * 10)
    argv = [a.format(tmp=tmp_path) for a in command]
    result = runner.invoke(app, [*argv[:2], str(log), *argv[2:]])
    assert result.exit_code == 2, (kind, result.output)
    assert ("no such file" if kind == "missing" else "MCAP") in result.stderr, result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ([] if kind == "missing" else ["in.mcap"])


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (["sim", "scenario", "fig11", "--set", "SIM_L=abc"], "'abc' is not a number"),
        (["sim", "scenario", "fig11", "--set", "LOOP_RATE"], "expected NAME=VALUE"),
        (["sim", "scenario", "fig11", "--set", "SIM_L=nan"], "not a finite number"),
        (["sim", "serve", "--set", "SIM_L=abc"], "'abc' is not a number"),
        (["sim", "sweep", "fig11", "--grid", "SIM_L=a:b:c", "--grid", "theta0=1:2:2"], "numbers"),
        (["sim", "sweep", "fig11", "--grid", "SIM_L=1:2", "--grid", "theta0=1:2:2"], "LO:HI:N"),
        (["sim", "scenario", "fig11", "--theta0", "nan"], "not a finite number"),
        (["sim", "sweep", "fig11", "--grid", "theta0=1:2:2", "--x-ref", "inf"], "finite"),
        (["log", "refilter", "x.mcap", "--q-angle", "nan"], "not a finite number"),
        (["log", "summary", ".", "--scheduler", "tcp://[::1"], "tcp://HOST:PORT"),
        (["log", "tune", ".", "--scheduler", "localhost"], "tcp://HOST:PORT"),
    ],
    ids=lambda v: " ".join(v) if isinstance(v, list) else "",
)
def test_a_malformed_value_is_a_usage_error(argv: list[str], says: str) -> None:
    proc = _gs(*argv)
    assert proc.returncode == 2, proc.stderr
    assert says in _one_line(proc)


def test_a_scheduler_that_does_not_answer_is_no_answer(tmp_path: Path) -> None:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # nothing listens there once closed
    (tmp_path / "a.mcap").write_bytes(b"")
    proc = _gs("log", "summary", str(tmp_path), "--scheduler", f"tcp://127.0.0.1:{port}")
    assert proc.returncode == 3, proc.stderr
    assert "cannot reach the Dask scheduler" in _one_line(proc)


def test_a_baud_rate_beyond_the_serial_layer_is_a_usage_error() -> None:
    # A real pty pair: the device exists, only its rate is impossible.
    master, slave = os.openpty()
    try:
        device = os.ttyname(slave)
        for argv in (
            ["--connect", f"{device},4000000000", "status"],
            ["sim", "serve", "--listen", f"{device},99999999999999999999"],
        ):
            proc = _gs(*argv)
            assert proc.returncode == 2, proc.stderr
            assert "is beyond what a serial port takes" in _one_line(proc)
    finally:
        os.close(master)
        os.close(slave)


def test_a_baud_the_serial_layer_does_not_take_is_a_usage_error() -> None:
    # Refused before the robot starts: one line naming the nearest rates, exit 2.
    proc = _gs("sim", "serve", "--pty", "--baud", "57601")
    assert proc.returncode == 2, proc.stderr
    assert "baud 57601 is not a rate the serial layer takes (nearest: 57600 or 115200" in (
        _one_line(proc)
    )
    for argv, says in (
        (["--pty", "--baud", "0"], "baud 0 is not a rate the serial layer takes"),
        (["--baud", "57600"], "--baud is the rate of --pty's line"),
    ):
        result = runner.invoke(app, ["sim", "serve", *argv])
        assert result.exit_code == 2, result.output
        text = " ".join(result.stderr.replace("│", " ").split())
        assert says in text, result.stderr


def test_random_bytes_given_to_import_tlog_write_nothing(tmp_path: Path) -> None:
    import random

    # Seeded noise: by chance it holds frames pymavlink decodes (of other dialects).
    tlog = tmp_path / "noise.tlog"
    tlog.write_bytes(random.Random(1).randbytes(600_000))
    out = tmp_path / "noise.mcap"
    result = runner.invoke(app, ["log", "import-tlog", str(tlog), "--out", str(out)])
    assert result.exit_code == 2, result.output
    assert "no MAVLink message of this robot's dialect" in result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["noise.tlog"]


def test_ctrl_c_in_a_job_says_what_was_kept_and_exits_130(tmp_path: Path) -> None:
    import signal

    from bench.harness import Terminal

    plot = tmp_path / "map.png"
    # A small sweep first, to its end: the robots' compiled code is then in numba's
    # cache, and the long one below starts its robots at once (an interrupt inside the
    # compiler is numba's to report, not the sweep's).
    small = ["--grid", "theta0=1:2:2", "--grid", "SIM_L=0.2:0.3:2", "--duration", "1"]
    warm = subprocess.run(
        [sys.executable, "-m", "groundstation.cli", "sim", "sweep", "fig11", *small],
        capture_output=True,
        timeout=600,
    )
    assert warm.returncode == 0, warm.stderr
    # 1,600 robots for 600 s each: minutes of work on any machine. On a terminal the
    # sweep shows its progress; once its robots are running the interrupt lands in the
    # job, however long loading took before.
    t = Terminal(
        "sim", "sweep", "fig11", "--grid", "theta0=1:20:40", "--grid", "SIM_L=0.2:0.4:40",
        "--duration", "600", "--plot", str(plot),
    )  # fmt: skip
    try:
        t.wait_for("robots", timeout=300)
        t.proc.send_signal(signal.SIGINT)
        assert t.wait(120) == 130, t.output
        assert (
            "groundstation: interrupted; nothing was written (the map comes after the run)"
            in t.output
        ), t.output
        assert "Traceback" not in t.output
        assert not plot.exists()
    finally:
        t.close()


def test_a_command_that_runs_until_ctrl_c_ends_normally() -> None:
    import signal

    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "groundstation.cli",
            "sim",
            "serve",
            "--listen",
            "udpin:127.0.0.1:0",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    first = proc.stdout.readline()  # it says where it serves once it does
    assert first, proc.stderr.read() if proc.stderr else ""
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert "Traceback" not in err and "interrupted" not in err, err


def test_demo_onto_an_existing_file_is_a_usage_error(tmp_path: Path) -> None:
    target = tmp_path / "demo-out"
    target.write_text("a file, not a folder\n")
    result = runner.invoke(app, ["demo", "--out", str(target), "--rerun", "save=x.rrd"])
    assert result.exit_code == 2, result.output
    assert "it is a file, not a folder" in result.stderr
    assert target.read_text() == "a file, not a folder\n"
