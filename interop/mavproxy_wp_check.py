"""MAVProxy 1.8.75's ``wp`` against `sim serve`: a mission loaded, read back, and run.

``wp load`` sends a QGC WPL 110 file whole, home line included (ArduPilot's numbering:
the robot takes that line as item 0, a waypoint at its start point); ``wp save`` reads
the robot's mission back into a file, which must hold what was loaded. The project's own
client reads the robot's mission too (a second reader). ``arm throttle`` and ``long
MISSION_START`` then run it: the robot's on-board log must show the drives of the legs
and its own "mission complete", and the robot must end within reach of the start.
"""

from __future__ import annotations

import time
from pathlib import Path

from interop.common import TOOLS_VENV, Outcome, Robot
from interop.mavproxy_check import Prompt
from interop.telemetry import Onboard
from protocol.client import Connection
from protocol.robot.modes import MOTOR_MODE_VALUES

#: A triangle of 0.5 m legs in latitude and longitude about the start (the robot's
#: origin, 0, 0 by default; 5e-6 deg is 0.56 m), and back to the start; the home line,
#: item 0, is the start. Not MAV_FRAME_LOCAL_NED: MAVProxy 1.8.75 scales a local item's x
#: and y by 1e7 as if degrees, where MISSION_ITEM_INT has metres x 1e4, so a local file's
#: points arrive a thousand times farther.
SQUARE = (
    "QGC WPL 110\n"
    "0\t1\t0\t16\t0\t0\t0\t0\t0\t0\t0\t1\n"
    "1\t0\t2\t178\t1\t0.4\t-1\t0\t0\t0\t0\t1\n"
    "2\t0\t3\t16\t0\t0\t0\t0\t0.000005\t0\t0\t1\n"
    "3\t0\t3\t16\t0\t0\t0\t0\t0.000005\t0.000005\t0\t1\n"
    "4\t0\t2\t20\t0\t0\t0\t0\t0\t0\t0\t1\n"
)
LEG_M = 5e-6 * 6378137.0 * 3.141592653589793 / 180.0


def _rows(path: Path) -> list[list[float]]:
    """A WPL file's items as numbers (the current flag left out: MAVProxy marks item 0)."""
    out = []
    for line in path.read_text().splitlines()[1:]:
        fields = line.split()
        if len(fields) == 12:
            out.append([float(f) for i, f in enumerate(fields) if i != 1])
    return out


def check_mavproxy_wp(work: Path, env: dict[str, str]) -> Outcome:
    out = Outcome("MAVProxy 1.8.75 wp")
    home = work / "mavproxy-wp"
    home.mkdir(parents=True, exist_ok=True)
    loaded, saved = home / "square.txt", home / "back.txt"
    loaded.write_text(SQUARE)
    with Robot(work, "mavproxy-wp", env) as robot:
        cmd = [
            str(TOOLS_VENV / "bin" / "python"),
            str(TOOLS_VENV / "bin" / "mavproxy.py"),
            f"--master=udpout:127.0.0.1:{robot.port}",
            "--dialect=balancebot",
            f"--state-basedir={home}",
        ]
        mp = Prompt(cmd, home, env)
        try:
            if out.check(mp.expect(r"Detected vehicle 1:1", 30) is not None, "no vehicle 1:1"):
                mp.send(f"wp load {loaded}")
                sent = mp.expect(r"Sent all (\d+) waypoints", 30)
                acked = mp.expect(r"Got MISSION_ACK: TYPE_MISSION: ACCEPTED", 15)
                out.check(sent is not None and acked is not None, "wp load: not all accepted")
                mp.send(f"wp save {saved}")
                out.check(mp.expect(r"Saved (\d+) waypoints to", 30) is not None, "wp save")
                with Connection(f"udpout:127.0.0.1:{robot.port}") as conn:
                    conn.wait_heartbeat(10)
                    items, _ = conn.mission_download()
                degrees = [i.position_deg() for i in items if i.command == 16]
                out.check(
                    degrees == [(0.0, 0.0), (5e-6, 0.0), (5e-6, 5e-6)],
                    f"the robot holds waypoints at {degrees} deg",
                )
                mp.send("arm throttle")
                out.check(mp.expect(r"ARMED", 15) is not None, "MAVProxy did not report ARMED")
                time.sleep(3.0)  # the start-up hold before the robot balances
                mp.send("long MISSION_START 0 0")
                done = mp.expect(r"mission complete", 90)
                out.check(done is not None, "no 'mission complete' from the robot within 90 s")
                mp.send("disarm")
                mp.expect(r"DISARMED", 15)
        finally:
            mp.close()
            (work / "mavproxy-wp.out").write_text(mp.text)
        robot.stop()
        onboard = Onboard.read(robot.log)
    if saved.is_file():
        out.check(_rows(saved) == _rows(loaded), "wp save wrote another mission than was loaded")
    modes = onboard.modes()
    # BALANCE_STATE carries MISSION while the legs run; each leg ends at a point reached.
    out.check("MISSION" in modes, f"no MISSION in the log ({modes})")
    reached = [r for r in onboard.records if r.name == "MISSION_ITEM_REACHED"]
    out.check(len(reached) >= 3, f"{len(reached)} points reached in the log, want 3")
    texts = [str(r.fields.get("text", "")) for r in onboard.records if r.name == "STATUSTEXT"]
    out.check(any("mission complete" in t for t in texts), "no 'mission complete' in the log")
    # The track the position reference covered while the motors drove (a disarmed robot
    # falls over and rolls on).
    refs = [float(s["x_ref"]) for s in onboard.states() if int(s["mode"]) in MOTOR_MODE_VALUES]
    track = max(refs) if refs else 0.0
    # Three legs of LEG_M, LEG_M and LEG_M * sqrt(2) along the track.
    want = LEG_M * (2 + 2**0.5)
    out.check(abs(track - want) < 0.15, f"track {track:.2f} m, want {want:.2f} m")
    out.figures.append(
        f"{len(_rows(loaded))} items loaded, saved and read back alike; ran:"
        f" {len(reached)} points reached, track {track:.2f} m of {want:.2f}"
    )
    return out
