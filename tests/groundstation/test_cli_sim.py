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
from protocol.log import log_records, read_log
from sim_robot.params import PARAM_SPECS
from sim_robot.scenarios import SCENARIOS

runner = CliRunner()


def test_params_lists_every_declared_parameter() -> None:
    result = runner.invoke(app, ["sim", "params", "--json"])
    assert result.exit_code == 0, result.output
    rows = json.loads(result.stdout)
    assert [r["name"] for r in rows] == [s.name for s in PARAM_SPECS]
    # Every row is the declaration's own (the paper's values are checked there, in
    # tests/protocol/robot/test_params.py and tests/sim_robot/test_params.py).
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
    info = read_log(out)
    assert not info.truncated
    assert info.params["KF_R"] == pytest.approx(0.2)
    assert info.info["scenario"] == "fig13"
    # The log says what was run: the scenario's settings with the overrides.
    assert info.info["setting.pitch_ref_deg"] == "4.0"
    assert info.info["setting.duration_s"] == "2.0"
    state = info.tables["BALANCE_STATE"].columns
    truth = info.tables["BALANCE_TRUTH"].columns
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
    ra, rb = log_records(read_log(a)), log_records(read_log(b))
    assert [x.fields for x in ra] == [x.fields for x in rb]


@pytest.mark.parametrize(
    ("args", "needle", "code"),
    [
        (["sim", "scenario", "fig99"], "fig11", 1),
        (["sim", "scenario", "fig11", "--set", "NOPE=1"], "NOPE", 1),
        (["sim", "scenario", "fig11", "--set", "BAL_K1=-5"], "BAL_K1", 1),
        (["sim", "scenario", "fig11", "--set", "BAL_K1=nan"], "BAL_K1", 2),  # not a number
        (["sim", "scenario", "fig11", "--set", "BAL_K1"], "NAME=VALUE", 2),  # malformed
        (["sim", "scenario", "fig11", "--set", "LOOP_RATE=5000"], "100", 1),
        # An output it cannot write is a usage error, as for every command.
        (["sim", "scenario", "fig11", "--plot", "fig.notanimage"], ".png", 2),
    ],
)
def test_bad_input_is_one_clear_line(args: list[str], needle: str, code: int) -> None:
    result = runner.invoke(app, args)
    assert result.exit_code == code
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
        (["sim", "sweep", "fig15", "--grid", "SIM_L=0.3:0.4:2", "--seeds", "0"], "--seeds"),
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


# ------------------------------------------------------------------ what a run says it was
def test_scenario_json_says_what_was_run_overrides_included() -> None:
    # The example: drawn as "theta0 = 25 deg (ideal actuators, no noise)" before.
    result = runner.invoke(
        app,
        [
            "sim", "scenario", "fig12", "--actuators", "realistic", "--theta0", "30",
            "--set", "SIM_L=0.33", "--set", "SIM_NOISE=1", "--seed", "2", "--duration", "2",
            "--json",
        ],
    )
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    assert doc["description"] == (
        "hold position, from theta0 = 30 deg; DC motors, sensor noise, seed 2, 2 s; SIM_L=0.33"
    )
    assert doc["settings"]["theta0_deg"] == 30.0 and doc["settings"]["actuators"] == "realistic"
    assert doc["overrides"] == {"SIM_L": 0.33}
    assert doc["seed"] == 2 and doc["fell"] is False
    plain = runner.invoke(app, ["sim", "scenario", "fig13", "--duration", "1", "--pitch-ref", "3"])
    assert plain.stdout.splitlines()[0] == (
        "fig13: theta_ref = 3 deg, position loop off; ideal actuators, no noise, 1 s"
    )


# ------------------------------------------------------------------ sim sweep
def _scenario_json(*args: str) -> dict:
    result = runner.invoke(app, ["sim", "scenario", *args, "--json"])
    assert result.exit_code == 0, result.output
    doc: dict = json.loads(result.stdout)
    return doc


def test_sweep_cells_are_the_scenario_runs_of_the_same_cells() -> None:
    result = runner.invoke(
        app,
        [
            "sim", "sweep", "fig15", "--grid", "SIM_L=0.24:0.36:2", "--grid",
            "MOT_VSUP=12:24:2", "--set", "KF_R=0.2", "--duration", "4", "--seed", "1", "--json",
        ],
    )
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    assert doc["overrides"] == {"KF_R": 0.2} and doc["seeds"] == [1]
    assert [a["name"] for a in doc["axes"]] == ["SIM_L", "MOT_VSUP"]
    assert "grid SIM_L 0.24 .. 0.36 (2) x MOT_VSUP 12 .. 24 (2)" in doc["description"]
    assert len(doc["cells"]) == 4
    for cell in doc["cells"]:
        single = _scenario_json(
            "fig15", "--duration", "4", "--seed", "1", "--set", "KF_R=0.2",
            "--set", f"SIM_L={cell['SIM_L']!r}", "--set", f"MOT_VSUP={cell['MOT_VSUP']!r}",
        )
        for key in (
            "fell", "pitch_settling_s", "position_settling_s", "max_abs_pitch_deg",
            "max_abs_position_error_m", "final_position_error_m", "position_overshoot_m",
        ):
            if isinstance(single[key], float):
                assert cell[key] == pytest.approx(single[key], rel=1e-12), (cell, key)
            else:
                assert cell[key] == single[key], (cell, key)


def test_sweep_prints_its_map_and_draws_it(tmp_path: Path) -> None:
    png = tmp_path / "map.png"
    result = runner.invoke(
        app,
        [
            "sim", "sweep", "fig12", "--grid", "theta0=10:40:3", "--grid", "POS_MODE=1:2:2",
            "--actuators", "realistic", "--duration", "6", "--plot", str(png),
        ],
    )
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    assert lines[0].startswith("fig12: hold position, theta0 swept; DC motors, no noise, 6 s")
    assert lines[1] == "pitch_settling_s [s], POS_MODE down, theta0 across"
    rows = {float(ln.split()[0]): ln.split()[1:] for ln in lines[3:5]}
    assert rows[1.0][-1] == "FELL" and rows[2.0][-1] == "FELL"  # 40 deg: beyond the motors
    assert rows[2.0][0] != "FELL"
    assert lines[5].startswith("6 cells x 1 seed(s), 2 fell;")
    from PIL import Image

    with Image.open(png) as image:
        assert image.format == "PNG" and image.size[0] > 600
        title = image.text["Title"]
    assert title.startswith("fig12 sweep: hold position, theta0 swept; DC motors")
    assert "grid theta0 10 .. 40 (3) x POS_MODE 1 .. 2 (2)" in title


def test_sweep_offers_every_figure_a_cell_has() -> None:
    from groundstation.cli.sim import SweepFigure
    from sim_robot.scenario_batch import FIGURES

    assert sorted(f.value for f in SweepFigure) == sorted(FIGURES)


@pytest.mark.parametrize(
    ("args", "needle", "code"),
    [
        (["--grid", "NOPE=1:2:3", "--grid", "SIM_L=0.3:0.4:2"], "unknown parameter 'NOPE'", 1),
        (["--grid", "POS_KP=0:2000:3", "--grid", "SIM_L=0.3:0.4:2"], "outside POS_KP's range", 1),
        (["--grid", "SIM_L=0.3:0.4:0", "--grid", "SIM_MB=5:9:2"], "an empty axis", 2),  # malformed
        (["--grid", "SIM_L=0.3:0.4:2"], "a sweep takes two --grid axes, not 1", 1),
        ([], "a sweep takes two --grid axes, not 0", 1),
        (
            # Terabytes of figures alone: beyond any machine, refused before anything runs.
            ["--grid", "SIM_L=0.2:0.4:10000", "--grid", "SIM_MB=4:10:10000", "--seeds", "1000"],
            "GiB of memory",
            2,
        ),
        (["--grid", "SIM_L=0.3:0.4:2", "--grid", "SIM_MB=5:9:2", "--plot", "m.jpg"], ".png", 2),
    ],
)
def test_sweep_bad_input_is_one_clear_line(args: list[str], needle: str, code: int) -> None:
    result = runner.invoke(app, ["sim", "sweep", "fig15", *args])
    assert result.exit_code == code
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("groundstation: error:") and needle in lines[0]
    assert "Traceback" not in result.output


def test_output_cut_short_by_its_reader_ends_quietly() -> None:
    # `groundstation sim params | head -1`: the pipe closes after the first line.
    proc = subprocess.Popen(
        [sys.executable, "-m", "groundstation.cli", "sim", "params"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        bufsize=0,
    )
    assert proc.stdout is not None and proc.stderr is not None
    first = proc.stdout.readline()
    proc.stdout.close()
    err = proc.stderr.read()
    assert proc.wait(timeout=60) == 0, err
    assert first.startswith(b"NAME") and err == b""
