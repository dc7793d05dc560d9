"""Regenerate ``protocol/generated/balancebot.py`` from ``protocol/balancebot.xml``.

Run ``python -m protocol.generate``; ``python -m protocol.generate --c DIR`` writes the
dialect's C headers (MAVLink 2, common included) under ``DIR`` instead, with the same
pinned mavgen, for a robot's firmware (``make c-headers``; docs/firmware.md).
``<include>`` resolves relative to the including file, so the dialect is copied beside
the definitions that pymavlink ships and mavgen runs there. The output is deterministic
for a given pymavlink version (pinned in pyproject.toml); a test regenerates it and fails
on any difference.
"""

from __future__ import annotations

import contextlib
import io
import shutil
import sys
import tempfile
from collections.abc import Iterator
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


@contextlib.contextmanager
def _definitions(xml: Path) -> Iterator[Path]:
    """A folder holding the dialect beside the definitions pymavlink ships (where its
    ``<include>`` finds them): the dialect's path there."""
    definitions = Path(pymavlink.__file__).resolve().parent / "dialects" / "v20"
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for name in ("common.xml", "standard.xml", "minimal.xml"):
            shutil.copy(definitions / name, work / name)
        shutil.copy(xml, work / "balancebot.xml")
        yield work / "balancebot.xml"


def generate_c(out: Path, xml: Path = XML) -> list[Path]:
    """Write the dialect's C headers under ``out`` (``out/balancebot/mavlink.h`` and
    its messages, ``out/common/``, ``out/minimal/``, the protocol's helpers); the header
    files written."""
    out.mkdir(parents=True, exist_ok=True)
    with _definitions(xml) as source:
        opts = mavgen.Opts(str(out), wire_protocol="2.0", language="C", validate=False)
        with contextlib.redirect_stdout(io.StringIO()) as chatter:
            ok = mavgen.mavgen(opts, [str(source)])
        if not ok:
            raise RuntimeError(f"mavgen failed on {xml}: {chatter.getvalue()}")
    return sorted(out.rglob("*.h"))


def generate_source(xml: Path = XML) -> str:
    """Return the generated module's text for the dialect at ``xml``."""
    with _definitions(xml) as source:
        work = source.parent
        out = work / "balancebot"
        opts = mavgen.Opts(str(out), wire_protocol="2.0", language="Python3", validate=False)
        with contextlib.redirect_stdout(io.StringIO()) as chatter:
            ok = mavgen.mavgen(opts, [str(source)])
        if not ok:
            raise RuntimeError(f"mavgen failed on {xml}: {chatter.getvalue()}")
        text = (work / "balancebot.py").read_text()
    # mavgen names the temporary folder in its banner; keep the output independent of it.
    text = text.replace(str(work) + "/", "")
    return HEADER + text


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if args[:1] == ["--c"] and len(args) == 2:
        headers = generate_c(Path(args[1]))
        print(f"wrote {len(headers)} C headers under {args[1]} (include balancebot/mavlink.h)")
        return 0
    if args:
        print("usage: python -m protocol.generate [--c DIR]", file=sys.stderr)
        return 2
    OUTPUT.parent.mkdir(parents=True, exist_ok=True)
    OUTPUT.write_text(generate_source())
    print(f"wrote {OUTPUT.relative_to(HERE.parent)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
