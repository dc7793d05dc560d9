"""`groundstation log ...` through Typer's runner (and once as a process): every command
on real logs, and the bad input each must refuse with one line and nothing written."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest
from typer.testing import CliRunner

from analysis.load import load_log
from analysis.refilter import SCHEMA_NAME
from groundstation.cli.main import app

runner = CliRunner()


def _ok(args: list[str]) -> str:
    result = runner.invoke(app, ["log", *args])
    assert result.exit_code == 0, result.output
    return result.stdout


def _refused(args: list[str], match: str, code: int | None = None) -> None:
    result = runner.invoke(app, ["log", *args])
    assert result.exit_code != 0, result.output
    assert code is None or result.exit_code == code, (result.exit_code, result.output)
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and match in lines[0], result.stderr
    assert "Traceback" not in result.output


def test_info_and_summary(scenario_log) -> None:
    text = _ok(["info", str(scenario_log)])
    assert "/mavlink/BALANCE_STATE" in text and "1 segment, 0 gaps" in text
    data = json.loads(_ok(["info", str(scenario_log), "--json"]))
    assert data["balance_state"]["gaps"] == 0 and data["params"]["KF_R"] == 0.15
    s = json.loads(_ok(["summary", str(scenario_log), "--json"]))
    assert s["run"]["fell"] is False and len(s["position_steps"]) == 1
    assert "position step" in _ok(["summary", str(scenario_log)])


def test_refilter_writes_log_and_figure(recording, tmp_path) -> None:
    out, png = tmp_path / "r.mcap", tmp_path / "r.png"
    data = json.loads(
        _ok(
            [
                "refilter",
                str(recording.path),
                "--r",
                "0.3",
                "--out",
                str(out),
                "--plot",
                str(png),
                "--json",
            ]
        )
    )
    assert data["replay_exact"] and data["refiltered"]["KF_R"] == 0.3
    assert png.read_bytes()[:4] == b"\x89PNG"
    assert len(load_log(out).tables[SCHEMA_NAME]) == data["samples"]
    assert "exact" in _ok(["refilter", str(recording.path)])


def test_tune_prints_the_card_and_writes_parm_and_figure(scenario_log, tmp_path) -> None:
    parm, png = tmp_path / "t.parm", tmp_path / "t.png"
    text = _ok(["tune", str(scenario_log), "--parm", str(parm), "--plot", str(png)])
    assert "mean NIS" in text and "groundstation param set KF_R" in text
    assert png.read_bytes()[:4] == b"\x89PNG"
    values = dict(
        line.split() for line in parm.read_text().splitlines() if not line.startswith("#")
    )
    assert set(values) == {"KF_Q_ANGLE", "KF_Q_BIAS", "KF_R"}
    data = json.loads(_ok(["tune", str(scenario_log), "--method", "als", "--json"]))
    assert data["method"] == "als" and data["nis"]["samples"] > 1000


def test_compare_plot_export(scenario_log, recording, tmp_path) -> None:
    png = tmp_path / "c.png"
    text = _ok(["compare", str(scenario_log), str(recording.path), "--plot", str(png)])
    assert "fig17" in text and png.exists()
    fig = tmp_path / "p.png"
    _ok(["plot", str(scenario_log), "--out", str(fig)])
    assert fig.read_bytes()[:4] == b"\x89PNG"
    _ok(["export", str(scenario_log), "--format", "parquet", "--out", str(tmp_path / "x")])
    assert (tmp_path / "x" / "BALANCE_STATE.parquet").exists()


def test_recover_and_import(scenario_log, tmp_path) -> None:
    data = scenario_log.read_bytes()
    crashed = tmp_path / "crashed.mcap"
    crashed.write_bytes(data[: len(data) // 2])
    text = _ok(["recover", str(crashed), "--out", str(tmp_path / "fixed.mcap")])
    assert "crashed" in text
    assert not load_log(tmp_path / "fixed.mcap").truncated


def test_folder_summary_and_tune_default_to_local_workers(scenario_log, tmp_path) -> None:
    fleet = tmp_path / "fleet"
    fleet.mkdir()
    for k in range(2):
        shutil.copy(scenario_log, fleet / f"run{k}.mcap")
    text = _ok(["summary", str(fleet), "--workers", "2"])
    assert "2 logs" in text and (fleet / "summary.parquet").exists()
    rows = json.loads(_ok(["tune", str(fleet), "--method", "als", "--workers", "1", "--json"]))
    assert len(rows) == 2 and rows[0]["KF_R"] == pytest.approx(rows[1]["KF_R"])


def test_bad_input(scenario_log, tmp_path) -> None:
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"garbage" * 100)
    _refused(["info", str(junk)], "not an MCAP file", 2)
    _refused(["refilter", str(tmp_path / "none.mcap")], "no such file", 2)
    out = tmp_path / "out.mcap"
    _refused(
        ["refilter", str(scenario_log), "--r", "-1", "--out", str(out)],
        "must be a finite number > 0",
    )
    # Not a number at all: refused as it is parsed, a usage error.
    nan = runner.invoke(app, ["log", "refilter", str(scenario_log), "--q-angle", "nan"])
    assert nan.exit_code == 2 and "not a finite number" in nan.stderr, nan.output
    assert not out.exists()
    truth_only = tmp_path / "truth.mcap"
    from protocol.log import LogWriter

    with LogWriter(truth_only, source="test") as w:
        w.write_fields("BALANCE_TRUTH", {"time_usec": 0, "theta": 0.0}, 0)
    _refused(["tune", str(truth_only)], "no BALANCE_STATE messages")
    empty = tmp_path / "empty"
    empty.mkdir()
    _refused(["summary", str(empty)], "no .mcap logs", 2)
    _refused(
        ["summary", str(tmp_path), "--scheduler", "tcp://127.0.0.1:1"],
        "cannot reach the Dask scheduler",
        3,
    )
    _refused(["summary", str(tmp_path), "--scheduler", "tcp://[::1"], "tcp://HOST:PORT", 2)
    _refused(["plot", str(scenario_log), "--out", str(tmp_path / "x.jpg")], "use one of")
    _refused(
        ["refilter", str(scenario_log), "--out", str(tmp_path / "no" / "dir.mcap")], "no folder"
    )
    leftovers = [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]
    assert leftovers == []


def test_log_help_as_a_process() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "groundstation.cli", "log", "--help"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0
    for cmd in (
        "info",
        "summary",
        "refilter",
        "tune",
        "compare",
        "plot",
        "export",
        "import-tlog",
        "recover",
    ):
        assert cmd in done.stdout


def test_a_truncated_log_is_summarised_and_said_to_be(scenario_log, tmp_path) -> None:
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(scenario_log.read_bytes()[: scenario_log.stat().st_size // 2])
    assert "TRUNCATED" in _ok(["summary", str(cut)])
    assert "TRUNCATED" not in _ok(["summary", str(scenario_log)])
