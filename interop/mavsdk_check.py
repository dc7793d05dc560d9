"""MAVSDK 4.1 (the native library from PyPI) against `sim serve`, as a new user tries it.

The session runs in the tool environment (:mod:`interop.mavsdk_session`) through a tap
that counts what MAVSDK asks and how the robot answers: no command may be left
UNSUPPORTED, and every PING is answered. What MAVSDK reports is compared with the
robot's on-board log: the attitude at the same tick, the parameter table, the set
value, and the modes the robot went through when armed, driven and disarmed.
"""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path
from typing import Any

from interop.common import ROOT, TOOLS_PY, Outcome, Robot
from interop.tap import UdpTap
from interop.telemetry import Onboard
from protocol import messages as m
from protocol.services import float32
from sim_robot.params import PARAM_SPECS
from sim_robot.vehicle_info import software_version

SESSION = ROOT / "interop" / "mavsdk_session.py"
SET_NAME, SET_VALUE = "KF_R", 0.25


def check_mavsdk(work: Path, env: dict[str, str]) -> Outcome:
    out = Outcome("MAVSDK 4.1.0")
    with Robot(work, "mavsdk", env) as robot, UdpTap(robot.port) as tap:
        proc = subprocess.run(
            [str(TOOLS_PY), str(SESSION), f"udpout://127.0.0.1:{tap.port}"],
            capture_output=True,
            text=True,
            timeout=180,
            env=env,
            cwd=work,
        )
        (work / "mavsdk.out").write_text(proc.stdout)
        (work / "mavsdk.err").write_text(proc.stderr)
        counts = tap.snapshot()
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

    # info.get_version(): the installed project's version.
    v = steps.get("version", {})
    got = f"{v.get('major')}.{v.get('minor')}.{v.get('patch')}"
    out.check(got == software_version(), f"info.get_version() {got}, want {software_version()}")

    # Attitude: MAVSDK's pitch at its timestamp is the robot's -theta at that tick.
    att = steps.get("attitude", {})
    state = onboard.state_at(int(att.get("timestamp_us", -1)))
    if out.check(state is not None, f"no robot tick at MAVSDK's attitude time {att}"):
        assert state is not None
        want = -math.degrees(float(state["pitch"]))
        out.check(
            abs(float(att["pitch_deg"]) - want) < 1e-3,
            f"MAVSDK pitch {att['pitch_deg']:.5f} deg, the robot's -theta {want:.5f} deg",
        )

    # Parameters: every one, with the declared defaults (float32), then the set.
    listed = {
        **steps.get("params", {}).get("floats", {}),
        **steps.get("params", {}).get("ints", {}),
    }
    want_params = {s.name: float32(s.default) for s in PARAM_SPECS}
    out.check(set(listed) == set(want_params), "MAVSDK's parameter names differ from the robot's")
    wrong = {k: v for k, v in listed.items() if want_params.get(k) != float32(v)}
    out.check(not wrong, f"MAVSDK's values differ from the declaration: {wrong}")
    out.figures.append(f"{len(listed)}/{len(PARAM_SPECS)} parameters")
    out.check(
        float32(steps.get("set", {}).get("value", math.nan)) == float32(SET_VALUE),
        f"MAVSDK read back {steps.get('set')}",
    )
    changed = onboard.param_changes().get(SET_NAME)
    out.check(changed == float32(SET_VALUE), f"{SET_NAME} in the robot's log: {changed}")

    # Modes, as MAVSDK shows them and as the robot went through them.
    seen = steps.get("modes", {}).get("seen", [])
    out.check("UNKNOWN" not in seen, f"MAVSDK showed UNKNOWN: {seen}")
    for want_mode in ("READY", "HOLD", "POSCTL"):
        out.check(want_mode in seen, f"MAVSDK never showed {want_mode}: {seen}")
    out.check(steps.get("arm", {}).get("armed") is True, f"armed: {steps.get('arm')}")
    out.check(steps.get("disarm", {}).get("armed") is False, f"disarmed: {steps.get('disarm')}")
    robot_modes = onboard.modes()
    out.check("BALANCE" in robot_modes, f"the robot never balanced: {robot_modes}")
    out.check("MANUAL" in robot_modes, f"manual control never drove it: {robot_modes}")
    moved = onboard.max_x_in(m.BalanceMode.MANUAL)
    out.check(moved > 0.1, f"under manual control the robot moved {moved:.3f} m only")
    out.figures.append("modes " + " > ".join(seen))
    out.figures.append(f"robot moved {moved:.2f} m")

    # Nothing MAVSDK asked was left UNSUPPORTED; every PING was answered.
    bad = counts.not_accepted()
    out.check(not bad, f"commands not accepted: {bad}")
    asked = ", ".join(f"{k} {v}" for k, v in sorted(counts.commands.items()))
    out.figures.append(f"asked {asked}")
    by_result = counts.acks_by_result()
    out.figures.append("ACKs " + ", ".join(f"{k} {v}" for k, v in sorted(by_result.items())))
    out.check(counts.unanswered_pings == 0, f"PINGs unanswered: {counts.unanswered_pings}")
    out.figures.append(f"PING {counts.sent['PING']} answered")
    return out
