"""A sweep at scale: streamed a block of robots at a time in bounded memory, a grid too
large for the machine refused before anything runs, progress on a terminal.

Verdicts are bounded ratios and counts, never times: the peak RSS of a grid four times
as large against the same command's on a smaller one, in fresh processes.
"""

from __future__ import annotations

import json
import os
import pty
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

from sim_robot.scenario_batch import BLOCK_ROBOTS_MAX, block_size
from sim_robot.sweep import (
    SweepPlan,
    parse_axis,
    plan_sweep,
    run_sweep,
    sweep_json,
    sweep_json_text,
)

ROOT = Path(__file__).resolve().parents[2]

_PEAK = """
import resource, sys
from groundstation.cli.main import app
sys.argv = ["groundstation", "sim", "sweep", "fig15", "--grid", "SIM_L=0.24:0.36:{n}",
            "--grid", "SIM_MB=4.9:9.1:{n}", "--duration", "0.1", "--set", "KF_HOLD=0",
            "--json"]
try:
    app()
except SystemExit as exc:
    assert not exc.code, exc.code
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, file=sys.stderr)
"""


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(ROOT)}


def _peak_rss_kib(n: int) -> int:
    proc = subprocess.run(
        [sys.executable, "-c", _PEAK.format(n=n)],
        capture_output=True,
        text=True,
        env=_env(),
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["robot_steps"] > 0
    return int(proc.stderr.split()[-1])


def test_memory_stays_bounded_as_the_grid_grows() -> None:
    # 8,100 and 32,400 cells: two blocks of robots and eight; what is kept of a cell is its
    # figures.
    assert 1.9 * BLOCK_ROBOTS_MAX < 8_100
    small, large = _peak_rss_kib(90), _peak_rss_kib(180)
    assert large / small < 1.25, (small, large)


def _plan(n0: int, n1: int, **kw: Any) -> SweepPlan:
    axes = [parse_axis(f"SIM_L=0.24:0.36:{n0}"), parse_axis(f"SIM_MB=4.9:9.1:{n1}")]
    return plan_sweep("fig15", axes, duration=0.1, overrides={"KF_HOLD": 0.0}, **kw)


def test_a_sweep_runs_a_block_at_a_time_and_says_how_far_it_is() -> None:
    checked: list[tuple[int, int]] = []
    plan = _plan(60, 80, seeds=2, progress=lambda d, t: checked.append((d, t)))
    n = plan.n_robots
    size = block_size(plan.width)
    assert size == BLOCK_ROBOTS_MAX < n and plan.kept is not None
    assert checked[-1] == (4800, 4800) and checked == sorted(checked)
    ran: list[tuple[int, int]] = []
    result = run_sweep(plan, progress=lambda d, t: ran.append((d, t)))
    blocks = -(-n // size)
    assert ran == [(0, n)] + [(min((b + 1) * size, n), n) for b in range(blocks)]
    # The same cells rebuilt block by block (as a grid too large to keep builds them).
    rebuilt = run_sweep(replace(plan, kept=None))
    assert json.dumps(sweep_json(rebuilt)) == json.dumps(sweep_json(result))
    assert result.robot_steps == n * plan.width


def test_the_json_in_pieces_is_the_json_whole() -> None:
    result = run_sweep(_plan(3, 2, seeds=2))
    whole = json.dumps(sweep_json(result), indent=2)
    for rows in (1, 2, 1024):
        assert "".join(sweep_json_text(result, rows)) == whole


def test_a_grid_beyond_the_machine_is_refused_with_its_figure_before_anything_runs() -> None:
    # 10^11 robots: terabytes of figures on any machine. Refused with the figure and what
    # the machine has, exit 2; nothing was checked or run (no progress, no output).
    proc = subprocess.run(
        [
            sys.executable, "-m", "groundstation.cli", "sim", "sweep", "fig15",
            "--grid", "SIM_L=0.2:0.4:10000", "--grid", "SIM_MB=4:10:10000", "--seeds", "1000",
        ],
        capture_output=True,
        text=True,
        env=_env(),
        timeout=600,
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stdout == ""
    (line,) = proc.stderr.splitlines()
    assert line.startswith(
        "groundstation: error: a 10,000 x 10,000 grid (100,000,000 cells x 1000 seed(s))"
        " needs about "
    ), line
    need = float(line.split("needs about ")[1].split()[0])
    have = float(line.split("this machine has ")[1].split()[0])
    assert need > have and need > 10_000 and line.endswith("use a smaller grid or fewer seeds")


def test_progress_is_shown_on_a_terminal_and_stdout_stays_clean() -> None:
    master, slave = pty.openpty()
    try:
        proc = subprocess.Popen(
            [
                sys.executable, "-m", "groundstation.cli", "sim", "sweep", "fig15",
                "--grid", "SIM_L=0.24:0.36:3", "--grid", "SIM_MB=4.9:9.1:2",
                "--duration", "0.1", "--json",
            ],
            stdout=subprocess.PIPE,
            stderr=slave,
            env={**_env(), "COLUMNS": "100", "TERM": "xterm"},
        )
        os.close(slave)
        out, _ = proc.communicate(timeout=600)
        seen = b""
        while True:
            try:
                chunk = os.read(master, 65536)
            except OSError:  # the terminal's other end closed
                break
            if not chunk:
                break
            seen += chunk
    finally:
        os.close(master)
    assert proc.returncode == 0
    assert json.loads(out)["robot_steps"] > 0  # stdout: the JSON alone
    text = seen.decode(errors="replace")
    assert "checking the grid" in text and "6 robots" in text and "100%" in text, text
