"""A MAVProxy tlog through ``groundstation log import-tlog``, checked against pymavlink's
``mavlogdump.py`` (run in the tool environment, with the balancebot dialect) on the same
tlog: message counts by type, every field of every message, and the receive times.

Skipped, with the reason, while ``groundstation log import-tlog --help`` fails (the
command is not there yet).
"""

from __future__ import annotations

import json
import subprocess
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

from interop.common import GROUNDSTATION, TOOLS_PY, TOOLS_VENV, Outcome, same_value
from protocol.log import log_records, read_log


def mavlogdump(tlog: Path, env: dict[str, str]) -> list[dict[str, Any]]:
    """Every message of the tlog as pymavlink's mavlogdump prints it (JSON lines)."""
    script = TOOLS_VENV / "bin" / "mavlogdump.py"
    proc = subprocess.run(
        [str(TOOLS_PY), str(script), "--dialect", "balancebot", "--format", "json", str(tlog)],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
        check=True,
    )
    return [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]


def check_tlog(work: Path, env: dict[str, str], tlog: Path | None) -> Outcome:
    out = Outcome("tlog import vs mavlogdump")
    probe = subprocess.run(
        [*GROUNDSTATION, "log", "import-tlog", "--help"],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    if probe.returncode != 0:
        return out.skip(
            "`groundstation log import-tlog --help` fails: the command is not in this"
            " build yet; this check runs once it is"
        )
    if tlog is None:
        return out.skip("no MAVProxy tlog (the MAVProxy check did not run or wrote none)")
    mcap = work / "tlog-import.mcap"
    imported = subprocess.run(
        [*GROUNDSTATION, "log", "import-tlog", str(tlog), "--out", str(mcap)],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    if not out.check(imported.returncode == 0, f"import-tlog failed: {imported.stderr.strip()}"):
        return out
    info = read_log(mcap)
    records = log_records(info)
    ours: dict[str, list[Any]] = defaultdict(list)
    for r in records:
        ours[r.name].append(r)
    dumped = mavlogdump(tlog, env)
    theirs: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for d in dumped:
        theirs[d["meta"]["type"]].append(d)
    count_ours = Counter({k: len(v) for k, v in ours.items()})
    count_theirs = Counter({k: len(v) for k, v in theirs.items()})
    out.check(
        count_ours == count_theirs,
        f"counts by type differ: import-tlog {dict(count_ours - count_theirs)} more,"
        f" mavlogdump {dict(count_theirs - count_ours)} more",
    )
    fields = compared = 0
    for name in sorted(set(ours) & set(theirs)):
        for rec, d in zip(ours[name], theirs[name], strict=False):
            compared += 1
            stamp = float(d["meta"]["timestamp"])
            if not out.check(
                abs(rec.log_time_ns / 1e9 - stamp) < 2e-6,
                f"{name}: log time {rec.log_time_ns / 1e9:.6f} s, tlog {stamp:.6f} s",
            ):
                break
            bad = [k for k, v in d["data"].items() if not same_value(rec.fields.get(k), v)]
            fields += len(d["data"])
            if not out.check(not bad, f"{name}: fields {bad} differ: {rec.fields} vs {d['data']}"):
                break
    out.figures.append(f"{len(count_theirs)} types, {compared} messages, {fields} fields equal")
    return out
