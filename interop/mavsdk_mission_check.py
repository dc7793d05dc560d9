"""MAVSDK 4.1's mission plugin against `sim serve`: a mission planned in latitude and
longitude about the robot's home, uploaded, read back, started with ``start_mission``
(PX4's AUTO.MISSION) and finished, judged on the robot's on-board log: the legs' drives,
its own "mission complete", and the track the position reference covered.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path
from typing import Any

from interop.common import ROOT, TOOLS_PY, Outcome, Robot
from interop.telemetry import Onboard
from protocol.robot.modes import MOTOR_MODE_VALUES

SESSION = ROOT / "interop" / "mavsdk_mission_session.py"
#: The session's legs: 0.5 m north, then 0.5 m east (a 90 degree turn between).
TRACK_M = 1.0


def check_mavsdk_mission(work: Path, env: dict[str, str]) -> Outcome:
    out = Outcome("MAVSDK 4.1.0 mission")
    with Robot(work, "mavsdk-mission", env) as robot:
        proc = subprocess.run(
            [str(TOOLS_PY), str(SESSION), f"udpout://127.0.0.1:{robot.port}"],
            capture_output=True,
            text=True,
            timeout=240,
            env=env,
            cwd=work,
        )
        (work / "mavsdk-mission.out").write_text(proc.stdout)
        (work / "mavsdk-mission.err").write_text(proc.stderr)
        robot.stop()
        onboard = Onboard.read(robot.log)
    steps: dict[str, dict[str, Any]] = {}
    for line in proc.stdout.splitlines():
        if line.startswith("{"):
            step = json.loads(line)
            steps[step["step"]] = step
    if not out.check(steps.get("connect", {}).get("ok") is True, "MAVSDK found no autopilot"):
        return out
    out.check(proc.returncode == 0, f"the MAVSDK session failed: {proc.stderr.strip()[-300:]}")
    down = steps.get("download", {})
    got, sent = down.get("points", []), down.get("sent", [])
    out.check(
        len(got) == len(sent) > 0
        and all(
            abs(a - b) <= 1e-7
            for p, q in zip(got, sent, strict=True)
            for a, b in zip(p, q, strict=True)
        ),
        f"download_mission gave {got}, uploaded {sent}",
    )
    done = steps.get("finished", {})
    out.check(done.get("ok") is True, f"is_mission_finished never true: {done}")
    modes = onboard.modes()
    # BALANCE_STATE carries MISSION while the legs run; each leg ends at a point reached.
    out.check("MISSION" in modes, f"no MISSION in the log ({modes})")
    reached = [r for r in onboard.records if r.name == "MISSION_ITEM_REACHED"]
    out.check(len(reached) >= 2, f"{len(reached)} points reached in the log, want 2")
    texts = [str(r.fields.get("text", "")) for r in onboard.records if r.name == "STATUSTEXT"]
    out.check(any("mission complete" in t for t in texts), "no 'mission complete' in the log")
    refs = [float(s["x_ref"]) for s in onboard.states() if int(s["mode"]) in MOTOR_MODE_VALUES]
    track = max(refs) if refs else 0.0
    out.check(abs(track - TRACK_M) < 0.1, f"track {track:.2f} m, want {TRACK_M:.2f} m")
    out.figures.append(
        f"{len(sent)} waypoints uploaded and read back alike; start_mission ran"
        f" {len(reached)} points reached, track {track:.2f} m of {TRACK_M:.2f};"
        f" progress {done.get('current')}/{done.get('total')}"
    )
    return out
