"""The README's MAVSDK example, run as it stands against `sim serve`.

The block is taken from the README's MAVSDK section (its first ``python`` fence); only
the port is changed to the robot's. It must print the HOLD mode, and the robot's log
must show that it balanced.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

from interop.common import ROOT, TOOLS_PY, Outcome, Robot
from interop.telemetry import Onboard

README = ROOT / "README.md"
EXAMPLE_URL = "udpout://127.0.0.1:14550"


def example() -> str | None:
    text = README.read_text()
    section = re.search(r"^### MAVSDK\n(.*?)^### ", text, re.DOTALL | re.MULTILINE)
    if section is None:
        return None
    block = re.search(r"^```python\n(.*?)^```", section.group(1), re.DOTALL | re.MULTILINE)
    return block.group(1) if block else None


def check_readme_example(work: Path, env: dict[str, str]) -> Outcome:
    out = Outcome("README's MAVSDK example")
    code = example()
    if not out.check(code is not None and EXAMPLE_URL in code, "no MAVSDK example in README"):
        return out
    assert code is not None
    with Robot(work, "readme", env) as robot:
        script = work / "readme_example.py"
        script.write_text(code.replace(EXAMPLE_URL, f"udpout://127.0.0.1:{robot.port}"))
        proc = subprocess.run(
            [str(TOOLS_PY), str(script)],
            capture_output=True,
            text=True,
            timeout=120,
            env=env,
            cwd=work,
        )
        robot.stop()
        onboard = Onboard.read(robot.log)
    printed = proc.stdout.strip().splitlines()
    out.check(proc.returncode == 0, f"the example failed: {proc.stderr.strip()[-300:]}")
    out.check(
        bool(printed) and re.fullmatch(r"HOLD pitch -?\d+\.\d\d deg", printed[-1]) is not None,
        f"the example printed {printed}",
    )
    modes = onboard.modes()
    out.check("BALANCE" in modes, f"the robot never balanced: {modes}")
    out.figures.append("printed HOLD; the robot balanced")
    return out
