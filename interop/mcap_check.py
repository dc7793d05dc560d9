"""The project's MCAP files in readers it did not write: the TypeScript reference reader
(@mcap/core 2.2.2 with @mcap/support for zstd, under the machine's Node.js) and rerun's
``rerun mcap info`` / ``rerun mcap check``.

Two files: the lockstep simulator's on-board log (``sim scenario fig11 --out``) and a
ground-station recording of `sim serve` (``record``, with raw frames). For each, the
message count of every channel must equal what the project's reader gives, and the
first message of every JSON channel, decoded by @mcap/core, must equal the project's
record with the same MCAP sequence number, field by field.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

from interop.common import GROUNDSTATION, NODE_DIR, Outcome, Robot, same_value
from protocol.log import RAW_TOPIC, log_records, read_log, topic_of

RERUN = Path(sys.executable).parent / "rerun"


def write_files(work: Path, env: dict[str, str]) -> list[Path]:
    """fig11's on-board log and a 4 s recording of a balancing `sim serve`."""
    fig11 = work / "fig11.mcap"
    subprocess.run(
        [*GROUNDSTATION, "sim", "scenario", "fig11", "--out", str(fig11)],
        check=True,
        capture_output=True,
        timeout=300,
        env=env,
    )
    rec = work / "recording.mcap"
    with Robot(work, "record", env) as robot:
        url = f"udpout:127.0.0.1:{robot.port}"
        subprocess.run(
            [*GROUNDSTATION, "--connect", url, "balance", "--wait"],
            check=True,
            capture_output=True,
            timeout=120,
            env=env,
        )
        subprocess.run(
            [*GROUNDSTATION, "--connect", url, "record", str(rec), "--duration", "4"],
            check=True,
            capture_output=True,
            timeout=120,
            env=env,
        )
    return [fig11, rec]


def project_view(path: Path) -> tuple[dict[str, int], dict[tuple[str, int], dict[str, Any]]]:
    """Counts per topic, and every record by (topic, sequence), as the project reads them."""
    contents = read_log(path)
    records = log_records(contents)
    counts: dict[str, int] = {}
    by_seq: dict[tuple[str, int], dict[str, Any]] = {}
    for r in records:
        topic = topic_of(r.name)
        counts[topic] = counts.get(topic, 0) + 1
        by_seq[(topic, r.sequence)] = r.fields
    if contents.raw_frames:
        counts[RAW_TOPIC] = contents.raw_frames
    return counts, by_seq


def check_node(files: list[Path], env: dict[str, str]) -> Outcome:
    out = Outcome("@mcap/core 2.2.2 (Node.js)")
    node = shutil.which("node")
    if node is None or not (NODE_DIR / "node_modules" / "@mcap" / "core").is_dir():
        return out.skip("no Node.js or no interop/node/node_modules: run make interop")
    for path in files:
        proc = subprocess.run(
            [node, str(NODE_DIR / "read_mcap.mjs"), str(path)],
            capture_output=True,
            text=True,
            timeout=300,
            env=env,
            cwd=NODE_DIR,
        )
        if not out.check(proc.returncode == 0, f"{path.name}: {proc.stderr.strip()[-300:]}"):
            continue
        theirs = json.loads(proc.stdout)
        counts, by_seq = project_view(path)
        # A channel declared and never written (the lockstep log's BALANCE_SYSID when no
        # chirp ran) holds no record for the project's reader to count.
        their_counts = {t: c["count"] for t, c in theirs["channels"].items() if c["count"]}
        out.check(their_counts == counts, f"{path.name}: counts {their_counts} vs {counts}")
        encodings = {
            (c["schemaEncoding"], c["messageEncoding"])
            for t, c in theirs["channels"].items()
            if t != RAW_TOPIC
        }
        out.check(encodings == {("jsonschema", "json")}, f"{path.name}: encodings {encodings}")
        decoded = 0
        for topic, first in theirs["first"].items():
            if topic == RAW_TOPIC:
                continue
            mine = by_seq.get((topic, int(first["sequence"])))
            data = first["data"]
            same = (
                mine is not None
                and set(mine) == set(data)
                and all(same_value(mine[k], data[k]) for k in data)
            )
            out.check(same, f"{path.name} {topic}: @mcap/core {data} vs ours {mine}")
            decoded += 1
        total = sum(counts.values())
        out.check(
            theirs["statistics"] is not None and int(theirs["statistics"]["messageCount"]) == total,
            f"{path.name}: summary statistics {theirs['statistics']} vs {total} messages",
        )
        out.figures.append(
            f"{path.name}: {len(counts)} channels, {total} messages counted alike,"
            f" {decoded} first messages equal"
        )
    return out


_CHANNEL_ROW = re.compile(r"^\s*\d+\s+(/\S+)\s+(\d+)\s", re.MULTILINE)
_CHECK_ROW = re.compile(r"^(\w+)\s+\d+\s+\d+\s+(/\S+)", re.MULTILINE)


def check_rerun(files: list[Path], env: dict[str, str]) -> Outcome:
    out = Outcome("rerun mcap (rerun-sdk 0.41)")
    if not RERUN.exists():
        return out.skip(f"no rerun CLI at {RERUN}")
    for path in files:
        info = subprocess.run(
            [str(RERUN), "mcap", "info", str(path)],
            capture_output=True,
            text=True,
            timeout=300,
            env=env,
        )
        if not out.check(
            info.returncode == 0, f"rerun mcap info {path.name}: {info.stderr[-300:]}"
        ):
            continue
        theirs = {t: int(n) for t, n in _CHANNEL_ROW.findall(info.stdout) if int(n)}
        counts, _ = project_view(path)
        out.check(theirs == counts, f"{path.name}: rerun counts {theirs} vs ours {counts}")
        check = subprocess.run(
            [str(RERUN), "mcap", "check", str(path)],
            capture_output=True,
            text=True,
            timeout=300,
            env=env,
        )
        rows = _CHECK_ROW.findall(check.stdout)
        out.check(
            check.returncode == 0 and bool(rows) and all(s == "ok" for s, _t in rows),
            f"rerun mcap check {path.name}: {check.stdout.strip()[-400:]}",
        )
        out.figures.append(
            f"{path.name}: {len(theirs)} channels, {sum(theirs.values())} messages counted"
            f" alike, check ok on {len(rows)}"
        )
    return out
