"""Run 6 of bench/fuzz.py: bad paths into every command that writes or reads a file.

Seeded cases drawn from five classes, each run in-process (typer's CliRunner; each is
refused before any work, or writes a small file), and what must hold of each:

- output = input: an output that is the command's input itself, a hard link or a
  symlink to it, or a file in its input folder that it would read: exit 2, one line,
  the input unchanged, nothing new written;
- two writers: an output another writer holds (this process holds the lock of
  :func:`analysis.outputs.writing`, as a running ``record`` does): exit 2, one line
  naming the holder, the file unchanged;
- special files: an output that is a FIFO (exit 2), /dev/full (exit 1, one line naming
  it) or /dev/null (exit 0) through a symlink, which stays a symlink to the device; an
  input that is a FIFO with no writer, /dev/zero or a socket: exit 2 at once;
- two outputs, one file: two outputs of one command given one file (the same path, a
  symlink to a file not written yet, a hard link to one that exists), or the .rrd that
  ``--rerun spawn`` saves without a display standing where it must not (a symlink to the
  input, a FIFO): exit 2, one line, nothing written;
- streams: :func:`analysis.inputs.read_whole` on a pipe written in random pieces with
  random pauses (read whole, byte for byte), a FIFO with no writer (given up after its
  bounded wait), /dev/zero (refused past its size bound).

Nothing may print a traceback, hang, or leave a file behind.
"""

from __future__ import annotations

import contextlib
import os
import random
import shutil
import socket
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from typer.testing import CliRunner

NOBODY = "udpout:127.0.0.1:9"

#: Writing commands: LOG the log, DIR its folder, OUT the output (its suffix given).
WRITERS: list[tuple[str, ...]] = [
    ("log", "tune", "LOG", "--parm", "OUT.parm"),
    ("log", "tune", "LOG", "--plot", "OUT.png"),
    ("log", "summary", "DIR", "--out", "OUT.parquet"),
    ("log", "refilter", "LOG", "--out", "OUT.mcap"),
    ("log", "refilter", "LOG", "--plot", "OUT.svg"),
    ("log", "plot", "LOG", "--out", "OUT.png"),
    ("log", "compare", "LOG", "--plot", "OUT.pdf"),
    ("log", "import-tlog", "LOG", "--out", "OUT.mcap"),
    ("log", "recover", "LOG", "--out", "OUT.mcap"),
]
#: Reading commands: IN the input.
READERS: list[tuple[str, ...]] = [
    ("log", "info", "IN"),
    ("log", "summary", "IN"),
    ("log", "refilter", "IN"),
    ("log", "tune", "IN"),
    ("log", "plot", "IN"),
    ("log", "recover", "IN", "--out", "OUT.mcap"),
    ("--key", "IN", "param", "list"),
]
#: Commands with two outputs: A the first, B the second (each with its suffix).
TWO_OUTPUTS: list[tuple[str, ...]] = [
    ("sim", "scenario", "fig11", "--out", "A.mcap", "--plot", "B.png"),
    ("log", "refilter", "LOG", "--out", "A.mcap", "--plot", "B.svg"),
    ("log", "tune", "LOG", "--plot", "A.png", "--parm", "B.parm"),
    ("log", "tune", "DIR", "--out", "A.parquet", "--parm", "B.parquet"),
    ("log", "compare", "LOG", "--plot", "A.pdf", "--rerun", "save=B.rrd"),
    ("record", "A.rrd", "--rerun", "save=B.rrd"),
    ("monitor", "--record", "A.mcap", "--rerun", "save=B.rrd"),
    ("demo", "--out", "A.rrd", "--rerun", "save=B.rrd"),
]
#: Commands whose ``--rerun spawn`` saves an .rrd without a display, and what may stand
#: there (``record`` has no input to link to).
FALLBACKS: list[tuple[tuple[str, ...], tuple[str, ...]]] = [
    (("log", "view", "LOG", "--rerun", "spawn"), ("symlink to the input", "FIFO")),  # run.rrd
    (("log", "compare", "LOG", "--rerun", "spawn"), ("symlink to the input", "FIFO")),
    (("record", "OUT.mcap", "--rerun", "spawn"), ("FIFO",)),  # out.rrd
]
TWO_KINDS = ("same path", "symlink", "hard link")
FALLBACK_KINDS = ("symlink to the input", "FIFO")
OUTPUT_KINDS = ("input", "hard link", "symlink", "in the folder", "held", "FIFO", "full", "null")
INPUT_KINDS = ("FIFO", "zero", "socket")
STREAM_KINDS = ("pipe", "silent FIFO", "zero")


@dataclass
class Outcome:
    """How many cases of each class ran, and what went wrong in any."""

    cases: dict[str, int] = field(default_factory=dict)
    failures: list[str] = field(default_factory=list)

    def line(self) -> str:
        ran = ", ".join(f"{n} {k}" for k, n in self.cases.items())
        return f"files: {ran}; {len(self.failures)} failed"


def _invoke(args: list[str]) -> tuple[int, str]:
    from groundstation.cli.main import app

    # No display: spawn saves its .rrd instead of opening a viewer.
    env = {"DISPLAY": "", "WAYLAND_DISPLAY": ""}
    result = CliRunner().invoke(app, ["--connect", NOBODY, *args], env=env)
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        return -1, f"raised {type(result.exception).__name__}: {result.exception}"
    return result.exit_code, result.stderr


def _listing(root: Path) -> dict[str, tuple[int, bool]]:
    return {str(p.relative_to(root)): (p.lstat().st_size, p.is_symlink()) for p in root.rglob("*")}


@contextlib.contextmanager
def _workspace(log: Path) -> Iterator[Path]:
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        (root / "logs").mkdir()
        shutil.copy(log, root / "logs" / "run.mcap")
        yield root


def _output_case(log: Path, command: tuple[str, ...], kind: str) -> str | None:
    """One writer with one bad output; what went wrong, or None."""
    from analysis.outputs import writing

    with _workspace(log) as root, contextlib.ExitStack() as stack:
        src = root / "logs" / "run.mcap"
        suffix = next(a for a in command if a.startswith("OUT")).removeprefix("OUT")
        out = root / f"out{suffix}"
        expected = {2}
        if kind == "input":
            out = src
        elif kind == "hard link":
            out.hardlink_to(src)
        elif kind == "symlink":
            out.symlink_to(src)
        elif kind == "in the folder":
            out = root / "logs" / "new.mcap"
            if "DIR" not in command:
                return None  # only a folder's command reads its folder
        elif kind == "held":
            out.write_bytes(b"being written")
            stack.enter_context(writing(out))
        elif kind == "FIFO":
            os.mkfifo(out)
        else:
            out.symlink_to("/dev/full" if kind == "full" else "/dev/null")
            expected = {1} if kind == "full" else {0}
            if "import-tlog" in command:
                expected = {0, 1, 2}  # a log is not a tlog: whatever it says of that
        before, data = _listing(root), src.read_bytes()
        args = [
            a.replace("LOG", str(src))
            .replace("DIR", str(root / "logs"))
            .replace("OUT" + suffix, str(out))
            for a in command
        ]
        code, err = _invoke(args)
        lines = [ln for ln in err.splitlines() if ln.strip()]
        what = f"{' '.join(command)} [{kind}]"
        if code not in expected:
            return f"{what}: exit {code}, not {sorted(expected)}: {err.strip()[:200]}"
        if "Traceback" in err or (code != 0 and len(lines) != 1):
            return f"{what}: not one line: {err[:200]}"
        if kind == "held" and "is writing it" not in err:
            return f"{what}: the holder is not named: {err.strip()}"
        if src.read_bytes() != data:
            return f"{what}: the input changed"
        after = _listing(root)
        if after != before:
            return f"{what}: files changed: {sorted(set(after.items()) ^ set(before.items()))}"
    return None


def _two_outputs_case(log: Path, command: tuple[str, ...], kind: str) -> str | None:
    """One command given two outputs that are one file, or spawn's fallback standing
    where it must not; what went wrong, or None."""
    with _workspace(log) as root:
        src = root / "logs" / "run.mcap"
        subs = {"LOG": str(src), "DIR": str(root / "logs")}
        says = "it is also the"
        if kind in FALLBACK_KINDS:
            if "record" in command:
                fallback, subs["OUT.mcap"] = root / "out.rrd", str(root / "out.mcap")
            else:
                fallback = root / "logs" / ("run.rrd" if "view" in command else "run-compare.rrd")
            if kind == "FIFO":
                os.mkfifo(fallback)
                says = "it is a FIFO"
            else:
                fallback.symlink_to(src)
                says = "it is an input"
        else:
            a = next(x.rpartition("=")[2] for x in command if x.rpartition("=")[2][:2] == "A.")
            b = next(x.rpartition("=")[2] for x in command if x.rpartition("=")[2][:2] == "B.")
            first, second = root / f"first{Path(a).suffix}", root / f"second{Path(b).suffix}"
            if kind == "same path" and first.suffix == second.suffix:
                second = first
            elif kind == "same path":
                return None  # each output has its own suffix: the links below
            elif kind == "symlink":
                second.symlink_to(first)
            else:
                first.write_bytes(b"kept as it is")
                second.hardlink_to(first)
            subs |= {a: str(first), b: str(second)}
        before, data = _listing(root), src.read_bytes()
        args = []
        for x in command:
            prefix, eq, name = x.rpartition("=")
            args.append(f"{prefix}{eq}{subs.get(name, name)}")
        code, err = _invoke(args)
        lines = [ln for ln in err.splitlines() if ln.strip()]
        what = f"{' '.join(command)} [{kind}]"
        if code != 2 or len(lines) != 1 or "Traceback" in err:
            return f"{what}: exit {code}, not 2: {err.strip()[:200]}"
        if says not in err:
            return f"{what}: not refused as {says!r}: {err.strip()[:200]}"
        if src.read_bytes() != data:
            return f"{what}: the input changed"
        after = _listing(root)
        if after != before:
            return f"{what}: files changed: {sorted(set(after.items()) ^ set(before.items()))}"
    return None


def _input_case(command: tuple[str, ...], kind: str) -> str | None:
    with tempfile.TemporaryDirectory() as tmp, contextlib.ExitStack() as stack:
        root = Path(tmp)
        path = root / "input"
        if kind == "FIFO":
            os.mkfifo(path)
        elif kind == "zero":
            path = Path("/dev/zero")
        else:
            sock = stack.enter_context(socket.socket(socket.AF_UNIX))
            sock.bind(str(path))
        before = _listing(root)
        args = [a.replace("IN", str(path)).replace("OUT", str(root / "out")) for a in command]
        code, err = _invoke(args)
        what = f"{' '.join(command)} [{kind}]"
        lines = [ln for ln in err.splitlines() if ln.strip()]
        if code != 2 or len(lines) != 1 or "Traceback" in err:
            return f"{what}: exit {code}: {err.strip()[:200]}"
        if _listing(root) != before:
            return f"{what}: files changed"
    return None


def _stream_case(rng: random.Random, kind: str) -> str | None:
    from analysis.errors import InputPathError
    from analysis.inputs import read_whole

    if kind == "zero":
        try:
            read_whole("/dev/zero", limit_bytes=rng.randrange(1, 1 << 20))
        except InputPathError:
            return None
        return "/dev/zero: read without a bound"
    with tempfile.TemporaryDirectory() as tmp:
        fifo = Path(tmp) / "stream"
        os.mkfifo(fifo)
        if kind == "silent FIFO":
            try:
                read_whole(fifo, limit_bytes=1000, wait_s=0.05)
            except InputPathError:
                return None
            return "a FIFO with no writer: not given up"
        data = rng.randbytes(rng.randrange(0, 200_000))
        pieces = sorted(rng.sample(range(len(data) + 1), min(len(data) + 1, 8)))
        pauses = [rng.uniform(0, 0.02) for _ in pieces]

        def write() -> None:
            with open(fifo, "wb", buffering=0) as f:
                last = 0
                for cut, pause in zip(pieces, pauses, strict=True):
                    f.write(data[last:cut])
                    last = cut
                    time.sleep(pause)
                f.write(data[last:])

        writer = threading.Thread(target=write)
        writer.start()
        try:
            got = read_whole(fifo, limit_bytes=1 << 20, wait_s=5.0)
        finally:
            writer.join()
        if got != data:
            return f"a pipe of {len(data)} bytes read as {len(got)}"
    return None


def files(cases: int, seed: int, log: Path) -> Outcome:
    """``cases`` seeded cases of the five classes against copies of ``log``."""
    rng = random.Random(seed)
    outcome = Outcome()
    classes = ("output = input", "two writers", "special files", "two outputs", "streams")
    for _ in range(cases):
        which = rng.choice(classes)
        if which == "output = input":
            kind = rng.choice(OUTPUT_KINDS[:4])
            failure = _output_case(log, rng.choice(WRITERS), kind)
        elif which == "two writers":
            failure = _output_case(log, rng.choice(WRITERS), "held")
        elif which == "special files":
            if rng.random() < 0.5:
                failure = _output_case(log, rng.choice(WRITERS), rng.choice(OUTPUT_KINDS[5:]))
            else:
                failure = _input_case(rng.choice(READERS), rng.choice(INPUT_KINDS))
        elif which == "two outputs":
            if rng.random() < 0.75:
                failure = _two_outputs_case(log, rng.choice(TWO_OUTPUTS), rng.choice(TWO_KINDS))
            else:
                command, kinds = rng.choice(FALLBACKS)
                failure = _two_outputs_case(log, command, rng.choice(kinds))
        else:
            failure = _stream_case(rng, rng.choice(STREAM_KINDS))
        outcome.cases[which] = outcome.cases.get(which, 0) + 1
        if failure is not None:
            outcome.failures.append(failure)
    return outcome


def scenario_log(folder: Path) -> Path:
    """A short on-board log to try the commands on."""
    from sim_robot.onboard_log import write_scenario_log
    from sim_robot.scenarios import run_scenario

    path = folder / "fig11.mcap"
    write_scenario_log(path, run_scenario("fig11", duration=2.0, seed=0))
    return path
