"""`groundstation sim ...` through Typer's runner: listings, a scenario run, bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from groundstation.cli.main import app
from protocol.mcaplog import columns, read_log
from sim_robot.params import PARAM_SPECS
from sim_robot.scenarios import SCENARIOS

runner = CliRunner()


def test_params_lists_every_declared_parameter() -> None:
    result = runner.invoke(app, ["sim", "params", "--json"])
    assert result.exit_code == 0, result.output
    rows = json.loads(result.stdout)
    assert [r["name"] for r in rows] == [s.name for s in PARAM_SPECS]
    # Every row is the declaration's own (the paper's values are checked there, in
    # tests/sim_robot/test_params.py).
    for row, spec in zip(rows, PARAM_SPECS, strict=True):
        assert (row["default"], row["min"], row["max"], row["unit"], row["type"]) == (
            spec.default,
            spec.minimum,
            spec.maximum,
            spec.unit,
            spec.kind,
        ), spec.name
        assert row["description"] == spec.description
    for r in rows:
        assert r["description"] and r["min"] <= r["default"] <= r["max"]
    plain = runner.invoke(app, ["sim", "params"])
    assert "BAL_K1" in plain.stdout and "110.5" in plain.stdout


def test_scenarios_lists_the_papers_figures() -> None:
    result = runner.invoke(app, ["sim", "scenarios", "--json"])
    assert result.exit_code == 0
    assert set(json.loads(result.stdout)) >= {f"fig{n}" for n in range(11, 19)}
    assert set(json.loads(result.stdout)) == set(SCENARIOS)


def test_scenario_writes_log_figure_and_metrics(tmp_path: Path) -> None:
    out, png = tmp_path / "fig13.mcap", tmp_path / "fig13.png"
    result = runner.invoke(
        app,
        [
            "sim",
            "scenario",
            "fig13",
            "--duration",
            "2",
            "--out",
            str(out),
            "--plot",
            str(png),
            "--set",
            "KF_R=0.2",
            "--pitch-ref",
            "4",
            "--json",
        ],
    )
    assert result.exit_code == 0, result.output
    metrics = json.loads(result.stdout)
    assert metrics["scenario"] == "fig13" and metrics["fell"] is False
    info, records = read_log(out)
    assert not info.truncated
    assert info.params["KF_R"] == pytest.approx(0.2)
    assert info.info["scenario"] == "fig13"
    # The log says what was run: the scenario's settings with the overrides.
    assert info.info["setting.pitch_ref_deg"] == "4.0"
    assert info.info["setting.duration_s"] == "2.0"
    state = columns(records, "BALANCE_STATE")
    truth = columns(records, "BALANCE_TRUTH")
    rate = info.params["LOOP_RATE"]
    # The on-board log is at the full loop rate, ticks evenly spaced.
    assert len(state["time_usec"]) == len(truth["time_usec"]) >= int(2 * rate)
    assert set(np.diff(state["time_usec"]).tolist()) == {round(1e6 / rate)}
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_same_seed_same_log(tmp_path: Path) -> None:
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    for path in (a, b):
        r = runner.invoke(
            app, ["sim", "scenario", "fig16", "--duration", "1", "--seed", "7", "--out", str(path)]
        )
        assert r.exit_code == 0, r.output
    ra, rb = read_log(a)[1], read_log(b)[1]
    assert [x.fields for x in ra] == [x.fields for x in rb]


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["sim", "scenario", "fig99"], "fig11"),
        (["sim", "scenario", "fig11", "--set", "NOPE=1"], "NOPE"),
        (["sim", "scenario", "fig11", "--set", "BAL_K1=-5"], "BAL_K1"),
        (["sim", "scenario", "fig11", "--set", "BAL_K1=nan"], "BAL_K1"),
        (["sim", "scenario", "fig11", "--set", "BAL_K1"], "NAME=VALUE"),
        (["sim", "scenario", "fig11", "--set", "LOOP_RATE=5000"], "100"),
        (["sim", "scenario", "fig11", "--plot", "fig.notanimage"], ".png"),
    ],
)
def test_bad_input_is_one_clear_line(args: list[str], needle: str) -> None:
    result = runner.invoke(app, args)
    assert result.exit_code == 1
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("groundstation: error:") and needle in lines[0]
    assert "Traceback" not in result.output


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["sim", "scenario", "fig11", "--actuators", "bogus"], "--actuators"),
        (["sim", "scenario", "fig11", "--seed", "-1"], "--seed"),
        (["sim", "scenario"], "name"),
        (["sim", "scenario", "fig11", "--out", "/nonexistent-dir/x.mcap"], "/nonexistent-dir"),
        (["nonsense-command"], "nonsense-command"),
    ],
)
def test_console_script_usage_errors_are_one_line(args: list[str], needle: str) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "groundstation.cli", *args],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode != 0
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0], proc.stderr
    assert lines[0].startswith("groundstation: error:")
