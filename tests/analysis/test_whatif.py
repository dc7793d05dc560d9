"""`log whatif` replays a logged session through the identified plant: with the logged
gains it reproduces the log (against the log itself), with new ones it runs differently,
and a bad .parm is one line."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from analysis.load import load_log
from analysis.whatif import GOAL_PITCH_DEG, GOAL_POSITION_M, whatif
from analysis.whatif.replay import params_with, replay, session_inputs
from groundstation.cli.main import app

runner = CliRunner()


@pytest.fixture(scope="module")
def ident_parm(scenario_log: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    parm = tmp_path_factory.mktemp("whatif") / "ident.parm"
    args = ["log", "identify", str(scenario_log), "--fix", "SIM_MB=7", "--parm", str(parm)]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    return parm


def test_the_replay_on_the_logged_plant_follows_the_log(scenario_log: Path) -> None:
    log = load_log(scenario_log)
    params = params_with(log.params)
    tel = replay(session_inputs(log.telemetry(), params), params, seed=99)
    a, b = log.telemetry()["BALANCE_STATE"], tel["BALANCE_STATE"]
    assert len(b["pitch"]) == len(a["pitch"])
    on = (np.asarray(a["flags"]) & 1) != 0
    # Other noise than the log's: still within the reproduction goals.
    assert np.degrees(np.sqrt(np.mean((a["pitch"] - b["pitch"])[on] ** 2))) < GOAL_PITCH_DEG
    assert np.sqrt(np.mean((a["x"] - b["x"])[on] ** 2)) < GOAL_POSITION_M
    # The reference is the log's: the move ends where the logged one did.
    assert b["x_ref"][-1] == pytest.approx(a["x_ref"][-1], abs=1e-6)
    assert np.array_equal(b["mode"][~on], a["mode"][~on])


def test_whatif_reproduces_then_changes(scenario_log: Path, ident_parm: Path, tmp_path: Path):
    png = tmp_path / "w.png"
    args = ["log", "whatif", str(scenario_log), "--params", str(ident_parm)]
    args += ["--set", "BAL_K1=60", "--out", str(tmp_path), "--plot", str(png), "--json"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    rep = data["reproduction"]
    assert rep["reproduces"] and rep["rms_pitch_deg"] < 0.3 and rep["rms_position_m"] < 0.02
    assert data["changes"]["BAL_K1"] == 60.0
    log_row, same, new = data["runs"]
    # A settling time is a band crossing: a plant a little off moves it by a few ticks.
    assert same["position_settling_s"] == pytest.approx(log_row["position_settling_s"], abs=0.3)
    assert new["max_abs_pitch_deg"] != pytest.approx(same["max_abs_pitch_deg"], rel=1e-3)
    for p in data["written"]:
        assert Path(p).stat().st_size > 0
    text = runner.invoke(app, args[:-1]).stdout  # the table, as `log compare` prints it
    assert "replay, logged gains" in text and "reproduces the log" in text


def test_whatif_with_other_noise_still_reproduces(scenario_log: Path, ident_parm: Path, tmp_path):
    from groundstation.cli.log_identify import read_parm_values

    w = whatif(scenario_log, read_parm_values(ident_parm), {}, out_dir=tmp_path, seed=4321)
    assert w.reproduces, (w.rms_pitch_deg, w.rms_position_m)


def test_a_parm_with_names_the_plant_lacks_is_one_line(scenario_log: Path, tmp_path: Path):
    bad = tmp_path / "bad.parm"
    bad.write_text("SIM_MB 7\nSIM_WHEELS 3\n")
    result = runner.invoke(app, ["log", "whatif", str(scenario_log), "--params", str(bad)])
    assert result.exit_code == 2, result.output
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "SIM_WHEELS" in lines[0]
    result = runner.invoke(
        app, ["log", "whatif", str(scenario_log), "--params", str(bad), "--set", "BAL_K1=x"]
    )
    assert result.exit_code == 2 and "--set" in result.stderr


def _late_log(source: Path, path: Path, rows: slice) -> Path:
    """The log at ``source`` with only ``rows`` of its state and sensors (a recording
    joined late, a part of a download)."""
    from protocol.log import LogWriter

    log = load_log(source)
    with LogWriter(path, source="sim_robot", clock="boot", params=log.params) as w:
        w.write_columns(
            {
                m: {k: v[rows] for k, v in log.table(m).columns.items()}
                for m in ("BALANCE_STATE", "BALANCE_SENSORS")
            }
        )
    return path


def test_a_log_that_starts_mid_move_is_replayed_from_its_first_row(
    scenario_log: Path, tmp_path: Path
) -> None:
    """fig17 from 2 s on (mid-move, at 0.3 m/s): the replay joins at the log's first row
    from its estimate there and reproduces the rest as a replay from boot does."""
    path = _late_log(scenario_log, tmp_path / "late.mcap", slice(400, None))
    log = load_log(path)
    params = params_with(log.params)
    inputs = session_inputs(log.telemetry(), params)
    assert inputs.first_row == 0 and inputs.start is not None and inputs.start.tick == 400
    assert inputs.v_ref_m_s[0] == pytest.approx(0.3, abs=0.01)  # the move was under way
    w = whatif(path, {}, {"BAL_K1": 80.0}, out_dir=tmp_path, seed=3)
    assert w.from_s == pytest.approx(2.0)
    assert w.reproduces, (w.rms_pitch_deg, w.rms_position_m)
    assert w.rms_pitch_deg < 0.15 and w.rms_position_m < 0.01
    replayed = load_log(w.written[0]).table("BALANCE_STATE").columns
    assert int(replayed["time_usec"][0]) == int(log.table("BALANCE_STATE").columns["time_usec"][0])
    parm = tmp_path / "p.parm"
    parm.write_text("SIM_MB 7\n")
    out = tmp_path / "replays"
    result = runner.invoke(
        app, ["log", "whatif", str(path), "--params", str(parm), "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    assert "starts mid-session: replayed from 2.00 s" in result.stdout
    assert "reproduces the log" in result.stdout


def test_a_log_with_a_gap_is_replayed_after_it(scenario_log: Path, tmp_path: Path) -> None:
    log = load_log(scenario_log)
    n = len(log.table("BALANCE_STATE").columns["time_usec"])
    keep = np.r_[0:300, 700:n]
    path = _late_log(scenario_log, tmp_path / "gap.mcap", keep)  # type: ignore[arg-type]
    inputs = session_inputs(load_log(path).telemetry(), params_with(log.params))
    assert inputs.start is not None and inputs.start.tick == 700 and inputs.first_row == 300
    w = whatif(path, {}, {}, out_dir=tmp_path, seed=3)
    assert w.reproduces and w.from_s == pytest.approx(3.5), (w.rms_pitch_deg, w.rms_position_m)


def test_a_log_that_never_balances_after_its_start_is_refused(
    scenario_log: Path, tmp_path: Path
) -> None:
    """The start-up hold alone, joined late: nothing a replay can start from; one line,
    exit 1."""
    path = _late_log(scenario_log, tmp_path / "hold.mcap", slice(20, 150))
    parm = tmp_path / "p.parm"
    parm.write_text("SIM_MB 7\n")
    result = runner.invoke(app, ["log", "whatif", str(path), "--params", str(parm)])
    assert result.exit_code == 1, result.output
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "never balances under a reference" in lines[0]


def test_a_chirp_session_is_replayed_with_its_chirp(tmp_path: Path) -> None:
    from sim_robot.onboard_log import write_scenario_log
    from sim_robot.scenarios import run_scenario

    chirp = {"SID_T_REC": 6.0, "SID_T_FADE_IN": 1.0, "SID_T_FADE_OUT": 1.0}
    path = tmp_path / "sysid.mcap"
    write_scenario_log(path, run_scenario("sysid", overrides=chirp, seed=3))
    log = load_log(path)
    params = params_with(log.params)
    inputs = session_inputs(log.telemetry(), params)
    assert len(inputs.sysid_at) == 1
    w = whatif(path, {}, {}, out_dir=tmp_path, seed=8)
    assert w.reproduces, (w.rms_pitch_deg, w.rms_position_m)
    replayed = load_log(w.written[0]).telemetry()["BALANCE_STATE"]
    modes = log.telemetry()["BALANCE_STATE"]["mode"]
    # The replay ran the chirp itself, over the same ticks as the log.
    assert np.array_equal(np.asarray(replayed["mode"]) == 8, np.asarray(modes) == 8)


def test_whatif_in_rerun_saves_the_overlay(scenario_log: Path, ident_parm: Path, tmp_path):
    rrd = tmp_path / "w.rrd"
    args = ["log", "whatif", str(scenario_log), "--params", str(ident_parm), "--out", str(tmp_path)]
    result = runner.invoke(app, [*args, "--rerun", f"save={rrd}"])
    assert result.exit_code == 0, result.output
    assert rrd.stat().st_size > 0
