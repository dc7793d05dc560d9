"""MAVProxy 1.8.75's `log` module against `sim serve --log-dir`, typed at its prompt.

It arms and disarms the robot (one on-board log), lists the logs (`log list`: one
LOG_ENTRY per log, as ArduPilot answers) and downloads the newest (`log download`:
LOG_REQUEST_DATA to the end, its 90-byte blocks, its re-requests of what it missed).
The file it writes must be the robot's own, byte for byte, and `groundstation log
download` of the same log too.
"""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

from interop.common import GROUNDSTATION, TOOLS_VENV, Outcome, Robot
from interop.mavproxy_check import Prompt


def check_mavproxy_logs(work: Path, env: dict[str, str]) -> Outcome:
    out = Outcome("MAVProxy 1.8.75 log download")
    home = work / "mavproxy-logs"
    home.mkdir(parents=True, exist_ok=True)
    folder = work / "mavproxy-onboard"
    with Robot(work, "mavproxy-logs", env, "--log-dir", str(folder)) as robot:
        cmd = [
            str(TOOLS_VENV / "bin" / "python"),
            str(TOOLS_VENV / "bin" / "mavproxy.py"),
            f"--master=udpout:127.0.0.1:{robot.port}",
            "--dialect=balancebot",
            f"--state-basedir={home}",
            f"--logfile={home / 'session.tlog'}",
        ]
        mp = Prompt(cmd, home, env)
        try:
            got = _session(mp, out, home)
        finally:
            mp.close()
            (work / "mavproxy-logs.out").write_text(mp.text)
        files = sorted(folder.glob("*.mcap"))
        if not out.check(len(files) == 1, f"the robot kept {len(files)} logs, want 1"):
            return out
        theirs = files[0].read_bytes()
        if got is not None:
            out.check(
                got.read_bytes() == theirs,
                f"MAVProxy's {got.name} ({got.stat().st_size} bytes) differs from the"
                f" robot's {files[0].name} ({len(theirs)} bytes)",
            )
        ours = home / "groundstation.mcap"
        ran = subprocess.run(
            [
                *GROUNDSTATION,
                "--connect",
                f"udpout:127.0.0.1:{robot.port}",
                "log",
                "download",
                "--latest",
                "--out",
                str(ours),
            ],
            capture_output=True,
            text=True,
            env=env,
            timeout=120,
        )
        out.check(ran.returncode == 0, f"groundstation log download: {ran.stderr.strip()}")
        if ours.is_file():
            out.check(ours.read_bytes() == theirs, "groundstation's download differs")
        out.figures.append(f"{len(theirs)} bytes")
    return out


def _session(mp: Prompt, out: Outcome, home: Path) -> Path | None:
    if not out.check(
        mp.expect(r"Detected vehicle 1:1", 30) is not None, "MAVProxy saw no vehicle 1:1"
    ):
        return None
    mp.send("arm throttle")
    out.check(mp.expect(r"ARMED", 15) is not None, "MAVProxy did not report ARMED")
    time.sleep(3.0)
    mp.send("disarm")
    out.check(mp.expect(r"DISARMED", 15) is not None, "MAVProxy did not report DISARMED")
    time.sleep(1.0)
    mp.send("module load log")
    mp.send("log list")
    listed = mp.expect(r"Log 1\s+numLogs 1\s+lastLog 1\s+size (\d+)", 15)
    if not out.check(listed is not None, "MAVProxy's log list did not show log 1 of 1"):
        return None
    target = home / "mavproxy.mcap"
    mp.send(f"log download 1 {target}")
    done = mp.expect(r"Finished downloading (\S+) \((\d+) bytes[^)]*?([0-9.]+) kbyte/sec", 120)
    if not out.check(done is not None, "MAVProxy's log download did not finish"):
        return None
    assert done is not None
    out.figures.append(f"MAVProxy {done.group(3)} kB/s")
    out.check(
        int(done.group(2)) == int(listed.group(1)) if listed else False,
        f"MAVProxy downloaded {done.group(2)} bytes of {listed.group(1) if listed else '?'}",
    )
    path = Path(done.group(1))
    return path if path.is_absolute() else home / path if (home / path).exists() else target

