"""`sim tune-controller` on an identified box: its gains against the current ones, held
in `sim sweep` over the box; a parameter left unpinned stops it; the simulations of a
sweep and of the tuning agree on Dask and here."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from analysis.identify.report import Box
from analysis.retune import plant_box, tune_controller
from analysis.simulations import CellRunner
from groundstation.cli.main import app
from sim_robot.scenario_batch import Cell, run_cells
from sim_robot.scenarios import get_scenario, scenario_params

runner = CliRunner()
HEAVY = {"SIM_MB": 8.75, "SIM_L": 0.375}


@pytest.fixture(scope="module")
def cluster():
    from distributed import LocalCluster

    # The dashboard on a port of the system's choosing: 8787 may be another worker's.
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address="127.0.0.1:0"
    ) as c:
        yield c


@pytest.fixture()
def box_parm(tmp_path: Path) -> Path:
    p = tmp_path / "heavy.parm"
    p.write_text(
        "# log identify heavy.mcap\nSIM_MB 8.75\nSIM_L 0.375\n"
        "# box SIM_MB 8.6 8.9\n# box SIM_L 0.37 0.38\n"
    )
    return p


def test_the_box_has_every_corner_and_stops_on_what_is_unpinned() -> None:
    centre, corners = plant_box(HEAVY, Box({"SIM_MB": (8.6, 8.9), "SIM_L": (0.37, 0.38)}, {}), {})
    assert centre == HEAVY and len(corners) == 4
    assert {(c["SIM_MB"], c["SIM_L"]) for c in corners} == {
        (8.6, 0.37), (8.6, 0.38), (8.9, 0.37), (8.9, 0.38)
    }  # fmt: skip
    from analysis.errors import MissingDataError

    unpinned = Box({"SIM_L": (0.37, 0.38)}, {"SIM_MB": (6.0, 11.0)})
    with pytest.raises(MissingDataError, match="could not pin down SIM_MB"):
        plant_box(HEAVY, unpinned, {})
    _, corners = plant_box(HEAVY, unpinned, {"SIM_MB": 8.75})
    assert [c["SIM_MB"] for c in corners] == [8.75, 8.75]


def test_tuned_gains_beat_the_current_ones_and_hold_in_a_sweep(box_parm, tmp_path) -> None:
    out = tmp_path / "gains.parm"
    args = ["sim", "tune-controller", "--params", str(box_parm), "--parm", str(out)]
    result = runner.invoke(app, [*args, "--generations", "2", "--population", "6", "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    cur, new = data["current"], data["tuned"]
    assert new["fell_corners"] == 0 and new["score_s"] <= cur["score_s"]
    assert len(data["corners"]) == 4 and data["simulations"] == 5 * (1 + 2 * 6)
    gains = [ln.split() for ln in out.read_text().splitlines() if not ln.startswith("#")]
    assert {g[0] for g in gains} == set(new["gains"])
    sets = [f"--set={n}={v}" for n, v in gains]  # the model as the tuning had it: the paper's
    sweep = runner.invoke(
        app,
        ["sim", "sweep", "fig17", "--grid", "SIM_MB=8.6:8.9:2", "--grid", "SIM_L=0.37:0.38:2",
         *sets, "--json"],
    )  # fmt: skip
    assert sweep.exit_code == 0, sweep.output
    cells = json.loads(sweep.stdout)["cells"]
    assert len(cells) == 4 and not any(c["fell"] for c in cells)
    worst = max(c["position_settling_s"] for c in cells)
    assert worst == pytest.approx(new["worst_position_settling_s"], abs=0.05)


def test_an_unpinned_parameter_without_fix_stops_with_one_line(tmp_path: Path) -> None:
    p = tmp_path / "quiet.parm"
    p.write_text("SIM_L 0.3\n# box SIM_L 0.29 0.31\n# unpinned SIM_MB 5.9 7.2\n")
    result = runner.invoke(app, ["sim", "tune-controller", "--params", str(p)])
    assert result.exit_code == 2, result.output
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "could not pin down SIM_MB" in lines[0] and "--fix" in lines[0]
    p.write_text("SIM_L 0.3\nSIM_BOGUS 1\n")
    result = runner.invoke(app, ["sim", "tune-controller", "--params", str(p)])
    assert result.exit_code == 2 and "SIM_BOGUS" in result.stderr


def test_cells_on_dask_give_the_figures_they_give_here(cluster) -> None:
    settings = get_scenario("fig11").settings
    from dataclasses import replace

    settings = replace(settings, duration_s=1.5)
    cells = [
        Cell(scenario_params(settings, {"BAL_K1": k}), settings, 0) for k in (60.0, 110.5, 200.0)
    ] * 6
    here = run_cells(cells)
    with CellRunner(scheduler=cluster.scheduler_address) as r:
        there = r.run(cells)
    assert there.robot_steps == here.robot_steps
    for name in ("fell", "pitch_settling_s", "max_abs_pitch_deg"):
        a, b = getattr(here, name), getattr(there, name)
        assert list(a) == pytest.approx(list(b), nan_ok=True)


def test_sweep_on_a_scheduler_equals_the_sweep_here(cluster) -> None:
    args = ["sim", "sweep", "fig11", "--grid", "BAL_K1=60:200:2", "--grid", "theta0=2:8:2"]
    args += ["--duration", "1.5", "--json"]
    here = runner.invoke(app, args)
    there = runner.invoke(app, [*args, "--scheduler", cluster.scheduler_address])
    assert here.exit_code == 0 and there.exit_code == 0, there.output
    assert json.loads(here.stdout)["cells"] == json.loads(there.stdout)["cells"]
    bad = runner.invoke(app, [*args, "--scheduler", "nowhere:1"])
    assert bad.exit_code == 2 and "tcp://HOST:PORT" in bad.stderr


def test_tuning_on_dask_is_the_tuning_here(cluster) -> None:
    box = Box({"SIM_L": (0.37, 0.38)}, {})
    a = tune_controller(HEAVY, box, generations=1, population=4)
    b = tune_controller(
        HEAVY, box, generations=1, population=4, scheduler=cluster.scheduler_address
    )
    assert a.tuned.gains == b.tuned.gains and a.tuned.score == b.tuned.score


def test_tune_controller_on_a_scheduler_is_the_command_here(box_parm: Path, cluster) -> None:
    """The command itself, through the CLI, on a real LocalCluster: the same report as
    the run in this process (the wall time aside)."""
    args = ["sim", "tune-controller", "--params", str(box_parm), "--generations", "1"]
    args += ["--population", "4", "--json"]
    here = runner.invoke(app, args)
    there = runner.invoke(app, [*args, "--scheduler", cluster.scheduler_address])
    assert here.exit_code == 0 and there.exit_code == 0, there.output
    a, b = json.loads(here.stdout), json.loads(there.stdout)
    assert a.pop("seconds") > 0 and b.pop("seconds") > 0
    assert a == b
    assert a["simulations"] == 5 * (1 + 4)
