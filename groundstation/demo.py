"""``groundstation demo``: what runs end to end today, in one go."""

from __future__ import annotations

import json
from pathlib import Path

import typer


def run_demo(out: Path) -> None:
    """Run the paper's scenarios in lockstep, write their logs and figures, print metrics."""
    from sim_robot.onboard_log import write_scenario_log
    from sim_robot.scenarios import run_scenario

    out.mkdir(parents=True, exist_ok=True)
    for name in ("fig11", "fig14", "fig17"):
        run = run_scenario(name, seed=0)
        log = out / f"{name}.mcap"
        png = out / f"{name}.png"
        write_scenario_log(log, run, seed=0)
        from analysis.plots import pitch_position_figure

        pitch_position_figure(run.telemetry, png, title=f"{name}: {run.scenario.description}")
        metrics = run.metrics
        typer.echo(f"{name}: {run.scenario.description}")
        typer.echo("  " + json.dumps(metrics))
        typer.echo(f"  log {log}, figure {png}")
    typer.echo(
        "Coming next in the demo: the real-time robot driven from the ground station,"
        " live telemetry in Rerun, an MCAP recording and its analysis."
    )
