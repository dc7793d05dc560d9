"""Files as a careless or adversarial user hands them over, each command as a process:
two writers on one file (the second refused, naming the first, whose data is all kept),
a parameter file given as a stream (read once, whole), and small files written whole
or not at all on a full disk (a file-size limit, and /dev/full)."""

from __future__ import annotations

import os
import re
import resource
import signal
import subprocess
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from bench.harness import gs_command
from protocol.log import log_records, read_log

Fixture = Callable[..., Any]


def _wait_locked(path: Path) -> str:
    """The writer that holds ``path``'s lock, once it does."""
    from analysis.outputs import writer_of

    for _ in range(2000):
        holder = writer_of(path)
        if holder is not None:
            return holder
        time.sleep(0.01)
    raise AssertionError(f"nobody took the lock of {path}")


def test_a_second_writer_is_refused_naming_the_first_and_nothing_is_lost(
    robot: Fixture, gs: Fixture, spawn: Fixture, tmp_path: Path
) -> None:
    onboard = tmp_path / "onboard.mcap"
    r = robot("--log", str(onboard))
    assert "sim serve" in _wait_locked(onboard)
    # A second robot on the same log, and a recording onto it: refused, exit 2.
    again = gs(None, "sim", "serve", "--listen", "udpin:127.0.0.1:0", "--log", str(onboard))
    line = again.one_error()
    assert again.code == 2 and f"pid {r.proc.pid} (" in line and "sim serve" in line, line
    onto = gs(r.url, "record", str(onboard))
    assert onto.code == 2 and f"pid {r.proc.pid}" in onto.one_error()

    rec = tmp_path / "rec.mcap"
    first = spawn(r.url, "record", str(rec))
    first.wait_for("recording")
    second = gs(r.url, "record", str(rec))
    line = second.one_error()
    assert second.code == 2 and f"pid {first.proc.pid} (" in line and "record" in line, line
    time.sleep(1.0)
    assert first.finish() == 0
    assert "recorded " in first.text(), first.text()
    contents = read_log(rec)
    assert not contents.truncated and len(log_records(contents)) > 50  # the first's, whole
    r.stop()
    contents = read_log(onboard)
    assert not contents.truncated and len(log_records(contents)) > 100  # the first robot's
    assert not any(p.name.startswith(".") for p in tmp_path.iterdir())


def test_a_parameter_file_as_a_stream_is_read_once_whole(
    robot: Fixture, gs: Fixture, tmp_path: Path
) -> None:
    r = robot()
    text = "KF_R 0.2\nKF_Q_BIAS 0.005\n"
    ran = subprocess.run(
        gs_command(r.url, "param", "load", "/dev/stdin"),
        input=text,
        capture_output=True,
        text=True,
        timeout=90,
    )
    assert ran.returncode == 0, ran.stderr
    assert "2 changed, 0 already equal" in ran.stdout, ran.stdout
    assert "KF_R 0.2" in gs(r.url, "param", "get", "KF_R").ok()
    # A FIFO with its writer (what a shell's <(...) hands over).
    fifo = tmp_path / "params"
    os.mkfifo(fifo)
    writer = subprocess.Popen(["sh", "-c", f"printf 'KF_R 0.25\\n' > {fifo}"])
    ran2 = gs(r.url, "param", "diff", str(fifo))
    writer.wait(10)
    assert re.search(r"^KF_R +0\.2 +0\.25$", ran2.ok(), re.M), ran2.out


def _limit_file_size(limit: int) -> Callable[[], None]:
    def apply() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return apply


def test_keygen_on_a_full_disk_leaves_no_key_and_a_retry_works(tmp_path: Path) -> None:
    key = tmp_path / "robot.key"
    ran = subprocess.run(
        gs_command(None, "keygen", str(key)),
        capture_output=True,
        text=True,
        timeout=60,
        preexec_fn=_limit_file_size(10),  # the key is 65 bytes
    )
    assert ran.returncode == 1, ran.stderr
    lines = [ln for ln in ran.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and str(key) in lines[0] and "File too large" in lines[0], lines
    assert list(tmp_path.iterdir()) == []  # no key, no hidden part of one
    again = subprocess.run(gs_command(None, "keygen", str(key)), capture_output=True, text=True)
    assert again.returncode == 0, again.stderr
    assert len(key.read_text().strip()) == 64 and (key.stat().st_mode & 0o777) == 0o600


def test_param_save_to_a_full_disk_keeps_the_old_file_or_the_device(
    robot: Fixture, gs: Fixture, tmp_path: Path
) -> None:
    r = robot()
    saved = tmp_path / "robot.parm"
    gs(r.url, "param", "save", str(saved)).ok()
    old = saved.read_bytes()
    ran = subprocess.run(
        gs_command(r.url, "param", "save", str(saved)),
        capture_output=True,
        text=True,
        timeout=90,
        preexec_fn=_limit_file_size(100),
    )
    assert ran.returncode == 1 and str(saved) in ran.stderr, ran.stderr
    assert saved.read_bytes() == old
    assert [p for p in tmp_path.iterdir() if p.suffix != ".stderr"] == [saved]
    full = tmp_path / "full.parm"
    full.symlink_to("/dev/full")
    line = gs(r.url, "param", "save", str(full)).one_error()
    assert str(full) in line and "No space left on device" in line
    assert full.is_symlink() and os.readlink(full) == "/dev/full"


@pytest.mark.parametrize(
    "command",
    [
        ("sim", "scenario", "fig11", "--duration", "1", "--plot", "OLD.png"),
        ("sim", "scenario", "fig11", "--duration", "1", "--out", "OLD.mcap"),
    ],
    ids=" ".join,
)
def test_a_whole_file_on_a_full_disk_leaves_the_old_one(
    command: tuple[str, ...], tmp_path: Path
) -> None:
    name = next(a for a in command if a.startswith("OLD"))
    old = tmp_path / name
    old.write_bytes(b"the file before")
    args = [str(old) if a == name else a for a in command]
    ran = subprocess.run(
        gs_command(None, *args),
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=_limit_file_size(4096),  # the figure and the log are tens of kB
    )
    assert ran.returncode == 1, ran.stderr
    # (matplotlib may say too that its font cache could not be saved: the disk is full)
    lines = [ln for ln in ran.stderr.splitlines() if ln.startswith("groundstation:")]
    assert len(lines) == 1 and str(old) in lines[0] and "File too large" in lines[0], lines
    assert "Traceback" not in ran.stderr
    assert old.read_bytes() == b"the file before"
    assert sorted(tmp_path.iterdir()) == [old]  # no part of the new one beside it
