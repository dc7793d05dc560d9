"""`groundstation demo`: the whole of today's product in one run, checked by its outputs."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from groundstation.cli.main import app
from protocol.mcaplog import columns, read_log


def test_demo_runs_end_to_end(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    result = CliRunner().invoke(app, ["demo", "--out", str(out)])
    assert result.exit_code == 0, result.output
    for name in ("fig11", "fig14", "fig17"):
        info, records = read_log(out / f"{name}.mcap")
        assert info.info["scenario"] == name and not info.truncated
        assert (out / f"{name}.png").read_bytes()[:4] == b"\x89PNG"
    info, records = read_log(out / "recording.mcap")
    assert info.info["clock"] == "unix"
    # Every message came with its frame, and the parameters listed are the metadata.
    assert info.raw_frames == len(records)
    assert info.params["BAL_K1"] == pytest.approx(110.5)
    state = columns(records, "BALANCE_STATE")
    # The robot was sent to 0.5 m and recorded getting there.
    assert state["x"][-1] == pytest.approx(0.5, abs=0.05)
    values = [
        r.fields for r in records if r.name == "PARAM_VALUE" and r.fields["param_id"] == "KF_R"
    ]
    assert values and values[-1]["param_value"] == pytest.approx(0.2)
