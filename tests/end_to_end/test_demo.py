"""`groundstation demo`: the scripted session end to end, checked by the files it leaves."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from typer.testing import CliRunner

from groundstation.cli.main import app
from protocol import messages as m
from protocol.log import log_records, read_log


def test_demo_runs_the_scripted_session_and_records_it(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    result = CliRunner().invoke(app, ["demo", "--out", str(out)])
    assert result.exit_code == 0, result.output
    for name in ("fig11", "fig14", "fig17"):
        info = read_log(out / f"{name}.mcap")
        assert info.info["scenario"] == name and not info.truncated
        assert (out / f"{name}.png").read_bytes()[:4] == b"\x89PNG"
        assert str(out / f"{name}.mcap") in result.output

    info = read_log(out / "recording.mcap")
    records = log_records(info)
    assert info.info["clock"] == "unix" and not info.truncated
    # Every message came with its frame, and the parameters listed are the metadata.
    assert info.raw_frames == len(records)
    assert info.params["BAL_K1"] == pytest.approx(110.5)
    state = info.tables["BALANCE_STATE"].columns
    modes = state["mode"].tolist()
    # The session in order: start-up, balance, drive, goto, and motors off at the end.
    first = {mode: modes.index(mode) for mode in set(modes)}
    assert first[m.BalanceMode.STARTUP] < first[m.BalanceMode.DRIVE] < first[m.BalanceMode.GOTO]
    assert modes[-1] in (m.BalanceMode.IDLE, m.BalanceMode.FALLEN)
    # Where goto 0.8 left it, facing 90 deg left, before the stop.
    held = max(i for i, mode in enumerate(modes) if mode == m.BalanceMode.BALANCE)
    assert state["x"][held] == pytest.approx(0.8, abs=0.04)
    assert math.degrees(state["yaw"][held]) == pytest.approx(90.0, abs=3.0)
    values = [
        r.fields for r in records if r.name == "PARAM_VALUE" and r.fields["param_id"] == "KF_R"
    ]
    assert values and values[-1]["param_value"] == pytest.approx(0.2)
    # The session streamed to Rerun beside it (spawn without a display saves): what the
    # recorder kept, but for the last rows the robot sent while the two consumers of the
    # record process were being stopped one after the other (a few ms at 200 Hz).
    from groundstation.rerun import entities as e
    from groundstation.rerun.readback import summarize

    rrd = out / "recording.rrd"
    assert f"rerun: saving to {rrd}" in result.output
    assert abs(summarize(rrd).rows[e.PITCH.path] - len(state["x"])) <= 20
    # The robot's own log of the same session, finished when sim serve was stopped.
    onboard = read_log(out / "onboard.mcap")
    assert not onboard.truncated and onboard.info["clock"] == "boot"
    assert len(onboard.tables["BALANCE_STATE"].columns["x"]) > len(state["x"])
