"""The MAVSDK example of docs/interop.md, run as it stands against `sim serve`.

The block is the first ``python`` fence of the page's ``## MAVSDK`` section, the one a
reader copies; only its URL's port is changed to the robot's. It must print the HOLD
mode, and the robot's on-board log must show that it balanced. A page without the block,
or a block without the URL to change, fails the check (it is not skipped): the check
runs nothing but the page's own code.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

from interop.common import ROOT, TOOLS_PY, Outcome, Robot
from interop.telemetry import Onboard

PAGE = ROOT / "docs" / "interop.md"
SECTION = "## MAVSDK"
EXAMPLE_URL = "udpout://127.0.0.1:14550"
NAME = "docs/interop.md's MAVSDK example"


def example(page: Path = PAGE) -> str | None:
    """The example's code as the page shows it, or None when the page has none."""
    text = page.read_text()
    heading = re.escape(SECTION)
    section = re.search(rf"^{heading}\n(.*?)(?=^#{{1,2}} |\Z)", text, re.DOTALL | re.MULTILINE)
    if section is None:
        return None
    block = re.search(r"^```python\n(.*?)^```", section.group(1), re.DOTALL | re.MULTILINE)
    return block.group(1) if block else None


def check_docs_example(work: Path, env: dict[str, str]) -> Outcome:
    out = Outcome(NAME)
    code = example()
    where = f"{PAGE.relative_to(ROOT)}, section {SECTION!r}"
    if not out.check(code is not None, f"no python block in {where}"):
        return out
    assert code is not None
    if not out.check(EXAMPLE_URL in code, f"the block in {where} does not use {EXAMPLE_URL}"):
        return out
    with Robot(work, "docs-example", env) as robot:
        script = work / "docs_example.py"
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
