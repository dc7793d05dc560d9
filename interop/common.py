"""What every interop check shares: its verdict, the tools' places, a private home."""

from __future__ import annotations

import math
import os
import re
import select
import signal
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from protocol.services import float32

ROOT = Path(__file__).resolve().parent.parent
TOOLS_VENV = ROOT / ".venv-interop"
TOOLS_PY = TOOLS_VENV / "bin" / "python"
NODE_DIR = ROOT / "interop" / "node"
GROUNDSTATION = [sys.executable, "-m", "groundstation.cli"]

Status = Literal["PASS", "FAIL", "SKIP"]


@dataclass
class Outcome:
    """One check's verdict: PASS only if every assertion held; the figures say how much."""

    name: str
    status: Status = "PASS"
    figures: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)

    def check(self, ok: bool, problem: str) -> bool:
        if not ok:
            self.status = "FAIL"
            self.problems.append(problem)
        return ok

    def skip(self, why: str) -> Outcome:
        self.status = "SKIP"
        self.problems.append(why)
        return self


def private_env(work: Path) -> dict[str, str]:
    """The environment for every tool: HOME and the XDG folders inside ``work``.

    MAVProxy, rerun and npm write settings and caches to the home directory; none of it
    may land in the user's own.
    """
    home = work / "home"
    env = dict(os.environ)
    env["HOME"] = str(home)
    for var, sub in (
        ("XDG_CONFIG_HOME", ".config"),
        ("XDG_DATA_HOME", ".local/share"),
        ("XDG_CACHE_HOME", ".cache"),
        ("XDG_STATE_HOME", ".local/state"),
        ("XDG_RUNTIME_DIR", "runtime"),
    ):
        path = home / sub
        path.mkdir(parents=True, exist_ok=True, mode=0o700)
        env[var] = str(path)
    env.setdefault("MAVLINK20", "1")
    env["PYTHONUNBUFFERED"] = "1"
    return env


class Robot:
    """``groundstation sim serve`` on a free loopback UDP port, with its on-board log.

    Stopped by :meth:`stop` (SIGTERM, which finishes the log), by its own handle.
    """

    def __init__(self, work: Path, name: str, env: dict[str, str], *args: str):
        self.log = work / f"{name}-onboard.mcap"
        self.errors = work / f"{name}-serve.stderr"
        cmd = [*GROUNDSTATION, "sim", "serve", "--listen", "udpin:127.0.0.1:0"]
        with open(self.errors, "w") as err:
            self.proc = subprocess.Popen(
                [*cmd, "--log", str(self.log), *args],
                stdout=subprocess.PIPE,
                stderr=err,
                text=True,
                env=env,
                cwd=work,
            )
        assert self.proc.stdout is not None
        ready, _, _ = select.select([self.proc.stdout], [], [], 90)
        banner = self.proc.stdout.readline() if ready else ""
        found = re.search(r"serving on udpin:127\.0\.0\.1:(\d+)", banner)
        if found is None:
            self.stop()
            raise RuntimeError(f"sim serve did not start: {self.errors.read_text().strip()}")
        self.port = int(found.group(1))

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.communicate(timeout=10)

    def __enter__(self) -> Robot:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def same_value(a: Any, b: Any) -> bool:
    """Field values equal as MAVLink carries them: floats as float32 (NaN, which MCAP's
    JSON writes as null, equals NaN), text without trailing NULs, arrays item by item."""
    if isinstance(a, list | tuple) or isinstance(b, list | tuple):
        if isinstance(a, str) or isinstance(b, str):
            return _text(a) == _text(b)
        return (
            isinstance(a, list | tuple)
            and isinstance(b, list | tuple)
            and len(a) == len(b)
            and all(same_value(x, y) for x, y in zip(a, b, strict=True))
        )
    if a is None or b is None:
        other = b if a is None else a
        return other is None or (isinstance(other, float) and math.isnan(other))
    if isinstance(a, str) or isinstance(b, str):
        return _text(a) == _text(b)
    if isinstance(a, float) or isinstance(b, float):
        fa, fb = float32(float(a)), float32(float(b))
        return fa == fb or (math.isnan(fa) and math.isnan(fb))
    return bool(a == b)


def _text(v: Any) -> str:
    if isinstance(v, list | tuple):
        return bytes(int(x) for x in v).split(b"\0", 1)[0].decode("ascii", "replace")
    return str(v).split("\0", 1)[0]
