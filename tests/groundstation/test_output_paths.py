"""Every command that writes a file refuses an output whose folder is missing the same
way, before any work starts: one line ``cannot write PATH: no folder DIR``, exit status
2 (a usage error, README "Exit status"), and nothing written. Checked against the
commands as a user runs them, each as a process; no robot answers on the URL given, so
a command that went on to its work would end otherwise (no answer, exit 3)."""

from __future__ import annotations

import os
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
    ("log", "download", "1", "--out", "OUT.mcap"),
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
    ("log", "identify", "LOG", "--parm", "OUT.parm"),
    ("log", "identify", "LOG", "--plot", "OUT.png"),
    ("log", "whatif", "LOG", "--params", "LOG", "--out", "OUT"),
    ("log", "whatif", "LOG", "--params", "LOG", "--plot", "OUT.png"),
    ("sim", "tune-controller", "--params", "LOG", "--parm", "OUT.parm"),
]


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from sim_robot.onboard_log import write_scenario_log
    from sim_robot.scenarios import run_scenario

    folder = tmp_path_factory.mktemp("logs")
    write_scenario_log(folder / "fig11.mcap", run_scenario("fig11", duration=2.0, seed=0))
    return folder


def _files(root: Path) -> dict[str, int]:
    return {str(p.relative_to(root)): p.lstat().st_size for p in sorted(root.rglob("*"))}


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


def _outputs_of(app: object) -> dict[tuple[str, ...], set[str]]:
    """Every command's outputs: its output options, --rerun (a save= file, or spawn's
    without a display) and the outputs given as arguments (:data:`OUTPUT_ARGUMENTS`)."""
    import typer.main

    outputs = {"--out", "--plot", "--parm", "--log", "--record", "--rerun"}
    found: dict[tuple[str, ...], set[str]] = {}

    def walk(group: object, path: tuple[str, ...]) -> None:
        for name, cmd in getattr(group, "commands", {}).items():
            walk(cmd, (*path, name))
            opts = {o for p in getattr(cmd, "params", []) for o in p.opts if o in outputs}
            if (*path, name) in OUTPUT_ARGUMENTS:
                opts.add("FILE")
            if opts:
                found[(*path, name)] = opts

    walk(typer.main.get_command(app), ())  # type: ignore[arg-type]
    return found


# ---------------------------------------------------------------- two outputs, one file
# The commands' outputs given as arguments (the rest are options).
OUTPUT_ARGUMENTS = {("record",), ("keygen",), ("param", "save")}
# Each pair of outputs of a command, A and B: B is given as A's path itself, as a symlink
# to it (A not written yet) and as a hard link to it (A an existing file).
TWO_OUTPUTS: list[tuple[tuple[str, ...], str, str]] = [
    (("demo", "--out", "A.rrd", "--rerun", "save=B.rrd"), "--out", "--rerun"),
    (("record", "A.rrd", "--rerun", "save=B.rrd"), "FILE", "--rerun"),
    (("monitor", "--record", "A.rrd", "--rerun", "save=B.rrd"), "--record", "--rerun"),
    (("drive", "--record", "A.rrd", "--rerun", "save=B.rrd"), "--record", "--rerun"),
    (("sim", "scenario", "fig11", "--out", "A.png", "--plot", "B.png"), "--out", "--plot"),
    (("log", "refilter", "LOG", "--out", "A.png", "--plot", "B.png"), "--out", "--plot"),
    (("log", "tune", "LOG", "--plot", "A.png", "--parm", "B.png"), "--plot", "--parm"),
    (("log", "tune", "LOG", "--parm", "A.parm", "--out", "B.parm"), "--parm", "--out"),
    (("log", "tune", "DIR", "--plot", "A.png", "--out", "B.png"), "--plot", "--out"),
    (("log", "compare", "LOG", "--plot", "A.png", "--rerun", "save=B.rrd"), "--plot", "--rerun"),
    (("log", "identify", "LOG", "--parm", "A.parm", "--plot", "B.png"), "--parm", "--plot"),
    (
        ("log", "whatif", "LOG", "--params", "LOG", "--plot", "A.png", "--rerun", "save=B.rrd"),
        "--plot",
        "--rerun",
    ),
    (
        ("log", "whatif", "LOG", "--params", "LOG", "--out", "A.rrd", "--rerun", "save=B.rrd"),
        "--out",
        "--rerun",
    ),
    (
        ("log", "whatif", "LOG", "--params", "LOG", "--out", "A.png", "--plot", "B.png"),
        "--out",
        "--plot",
    ),
]


def test_every_pair_of_outputs_is_tried() -> None:
    # A command with two or more outputs has each pair given the same file below.
    from groundstation.cli.main import app

    pairs = {
        (path, frozenset((a, b)))
        for path, opts in _outputs_of(app).items()
        for a in opts
        for b in opts
        if a < b
    }
    tried = {
        (path, frozenset((a, b)))
        for command, a, b in TWO_OUTPUTS
        for path, _ in pairs
        if command[: len(path)] == path
    }
    assert tried >= pairs, sorted(pairs - tried)


@pytest.mark.parametrize("how", ["the same path", "a symlink", "a hard link"])
@pytest.mark.parametrize(
    ("command", "first", "second"), TWO_OUTPUTS, ids=[" ".join(c[0]) for c in TWO_OUTPUTS]
)
def test_two_outputs_that_are_one_file_are_refused(
    command: tuple[str, ...], first: str, second: str, how: str, logs: Path, tmp_path: Path
) -> None:
    a = next(x.rpartition("=")[2] for x in command if x.startswith(("A.", "save=A.")))
    b = next(x.rpartition("=")[2] for x in command if "B." in x)
    path_a, path_b = tmp_path / a, tmp_path / b
    if how == "the same path":
        if path_a.suffix != path_b.suffix:
            pytest.skip("each output has its own suffix")
        path_b = path_a
    elif how == "a symlink":
        path_b.symlink_to(path_a)  # dangling: A is not there yet
    else:
        path_a.write_bytes(b"kept as it is\n")
        path_b.hardlink_to(path_a)
    subs = {a: str(path_a), b: str(path_b), "LOG": str(logs / "fig11.mcap"), "DIR": str(logs)}
    args = []
    for x in command:
        prefix, eq, name = x.rpartition("=")
        args.append(f"{prefix}{eq}{subs.get(name, name)}")
    before, logs_before = _files(tmp_path), _files(logs)

    line = _one_error(*_invoke(args), expected=2)

    assert f"cannot write {path_b} as {second}: it is also the {first} output" in line, line
    assert _files(tmp_path) == before and _files(logs) == logs_before


# ---------------------------------------------------------------- an output that is an input
# Run in-process (typer's CliRunner): each refusal comes before any work. LOG is a log,
# DIR a folder holding it, KEY a signing key; HARD.x and SOFT.x are a hard link and a
# symlink to LOG (or to KEY, for the commands whose input is the key) with suffix x.
AN_INPUT: list[tuple[str, ...]] = [
    ("log", "tune", "LOG", "--parm", "HARD.parm"),
    ("log", "tune", "LOG", "--plot", "SOFT.png"),
    ("log", "tune", "DIR", "--out", "DIR/new.mcap"),
    ("log", "tune", "DIR", "--out", "HARD.parquet"),
    ("log", "summary", "DIR", "--out", "DIR/sub/new.mcap"),
    ("log", "summary", "DIR", "--out", "SOFT.parquet"),
    ("log", "refilter", "LOG", "--out", "LOG"),
    ("log", "refilter", "LOG", "--out", "HARD.mcap"),
    ("log", "refilter", "LOG", "--plot", "HARD.png"),
    ("log", "plot", "LOG", "--out", "SOFT.png"),
    ("log", "compare", "LOG", "--plot", "HARD.svg"),
    ("log", "compare", "LOG", "--rerun", "save=HARD.rrd"),
    ("log", "view", "LOG", "--rerun", "save=SOFT.rrd"),
    ("log", "import-tlog", "LOG", "--out", "LOG"),
    ("log", "recover", "LOG", "--out", "SOFT.mcap"),
    ("log", "export", "LOG", "--format", "csv", "--out", "DIR"),  # DIR/BALANCE_STATE.csv
    ("--key", "KEY", "record", "KEY"),
    ("--key", "KEY", "record", "rec.mcap", "--rerun", "save=HARD.rrd"),
    ("--key", "KEY", "monitor", "--record", "SOFT.mcap"),
    ("--key", "KEY", "drive", "--record", "HARD.mcap"),
    ("--key", "KEY", "param", "save", "KEY"),
    ("sim", "serve", "--key", "KEY", "--log", "HARD.mcap", "--duration", "0.1"),
    ("log", "identify", "LOG", "--parm", "HARD.parm"),
    ("log", "identify", "LOG", "--plot", "SOFT.png"),
    ("log", "whatif", "LOG", "--params", "LOG", "--plot", "HARD.png"),
    ("sim", "tune-controller", "--params", "LOG", "--parm", "SOFT.parm"),
]


def _invoke(args: list[str]) -> tuple[int, str, str]:
    from typer.testing import CliRunner

    from groundstation.cli.main import app

    result = CliRunner().invoke(app, ["--connect", NOBODY, *args])
    return result.exit_code, result.stdout, result.stderr


def _one_error(code: int, out: str, err: str, expected: int) -> str:
    assert code == expected, (code, out, err)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("groundstation: error: "), lines[0]
    return lines[0]


@pytest.mark.parametrize("command", AN_INPUT, ids=" ".join)
def test_an_output_that_is_an_input_is_refused_by_identity(
    command: tuple[str, ...], logs: Path, tmp_path: Path
) -> None:
    import shutil

    from protocol.signing import write_key

    folder = tmp_path / "dir"
    (folder / "sub").mkdir(parents=True)
    log = folder / "fig11.mcap"
    shutil.copy(logs / "fig11.mcap", log)
    key = tmp_path / "robot.key"
    write_key(key)
    (folder / "BALANCE_STATE.csv").hardlink_to(log)
    linked = key if "KEY" in command else log
    args = []
    for a in command:
        if "HARD." in a or "SOFT." in a:
            prefix, _, name = a.rpartition("=")
            link = tmp_path / name.replace("HARD", "hard").replace("SOFT", "soft")
            link.hardlink_to(linked) if "HARD" in a else link.symlink_to(linked)
            a = f"{prefix}={link}" if prefix else str(link)
        a = a.replace("LOG", str(log)).replace("DIR", str(folder)).replace("KEY", str(key))
        args.append(a)
    before = _files(tmp_path)
    sums = {p: p.read_bytes() for p in (log, key)}

    line = _one_error(*_invoke(args), expected=2)

    assert "cannot write" in line and "input" in line, line
    assert _files(tmp_path) == before
    assert {p: p.read_bytes() for p in (log, key)} == sums


# ---------------------------------------------------------------- special files
# Outputs that are devices, reached through a symlink with the output's suffix: written
# through (never replaced), a full disk one line naming the output, exit 1.
DEVICE_OUTPUTS: list[tuple[str, ...]] = [
    ("log", "tune", "LOG", "--parm", "DEV.parm"),
    ("log", "tune", "DIR", "--out", "DEV.parquet"),
    ("log", "summary", "DIR", "--out", "DEV.parquet"),
    ("log", "plot", "LOG", "--out", "DEV.png"),
    ("log", "refilter", "LOG", "--out", "DEV.mcap"),
    ("log", "recover", "LOG", "--out", "DEV.mcap"),
    ("sim", "scenario", "fig11", "--duration", "0.5", "--plot", "DEV.png"),
    ("sim", "scenario", "fig11", "--duration", "0.5", "--out", "DEV.mcap"),
    (
        "sim",
        "sweep",
        "fig11",
        "--grid",
        "SIM_L=0.3:0.4:2",
        "--grid",
        "theta0=1:2:2",
        "--plot",
        "DEV.svg",
    ),
]


@pytest.mark.parametrize(
    ("command", "device"),
    [(c, "/dev/full") for c in DEVICE_OUTPUTS]
    + [(c, "/dev/null") for c in DEVICE_OUTPUTS if c[1] in ("plot", "recover", "scenario")],
    ids=lambda v: " ".join(v) if isinstance(v, tuple) else v,
)
def test_a_device_is_written_through_never_replaced(
    command: tuple[str, ...], device: str, logs: Path, tmp_path: Path
) -> None:
    args, link = [], None
    for a in command:
        if "DEV." in a:
            link = tmp_path / a.replace("DEV", "device")
            link.symlink_to(device)
            a = str(link)
        args.append(a.replace("LOG", str(logs / "fig11.mcap")).replace("DIR", str(logs)))
    before, logs_before = _files(tmp_path), _files(logs)

    code, out, err = _invoke(args)

    assert link is not None and link.is_symlink() and os.readlink(link) == device
    assert _files(tmp_path) == before and _files(logs) == logs_before  # nothing beside it
    if device == "/dev/null":
        assert code == 0, (code, out, err)
    else:
        line = _one_error(code, out, err, expected=1)
        assert str(link) in line and "No space left on device" in line, line


@pytest.mark.parametrize(
    "command",
    [
        ("log", "plot", "LOG", "--out", "FIFO.png"),
        ("log", "tune", "LOG", "--parm", "FIFO.parm"),
        ("sim", "scenario", "fig11", "--out", "FIFO.mcap"),
        ("sim", "serve", "--log", "FIFO.mcap", "--duration", "0.1"),
        ("record", "FIFO.mcap"),
    ],
    ids=" ".join,
)
def test_an_output_that_is_a_fifo_is_refused(
    command: tuple[str, ...], logs: Path, tmp_path: Path
) -> None:
    args = []
    for a in command:
        if "FIFO." in a:
            os.mkfifo(tmp_path / a)
            a = str(tmp_path / a)
        args.append(a.replace("LOG", str(logs / "fig11.mcap")))
    line = _one_error(*_invoke(args), expected=2)
    assert "it is a FIFO" in line, line


# Every command that reads a log, and the key: a FIFO (with no writer: opening it to read
# would wait for ever) is refused at once.
READS: list[tuple[str, ...]] = [
    ("log", "info", "FIFO"),
    ("log", "summary", "FIFO"),
    ("log", "refilter", "FIFO"),
    ("log", "tune", "FIFO"),
    ("log", "compare", "FIFO"),
    ("log", "plot", "FIFO"),
    ("log", "export", "FIFO", "--format", "csv", "--out", "OUT"),
    ("log", "import-tlog", "FIFO", "--out", "OUT.mcap"),
    ("log", "recover", "FIFO", "--out", "OUT.mcap"),
    ("log", "view", "FIFO", "--rerun", "save=OUT.rrd"),
    ("--key", "FIFO", "param", "list"),
    ("sim", "serve", "--key", "FIFO", "--duration", "0.1"),
]


@pytest.mark.parametrize("command", READS, ids=" ".join)
def test_an_input_that_is_a_fifo_is_refused_not_waited_on(
    command: tuple[str, ...], tmp_path: Path
) -> None:
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    args = [a.replace("FIFO", str(fifo)).replace("OUT", str(tmp_path / "out")) for a in command]
    line = _one_error(*_invoke(args), expected=2)
    assert "not a file" in line or "not a regular file" in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fifo"]


# ---------------------------------------------------------------- spawn's fallback file
# Without a display, spawn saves an .rrd (beside the log or the recording): an output like
# any other. LOG is a log in the test's folder; what stands at the fallback's path, and
# what the refusal says.
FALLBACKS: list[tuple[tuple[str, ...], str, str, str]] = [
    (("log", "view", "LOG", "--rerun", "spawn"), "fig11.rrd", "symlink", "an input"),
    (("log", "compare", "LOG", "--rerun", "spawn"), "fig11-compare.rrd", "hard link", "an input"),
    (("record", "rec.mcap", "--rerun", "spawn"), "rec.rrd", "FIFO", "it is a FIFO"),
    (("monitor", "--record", "rec.mcap", "--rerun", "spawn"), "rec.rrd", "FIFO", "it is a FIFO"),
    (("drive", "--rerun", "spawn", "--record", "rec.mcap"), "rec.rrd", "folder", "is a folder"),
    (("record", "rec.rrd", "--rerun", "spawn"), "rec.rrd", "nothing", "also the FILE output"),
]


@pytest.mark.parametrize(
    ("command", "fallback", "there", "says"), FALLBACKS, ids=[" ".join(c[0]) for c in FALLBACKS]
)
def test_spawns_fallback_file_is_checked_as_an_output(
    command: tuple[str, ...], fallback: str, there: str, says: str, logs: Path, tmp_path: Path
) -> None:
    import shutil

    from typer.testing import CliRunner

    from groundstation.cli.main import app

    log = tmp_path / "fig11.mcap"
    shutil.copy(logs / "fig11.mcap", log)
    target = tmp_path / fallback
    if there == "symlink":
        target.symlink_to(log)
    elif there == "hard link":
        target.hardlink_to(log)
    elif there == "FIFO":
        os.mkfifo(target)
    elif there == "folder":
        target.mkdir()
    args = [str(tmp_path / a) if a.startswith("rec.") else a for a in command]
    args = [str(log) if a == "LOG" else a for a in args]
    before, data = _files(tmp_path), log.read_bytes()

    result = CliRunner().invoke(
        app, ["--connect", NOBODY, *args], env={"DISPLAY": "", "WAYLAND_DISPLAY": ""}
    )

    line = _one_error(result.exit_code, result.stdout, result.stderr, expected=2)
    assert f"cannot write {target}" in line and says in line, line
    assert _files(tmp_path) == before and log.read_bytes() == data
