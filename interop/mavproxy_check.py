"""MAVProxy 1.8.75 against `sim serve`, typed at its prompt as a person would.

It must see the vehicle, download every parameter (compared with the robot's own
declaration), set one, arm, drive with MANUAL_CONTROL (its `message` module) and
disarm; each effect is checked in the robot's on-board log, and the robot's
COMMAND_ACKs are counted on the wire by a tap. Its session tlog is kept for the tlog
check.
"""

from __future__ import annotations

import re
import subprocess
import threading
import time
from pathlib import Path

from interop.common import TOOLS_VENV, Outcome, Robot
from interop.tap import UdpTap
from interop.telemetry import Onboard
from protocol import messages as m
from protocol.services import float32
from sim_robot.params import PARAM_SPECS

SET_NAME, SET_VALUE = "KF_R", 0.2
STICK_X = 500  # half stick forward: 0.5 x DRV_SPEED


class Prompt:
    """MAVProxy on pipes: send a line, wait for a pattern in what it printed since."""

    def __init__(self, cmd: list[str], cwd: Path, env: dict[str, str]):
        self.proc = subprocess.Popen(
            cmd,
            cwd=cwd,
            env=env,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            bufsize=1,
        )
        self.text = ""
        self._mark = 0
        self._cond = threading.Condition()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for chunk in iter(lambda: self.proc.stdout.read(1), ""):  # type: ignore[union-attr]
            with self._cond:
                self.text += chunk
                self._cond.notify_all()

    def send(self, line: str) -> None:
        assert self.proc.stdin is not None
        with self._cond:
            self._mark = len(self.text)
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    def expect(self, pattern: str, timeout: float) -> re.Match[str] | None:
        regex = re.compile(pattern)
        end = time.monotonic() + timeout
        with self._cond:
            while True:
                found = regex.search(self.text, self._mark)
                if found is not None:
                    self._mark = found.end()
                    return found
                left = end - time.monotonic()
                if left <= 0 or self.proc.poll() is not None:
                    return None
                self._cond.wait(min(left, 0.2))

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.send("exit")
                self.proc.wait(10)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.terminate()
                try:
                    self.proc.wait(10)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    self.proc.wait(5)
        self._reader.join(5)


def _read_parm(path: Path) -> dict[str, float]:
    out: dict[str, float] = {}
    for line in path.read_text().splitlines():
        parts = line.split()
        if len(parts) >= 2 and not line.startswith("#"):
            out[parts[0]] = float(parts[1])
    return out


def check_mavproxy(work: Path, env: dict[str, str]) -> tuple[Outcome, Path | None]:
    out = Outcome("MAVProxy 1.8.75")
    home = work / "mavproxy"
    home.mkdir(parents=True, exist_ok=True)
    tlog = home / "session.tlog"
    with Robot(work, "mavproxy", env) as robot, UdpTap(robot.port) as tap:
        cmd = [
            str(TOOLS_VENV / "bin" / "python"),
            str(TOOLS_VENV / "bin" / "mavproxy.py"),
            f"--master=udpout:127.0.0.1:{tap.port}",
            "--dialect=balancebot",
            f"--state-basedir={home}",
            f"--logfile={tlog}",
        ]
        mp = Prompt(cmd, home, env)
        try:
            _session(mp, out, home)
        finally:
            mp.close()
            (work / "mavproxy.out").write_text(mp.text)
        counts = tap.snapshot()
        robot.stop()
        onboard = Onboard.read(robot.log)
    modes = onboard.modes()
    out.check("BALANCE" in modes, f"armed, but the robot never balanced (modes {modes})")
    out.check("MANUAL" in modes, f"MANUAL_CONTROL did not drive the robot (modes {modes})")
    moved = onboard.max_x_in(m.BalanceMode.MANUAL)
    out.check(moved > 0.1, f"driven forward, the robot moved {moved:.3f} m only")
    after = modes[modes.index("MANUAL") + 1 :] if "MANUAL" in modes else []
    out.check(
        any(x in ("IDLE", "FALLEN") for x in after), f"disarm did not cut the motors ({modes})"
    )
    changed = onboard.param_changes()
    out.check(
        changed.get(SET_NAME) == float32(SET_VALUE),
        f"{SET_NAME} in the robot's log: {changed.get(SET_NAME)}, want {SET_VALUE}",
    )
    acks = counts.acks_by_result()
    out.check(acks.get("ACCEPTED", 0) >= 2, f"robot's COMMAND_ACKs: {dict(acks)}")
    out.check(not counts.not_accepted(), f"commands not accepted: {counts.not_accepted()}")
    out.figures.append(f"robot moved {moved:.2f} m under MANUAL_CONTROL")
    out.figures.append("ACKs " + ", ".join(f"{k} {v}" for k, v in sorted(acks.items())))
    return out, tlog if tlog.is_file() else None


def _session(mp: Prompt, out: Outcome, home: Path) -> None:
    if not out.check(
        mp.expect(r"Detected vehicle 1:1", 30) is not None, "MAVProxy saw no vehicle 1:1"
    ):
        return
    mp.send("param fetch")
    got = mp.expect(r"Saved (\d+) parameters to", 60)
    n = int(got.group(1)) if got else 0
    out.check(n == len(PARAM_SPECS), f"MAVProxy received {n} parameters of {len(PARAM_SPECS)}")
    parm = home / "mav.parm"
    if out.check(parm.is_file(), "MAVProxy saved no mav.parm"):
        values = _read_parm(parm)
        want = {s.name: float32(s.default) for s in PARAM_SPECS}
        wrong = {k: v for k, v in values.items() if want.get(k) != float32(v)}
        out.check(set(values) == set(want), "MAVProxy's parameter names differ from the robot's")
        out.check(not wrong, f"MAVProxy's values differ from the declaration: {wrong}")
    out.figures.append(f"{n}/{len(PARAM_SPECS)} parameters")
    mp.send(f"param set {SET_NAME} {SET_VALUE}")
    time.sleep(1.5)
    mp.send(f"param show {SET_NAME}")
    shown = mp.expect(rf"{SET_NAME}\s+([0-9.eE+-]+)", 10)
    out.check(
        shown is not None and float32(float(shown.group(1))) == float32(SET_VALUE),
        f"MAVProxy shows {SET_NAME} = {shown.group(1) if shown else None}",
    )
    mp.send("arm throttle")
    out.check(mp.expect(r"ARMED", 15) is not None, "MAVProxy did not report ARMED")
    time.sleep(2.5)  # the start-up hold (KF_HOLD) before the robot balances
    mp.send("module load message")
    mp.expect(r"Loaded module message", 10)
    for _ in range(25):  # 2.5 s of half stick forward, at a joystick's 10 Hz
        mp.send(f"message MANUAL_CONTROL {m.ROBOT_SYSID} {STICK_X} 0 500 0 0")
        time.sleep(0.1)
    for _ in range(5):
        mp.send(f"message MANUAL_CONTROL {m.ROBOT_SYSID} 0 0 500 0 0")
        time.sleep(0.1)
    mp.send("disarm")
    out.check(mp.expect(r"DISARMED", 15) is not None, "MAVProxy did not report DISARMED")
    time.sleep(1.0)
