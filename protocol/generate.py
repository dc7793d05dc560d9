"""Regenerate ``protocol/generated/balancebot.py`` from ``protocol/balancebot.xml``.

Run ``python -m protocol.generate``. ``<include>`` resolves relative to the including
file, so the dialect is copied beside the definitions that pymavlink ships and mavgen runs
there. The output is deterministic for a given pymavlink version (pinned in
pyproject.toml); a test regenerates it and fails on any difference.
"""

from __future__ import annotations

import contextlib
import io
import shutil
import sys
import tempfile
from pathlib import Path

import pymavlink
from pymavlink.generator import mavgen

HERE = Path(__file__).resolve().parent
XML = HERE / "balancebot.xml"
OUTPUT = HERE / "generated" / "balancebot.py"
HEADER = (
    "# GENERATED FILE: do not edit. Source: protocol/balancebot.xml;"
    " regenerate with `python -m protocol.generate`.\n"
)


def generate_source(xml: Path = XML) -> str:
    """Return the generated module's text for the dialect at ``xml``."""
    definitions = Path(pymavlink.__file__).resolve().parent / "dialects" / "v20"
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for name in ("common.xml", "standard.xml", "minimal.xml"):
            shutil.copy(definitions / name, work / name)
        shutil.copy(xml, work / "balancebot.xml")
        out = work / "balancebot"
        opts = mavgen.Opts(str(out), wire_protocol="2.0", language="Python3", validate=False)
        with contextlib.redirect_stdout(io.StringIO()) as chatter:
            ok = mavgen.mavgen(opts, [str(work / "balancebot.xml")])
        if not ok:
            raise RuntimeError(f"mavgen failed on {xml}: {chatter.getvalue()}")
        text = (work / "balancebot.py").read_text()
    # mavgen names the temporary folder in its banner; keep the output independent of it.
    text = text.replace(str(work) + "/", "")
    return HEADER + text


def main() -> int:
    OUTPUT.parent.mkdir(parents=True, exist_ok=True)
    OUTPUT.write_text(generate_source())
    print(f"wrote {OUTPUT.relative_to(HERE.parent)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
