"""Ctrl-C, as a terminal sends it (SIGINT to the command's process group), to real
processes at a moment each is shown to be under way (its progress on the terminal, a
line it prints), never after a sleep: a command that does a job stops with status 130
and says on stderr what it kept; a command that runs until Ctrl-C stops with status 0
(groundstation/errors.py). `sim sweep` and `sim serve` are in
tests/groundstation/test_cli_exit_codes.py, `record` and `status --watch` in the tests
of their own."""

from __future__ import annotations

import contextlib
import json
import os
import random
import signal
from collections.abc import Callable, Iterator
from pathlib import Path

import psutil
import pytest

from bench.harness import Serve, Terminal
from protocol import messages as m
from protocol.netem import Impairer, Impairments, NetemProxy
from tests.end_to_end.conftest import run_gs

# How long a command may take to show it is under way, and to stop once interrupted (s).
START_S = 300.0
STOP_S = 120.0
INTERRUPTED = "groundstation: interrupted; "


def _ctrl_c(t: Terminal, needle: str) -> int:
    """Ctrl-C once ``needle`` is on ``t``'s screen; its exit status (and no traceback)."""
    t.wait_for(needle, timeout=START_S)
    os.killpg(t.proc.pid, signal.SIGINT)
    code = t.wait(STOP_S)
    assert "Traceback" not in t.output, t.output
    return code


def _said(t: Terminal) -> str:
    """The line the interrupted command said what it kept on."""
    lines = [ln.strip() for ln in t.output.splitlines() if INTERRUPTED in ln]
    assert len(lines) == 1, t.output[-2000:]
    return lines[0][lines[0].index(INTERRUPTED) + len(INTERRUPTED) :]


def _ended(processes: list[psutil.Process]) -> None:
    """Every one of ``processes`` has ended (or is a zombie its parent has not reaped)."""
    for p in processes:
        with contextlib.suppress(psutil.NoSuchProcess):
            assert not p.is_running() or p.status() == psutil.STATUS_ZOMBIE, p


@pytest.fixture(scope="module")
def long_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Five minutes of fig15 (DC motors, sensor noise): reading it and fitting to it
    take a second or more, on any machine."""
    from analysis.many import summary_row
    from analysis.tune import tune
    from sim_robot.onboard_log import write_scenario_log
    from sim_robot.scenarios import run_scenario

    folder = tmp_path_factory.mktemp("long")
    path, short = folder / "long.mcap", folder / "short.mcap"
    write_scenario_log(path, run_scenario("fig15", duration=300.0, seed=0))
    # The jobs below once through, on a short log: their compiled code is then in numba's
    # cache, and the commands start their work at once (a Ctrl-C inside the compiler is
    # numba's to report, and lost: it lands in a callback from native code).
    write_scenario_log(short, run_scenario("fig15", duration=5.0, seed=0))
    tune(short, "grid", with_surface=True)
    summary_row(short)
    return path


@pytest.fixture(scope="module")
def robot() -> Iterator[Serve]:
    """One `sim serve` for the tests that need a robot (none of them leaves it other
    than it found it but for the parameter it says it set)."""
    serve = Serve()
    yield serve
    serve.stop()


@pytest.fixture
def terminal() -> Iterator[Callable[..., Terminal]]:
    started: list[Terminal] = []

    def start(*args: str) -> Terminal:
        t = Terminal(*args)
        started.append(t)
        return t

    yield start
    for t in started:
        t.close()


def test_log_tune_interrupted_writes_nothing(
    long_log: Path, terminal: Callable[..., Terminal], tmp_path: Path
) -> None:
    plot, parm = tmp_path / "surface.png", tmp_path / "tuned.parm"
    t = terminal(
        "log", "tune", str(long_log), "--method", "grid", "--plot", str(plot), "--parm", str(parm)
    )
    assert _ctrl_c(t, "%") == 130, t.output  # the reading's progress: under way
    assert _said(t) == "nothing was written (the figure and the .parm come after the fit)"
    assert sorted(tmp_path.iterdir()) == []


def test_log_refilter_interrupted_writes_nothing(
    long_log: Path, terminal: Callable[..., Terminal], tmp_path: Path
) -> None:
    out, plot = tmp_path / "refiltered.mcap", tmp_path / "refiltered.png"
    t = terminal(
        "log", "refilter", str(long_log), "--r", "0.2", "--out", str(out), "--plot", str(plot)
    )
    assert _ctrl_c(t, "%") == 130, t.output  # the reading's progress: under way
    assert _said(t) == "nothing was written (the log and the figure come after the re-filtering)"
    assert sorted(tmp_path.iterdir()) == []


def test_log_summary_of_a_folder_interrupted_writes_nothing(
    long_log: Path, terminal: Callable[..., Terminal], tmp_path: Path
) -> None:
    folder = tmp_path / "logs"
    folder.mkdir()
    for i in range(8):  # eight logs (one file's hard links): seconds of work for the workers
        (folder / f"run{i}.mcap").hardlink_to(long_log)
    t = terminal("log", "summary", str(folder))
    t.wait_for("%", timeout=START_S)  # the logs handed to Dask: under way
    workers = psutil.Process(t.proc.pid).children(recursive=True)
    assert workers
    # The workers get the Ctrl-C too, as on a terminal: they leave stopping to it.
    assert _ctrl_c(t, "%") == 130, t.output
    out = folder / "summary.parquet"
    assert _said(t) == f"nothing was written ({out} is written when every log is done)"
    assert sorted(p.name for p in folder.iterdir()) == [f"run{i}.mcap" for i in range(8)]
    _ended(workers)


def test_sim_scenario_interrupted_writes_nothing(
    long_log: Path, terminal: Callable[..., Terminal], tmp_path: Path
) -> None:
    out, plot = tmp_path / "run.mcap", tmp_path / "run.png"
    # An hour of fig15 (its robot compiled when long_log was made): long enough that its
    # progress shows before it ends.
    t = terminal(
        "sim", "scenario", "fig15", "--duration", "3600", "--out", str(out), "--plot", str(plot)
    )
    assert _ctrl_c(t, "%") == 130, t.output
    assert _said(t) == "nothing was written (the log and the figure come after the run)"
    assert sorted(tmp_path.iterdir()) == []


def _changes() -> dict[str, float]:
    """Six changes in range, each a tenth above the default (or below, at the maximum)."""
    from groundstation.cli.param import _specs

    picked = {}
    for spec in _specs().values():
        if spec.name.startswith("KF_") and spec.kind == "float" and len(picked) < 6:
            up = spec.default * 1.1 if spec.default else 0.5 * spec.maximum
            picked[spec.name] = up if up <= spec.maximum else spec.default * 0.9
    assert len(picked) == 6
    return picked


class _NoSecondSet(Impairer):
    """Every datagram on at once, but the PARAM_SETs of one parameter: the robot never
    hears them, so the load waits for its confirmation (resending it for 6 s)."""

    def __init__(self, name: str) -> None:
        super().__init__(Impairments(), random.Random(0))
        self.name = name.encode()

    def admit(self, data: bytes, now: float) -> list[tuple[float, bytes]]:
        msgid = int.from_bytes(data[7:10], "little") if data[:1] == b"\xfd" else -1
        if msgid == m.ParamSet.id and self.name in data:
            return []
        return [(now, data)]


def test_param_load_interrupted_says_what_the_robot_kept(
    robot: Serve, terminal: Callable[..., Terminal], tmp_path: Path
) -> None:
    changes = _changes()
    first, second = list(changes)[:2]
    parm = tmp_path / "tuned.parm"
    parm.write_text("".join(f"{n} {v!r}\n" for n, v in changes.items()))
    host, _, port = robot.url.removeprefix("udpout:").rpartition(":")
    with NetemProxy((host, int(port)), Impairments()) as link:
        link.up = _NoSecondSet(second)
        t = terminal("--connect", link.url, "param", "load", str(parm))
        # The first set confirmed, the second sent and waiting for the robot's word.
        assert _ctrl_c(t, f"set {second}") == 130, t.output
    assert _said(t) == (
        f"1 of the 6 changes set and kept by the robot ({first}); {second} sent, not"
        f" confirmed (check it with `param get {second}`); the other 4 not sent"
    )
    # What it says holds on the robot: the first changed, the rest as they were (the
    # robot's KF_ values, read in one list).
    rows = json.loads(run_gs(robot.url, "param", "list", "KF_*", "--json").ok())
    on_robot = {row["name"]: float(row["value"]) for row in rows}
    for name, value in changes.items():
        got = on_robot[name]
        assert (got == pytest.approx(value, rel=1e-3)) == (name == first), (name, got)


def test_demo_interrupted_says_what_it_kept_and_stops_its_processes(
    terminal: Callable[..., Terminal], tmp_path: Path
) -> None:
    out = tmp_path / "demo"
    t = terminal("demo", "--out", str(out), "--rerun", f"save={tmp_path / 'demo.rrd'}")
    t.wait_for("4. A session from the command line", timeout=START_S)
    children = psutil.Process(t.proc.pid).children(recursive=True)
    assert children  # the simulator and the recorder
    assert _ctrl_c(t, "$ groundstation") == 130, t.output
    said = _said(t)
    files = sorted(out.iterdir())
    assert said == f"kept {', '.join(str(p) for p in files)}", said
    assert out / "fig11.mcap" in files
    _ended(children)


@pytest.mark.parametrize("command", ["monitor", "drive"])
def test_a_dashboard_ends_normally_on_ctrl_c(
    command: str, robot: Serve, terminal: Callable[..., Terminal], tmp_path: Path
) -> None:
    rec = tmp_path / f"{command}.mcap"
    t = terminal("--connect", robot.url, command, "--record", str(rec))
    t.wait_for("link up", timeout=START_S)
    assert _ctrl_c(t, "link up") == 0, t.output
    assert INTERRUPTED not in t.output
    assert "0 dropped" in t.output  # the recording closed as at any normal end
