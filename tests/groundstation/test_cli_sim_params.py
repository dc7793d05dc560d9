"""`sim scenario --params FILE` and `sim serve --params FILE`: the plant of a .parm, and
`sim scenario sysid` with its log and figure, through Typer's runner.

Checked against the same runs given as --set (a second way to the same table), and
the log read back.
"""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from groundstation.cli.main import app
from protocol.log import read_log

runner = CliRunner()

PLANT = "SIM_MB 8.75\nSIM_L,0.375\n# identified\nSIM_JB 0.12\nSIM_FRIC_V 0.02\nMDL_MB 7.5\n"


def _metrics(*args: str) -> dict[str, object]:
    result = runner.invoke(app, ["sim", "scenario", "fig17", "--duration", "4", "--json", *args])
    assert result.exit_code == 0, result.output
    out: dict[str, object] = json.loads(result.stdout)
    return out


def test_a_parm_runs_the_plant_it_gives(tmp_path: Path) -> None:
    parm = tmp_path / "ident.parm"
    parm.write_text(PLANT)
    given = _metrics("--params", str(parm))
    same = _metrics(
        *("--set", "SIM_MB=8.75", "--set", "SIM_L=0.375", "--set", "SIM_JB=0.12"),
        *("--set", "SIM_FRIC_V=0.02", "--set", "MDL_MB=7.5"),
    )
    assert given == same
    assert given["overrides"] == {
        "MDL_MB": 7.5, "SIM_MB": 8.75, "SIM_L": 0.375, "SIM_JB": 0.12, "SIM_FRIC_V": 0.02
    }
    assert given["max_abs_pitch_deg"] != _metrics()["max_abs_pitch_deg"]
    # --set wins over the file.
    assert _metrics("--params", str(parm), "--set", "SIM_MB=7")["overrides"] == {
        "MDL_MB": 7.5, "SIM_L": 0.375, "SIM_JB": 0.12, "SIM_FRIC_V": 0.02
    }


def test_a_parm_with_a_name_the_plant_lacks_is_refused_in_one_line(tmp_path: Path) -> None:
    parm = tmp_path / "bad.parm"
    parm.write_text("SIM_MB 8\nSIM_WHEEL_SLIP 0.1\n")
    for command in (["scenario", "fig11"], ["serve", "--duration", "1"]):
        result = runner.invoke(app, ["sim", *command, "--params", str(parm)])
        assert result.exit_code == 2, result.output
        lines = result.stderr.strip().splitlines()
        assert lines == [
            f"groundstation: error: {parm}:2: SIM_WHEEL_SLIP: the simulated robot has no such"
            " parameter (`sim params` lists them)"
        ]
    missing = runner.invoke(app, ["sim", "scenario", "fig11", "--params", str(tmp_path / "no")])
    assert missing.exit_code == 2 and "no such file" in missing.stderr
    out_of_range = tmp_path / "range.parm"
    out_of_range.write_text("SIM_MB 9000\n")
    bad = runner.invoke(app, ["sim", "scenario", "fig11", "--params", str(out_of_range)])
    assert bad.exit_code == 2 and "Traceback" not in bad.output
    assert bad.stderr.strip() == (
        f"groundstation: error: {out_of_range}:1: SIM_MB: 9000 is outside the range 0.1 .. 500 kg"
    )


def test_sysid_scenario_writes_its_log_and_figure(tmp_path: Path) -> None:
    out, png = tmp_path / "sysid.mcap", tmp_path / "sysid.png"
    args = ["--set", "SID_T_REC=5", "--out", str(out), "--plot", str(png), "--json"]
    result = runner.invoke(app, ["sim", "scenario", "sysid", *args])
    assert result.exit_code == 0, result.output
    metrics = json.loads(result.stdout)
    assert metrics["description"].startswith("pitch chirp 2 deg, 0.2 .. 8 Hz over 5 s")
    assert metrics["duration_s"] == 10.0 and not metrics["fell"]
    log = read_log(out, ("BALANCE_SYSID",))
    assert len(log.table("BALANCE_SYSID")) == 9 * 200
    assert log.params["SID_T_REC"] == 5.0
    assert png.stat().st_size > 10_000
