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
import re
import shutil
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Final

import pymavlink
from pymavlink.generator import mavgen

HERE = Path(__file__).resolve().parent
XML = HERE / "balancebot.xml"
OUTPUT = HERE / "generated" / "balancebot.py"
HEADER = (
    "# GENERATED FILE: do not edit. Source: protocol/balancebot.xml;"
    " regenerate with `python -m protocol.generate`.\n"
)


#: The plan identities of MAVLink's common.xml (2024), which the definitions of the
#: pinned pymavlink predate: extension fields, so they leave each message's CRC_EXTRA
#: as it was, and a decoder without them reads the message as before. Added to the
#: copy of common.xml at the end of each message's extensions, as MAVLink has them.
PLAN_ID_FIELDS: Final = {
    "MISSION_COUNT": (
        '<field type="uint32_t" name="opaque_id">Id of current on-vehicle mission, fence, or'
        " rally point plan (on download from vehicle). 0 on upload to the vehicle from GCS."
        " 0 if plan ids are not supported.</field>",
    ),
    "MISSION_ACK": (
        '<field type="uint32_t" name="opaque_id">Id of new on-vehicle mission, fence, or'
        " rally point plan (on upload to vehicle). 0 on download from the vehicle to the GCS."
        " 0 if plan ids are not supported.</field>",
    ),
    "MISSION_CURRENT": (
        '<field type="uint32_t" name="mission_id" invalid="0">Id of current on-vehicle'
        " mission plan, or 0 if IDs are not supported or there is no mission loaded.</field>",
        '<field type="uint32_t" name="fence_id" invalid="0">Id of current on-vehicle fence'
        " plan, or 0 if IDs are not supported or there is no fence loaded.</field>",
        '<field type="uint32_t" name="rally_points_id" invalid="0">Id of current on-vehicle'
        " rally point plan, or 0 if IDs are not supported or there are no rally points"
        " loaded.</field>",
    ),
}


def with_plan_ids(common: str) -> str:
    """``common`` (common.xml's text) with :data:`PLAN_ID_FIELDS`; a message that has
    them already (a newer pymavlink) is left as it is."""
    for name, fields in PLAN_ID_FIELDS.items():
        found = re.search(rf'<message id="\d+" name="{name}">.*?(\n\s*)</message>', common, re.S)
        if found is None:
            raise RuntimeError(f"common.xml has no message {name}")
        first = re.search(r'name="\w+"', fields[0])
        if first is not None and first.group(0) in found.group(0):
            continue
        indent = found.group(1) + "  "
        added = "".join(indent + field for field in fields)
        common = common[: found.start(1)] + added + common[found.start(1) :]
    return common


@contextlib.contextmanager
def _definitions(xml: Path) -> Iterator[Path]:
    """A folder holding the dialect beside the definitions pymavlink ships (where its
    ``<include>`` finds them): the dialect's path there."""
    definitions = Path(pymavlink.__file__).resolve().parent / "dialects" / "v20"
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for name in ("standard.xml", "minimal.xml"):
            shutil.copy(definitions / name, work / name)
        (work / "common.xml").write_text(with_plan_ids((definitions / "common.xml").read_text()))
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
