"""``groundstation demo``: what runs end to end today, in one go.

1. The paper's scenarios in lockstep: on-board logs, figures, metrics.
2. The real-time robot on loopback UDP, driven by a ground-station Connection: balance,
   a parameter change, go to 0.5 m; the telemetry it sends is recorded to MCAP.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import typer

from protocol import messages as m
from protocol.client import Connection
from protocol.mcaplog import LogWriter, columns, read_log


def run_demo(out: Path) -> None:
    """Run the demo, writing its logs and figures into ``out``."""
    from analysis.metrics import control_metrics
    from analysis.plots import pitch_position_figure
    from sim_robot.onboard_log import write_scenario_log
    from sim_robot.scenarios import run_scenario

    out.mkdir(parents=True, exist_ok=True)
    typer.echo("1. The paper's scenarios, in lockstep")
    for name in ("fig11", "fig14", "fig17"):
        run = run_scenario(name, seed=0)
        log, png = out / f"{name}.mcap", out / f"{name}.png"
        write_scenario_log(log, run)
        pitch_position_figure(run.telemetry, png, title=f"{name}: {run.scenario.description}")
        metrics = control_metrics(run.telemetry, run.params)
        typer.echo(
            f"   {name}: {run.scenario.description}\n"
            f"      pitch settles in {metrics['pitch_settling_s']} s, position in"
            f" {metrics['position_settling_s']} s, peak torque {metrics['peak_torque_nm']:.1f} N m"
            f" -> {log}, {png}"
        )
    typer.echo("2. The real-time robot, driven over loopback UDP and recorded")
    _realtime_demo(out / "recording.mcap")
    typer.echo(
        "Coming next: the ground station's commands (balance, forward, turn, goto, param,"
        " status, monitor, drive, record), Rerun streaming and the log analysis."
    )


def _realtime_demo(recording: Path) -> None:
    from sim_robot.realtime import running_robot

    with running_robot() as (_server, url), Connection(url) as gcs:
        everything = gcs.subscribe()
        hb = gcs.wait_heartbeat(10)
        typer.echo(f"   robot on {url}: mode {m.BalanceMode(hb.custom_mode).name}")
        params_seen = gcs.param_list()
        typer.echo(f"   {len(params_seen)} parameters listed")
        with LogWriter(
            recording, source="groundstation demo", clock="unix", params=params_seen
        ) as rec:

            def record_for(seconds: float) -> None:
                end = time.monotonic() + seconds
                while time.monotonic() < end:
                    for item in everything.drain():
                        raw = bytes(item.msg.get_msgbuf())
                        rec.write(item.msg, int(item.time * 1e9), raw=raw, peer=str(item.peer))
                    time.sleep(0.05)

            typer.echo(f"   balance: {gcs.command(m.Cmd.BALANCE).describe()}")
            record_for(2.0)
            value = gcs.param_set("KF_R", 0.2)
            typer.echo(f"   param set KF_R 0.2: verified {value:.6g}")
            typer.echo(f"   goto 0.5 m: {gcs.command(m.Cmd.GOTO, 0.5).describe()}")
            record_for(6.0)
            typer.echo(f"   stop: {gcs.command(m.Cmd.STOP).describe()}")
            record_for(0.5)
        stats = list(gcs.stats().values())
    _info, records = read_log(recording)
    state = columns(records, "BALANCE_STATE")
    loops = [r.fields for r in records if r.name == "BALANCE_LOOP"]
    summary = {
        "frames_recorded": len(records),
        "final_x_m": round(float(state["x"][-1]), 3) if len(state) else None,
        "loss_percent": round(stats[0].loss_percent, 2) if stats else None,
        "loop_p99_us": round(loops[-1]["period_err_p99"]) if loops else None,
    }
    typer.echo("   " + json.dumps(summary) + f" -> {recording}")
