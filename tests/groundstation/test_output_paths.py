"""Every command that writes a file refuses an output whose folder is missing the same
way, before any work starts: one line ``cannot write PATH: no folder DIR``, exit status
2 (a usage error, README "Exit status"), and nothing written. Checked against the
commands as a user runs them, each as a process; no robot answers on the URL given, so
a command that went on to its work would end otherwise (no answer, exit 3)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

# An address where nobody answers: reaching for the robot would be exit 3, not 2.
NOBODY = "udpout:127.0.0.1:9"

# Each command, with LOG an on-board log, DIR a folder holding it, and OUT the output in
# a folder that does not exist (MISSING).
COMMANDS: list[tuple[str, ...]] = [
    ("record", "OUT.mcap"),
    ("record", "KEPT/rec.mcap", "--rerun", "save=OUT.rrd"),
    ("monitor", "--record", "OUT.mcap"),
    ("drive", "--record", "OUT.mcap"),
    ("param", "save", "OUT.parm"),
    ("keygen", "OUT.key"),
    ("demo", "--out", "OUT"),
    ("sim", "serve", "--log", "OUT.mcap", "--duration", "0.1"),
    ("sim", "scenario", "fig11", "--out", "OUT.mcap"),
    ("sim", "scenario", "fig11", "--plot", "OUT.png"),
    ("sim", "sweep", "fig11", "--grid", "SIM_L=0.3:0.4:2", "--plot", "OUT.png"),
    ("log", "refilter", "LOG", "--out", "OUT.mcap"),
    ("log", "refilter", "LOG", "--plot", "OUT.png"),
    ("log", "tune", "LOG", "--plot", "OUT.png"),
    ("log", "tune", "LOG", "--parm", "OUT.parm"),
    ("log", "tune", "DIR", "--out", "OUT.parquet"),
    ("log", "summary", "DIR", "--out", "OUT.parquet"),
    ("log", "plot", "LOG", "--out", "OUT.png"),
    ("log", "compare", "LOG", "--plot", "OUT.png"),
    ("log", "compare", "LOG", "--rerun", "save=OUT.rrd"),
    ("log", "export", "LOG", "--format", "csv", "--out", "OUT"),
    ("log", "import-tlog", "LOG", "--out", "OUT.mcap"),
    ("log", "recover", "LOG", "--out", "OUT.mcap"),
    ("log", "view", "LOG", "--rerun", "save=OUT.rrd"),
]


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from sim_robot.onboard_log import write_scenario_log
    from sim_robot.scenarios import run_scenario

    folder = tmp_path_factory.mktemp("logs")
    write_scenario_log(folder / "fig11.mcap", run_scenario("fig11", duration=2.0, seed=0))
    return folder


def _files(root: Path) -> dict[str, int]:
    return {str(p.relative_to(root)): p.stat().st_size for p in sorted(root.rglob("*"))}


@pytest.mark.parametrize("command", COMMANDS, ids=" ".join)
def test_an_output_in_a_missing_folder_is_a_usage_error(
    command: tuple[str, ...], logs: Path, tmp_path: Path
) -> None:
    missing = tmp_path / "missing"
    kept = tmp_path / "kept"
    kept.mkdir()
    subs = {
        "LOG": str(logs / "fig11.mcap"),
        "DIR": str(logs),
        "OUT": str(missing / "out"),
        "KEPT": str(kept),
    }
    args = []
    for a in command:
        for k, v in subs.items():
            a = a.replace(k, v)
        args.append(a)
    out = next(a.removeprefix("save=") for a in args if str(missing) in a)
    before, logs_before = _files(tmp_path), _files(logs)

    ran = subprocess.run(
        [sys.executable, "-m", "groundstation.cli", "--connect", NOBODY, *args],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        stdin=subprocess.DEVNULL,
    )

    assert ran.returncode == 2, (ran.returncode, ran.stderr)
    lines = [ln for ln in ran.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in ran.stderr, ran.stderr
    assert lines[0].startswith("groundstation: error: "), lines[0]
    assert f"cannot write {out}: no folder {missing}" in lines[0], lines[0]
    assert ran.stdout == ""
    assert not missing.exists()
    assert _files(tmp_path) == before and _files(logs) == logs_before


def test_every_output_option_is_in_the_list() -> None:
    # Every option that names an output file or folder, on every command, is tried above
    # (the outputs given as arguments, and --rerun save=, are listed by hand).
    import typer.main

    from groundstation.cli.main import app

    outputs = {"--out", "--plot", "--parm", "--log", "--record"}
    found: dict[tuple[str, ...], set[str]] = {}

    def walk(group: object, path: tuple[str, ...]) -> None:
        for name, cmd in getattr(group, "commands", {}).items():
            walk(cmd, (*path, name))
            opts = {o for p in getattr(cmd, "params", []) for o in p.opts if o in outputs}
            if opts:
                found[(*path, name)] = opts

    walk(typer.main.get_command(app), ())
    tried = {
        path: {o for c in COMMANDS if c[: len(path)] == path for o in c if o in outputs}
        for path in found
    }
    assert tried == found
