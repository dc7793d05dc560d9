"""MAVSDK 4.1's log_files plugin against `sim serve --log-dir`: the robot armed and
disarmed by `groundstation`, then listed and its newest log downloaded by MAVSDK in the
tool environment (:mod:`interop.mavsdk_log_session`). The file MAVSDK writes must be the
robot's own, byte for byte."""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path
from typing import Any

from interop.common import GROUNDSTATION, ROOT, TOOLS_PY, Outcome, Robot

SESSION = ROOT / "interop" / "mavsdk_log_session.py"


def check_mavsdk_logs(work: Path, env: dict[str, str]) -> Outcome:
    out = Outcome("MAVSDK 4.1.0 log_files")
    folder = work / "mavsdk-onboard"
    target = work / "mavsdk-log.mcap"
    with Robot(work, "mavsdk-logs", env, "--log-dir", str(folder)) as robot:
        url = f"udpout:127.0.0.1:{robot.port}"
        for cmd, wait in (("balance", 3.0), ("stop", 1.0)):
            ran = subprocess.run(
                [*GROUNDSTATION, "--connect", url, cmd],
                capture_output=True,
                text=True,
                env=env,
                timeout=60,
            )
            out.check(ran.returncode == 0, f"groundstation {cmd}: {ran.stderr.strip()}")
            time.sleep(wait)
        proc = subprocess.run(
            [str(TOOLS_PY), str(SESSION), f"udpout://127.0.0.1:{robot.port}", str(target)],
            capture_output=True,
            text=True,
            timeout=300,
            env=env,
            cwd=work,
        )
        (work / "mavsdk-logs.out").write_text(proc.stdout)
        (work / "mavsdk-logs.err").write_text(proc.stderr)
    steps: dict[str, dict[str, Any]] = {}
    for line in proc.stdout.splitlines():
        if line.startswith("{"):
            step = json.loads(line)
            steps[step["step"]] = step
    if not out.check(steps.get("connect", {}).get("ok") is True, "MAVSDK found no autopilot"):
        return out
    out.check(proc.returncode == 0, f"the MAVSDK session failed: {proc.stderr.strip()[-300:]}")
    files = sorted(folder.glob("*.mcap"))
    entries = steps.get("entries", {}).get("entries", [])
    out.check(
        [e["size"] for e in entries] == [f.stat().st_size for f in files],
        f"MAVSDK's entries {entries}, the robot's files {[f.name for f in files]}",
    )
    if out.check(target.is_file() and bool(files), "MAVSDK wrote no file"):
        out.check(
            target.read_bytes() == files[-1].read_bytes(),
            f"MAVSDK's file ({target.stat().st_size} bytes) differs from the robot's",
        )
        out.figures.append(f"{target.stat().st_size} bytes")
    return out
