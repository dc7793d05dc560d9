"""``groundstation sim``: the simulated robot, lockstep scenarios and the real-time robot."""

from __future__ import annotations

import json
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from groundstation.cli.context import DEFAULT_LISTEN
from groundstation.errors import GroundstationError, report_errors
from protocol.params import parse_assignment

app = typer.Typer(help="The simulated robot.", no_args_is_help=True)


class Actuators(StrEnum):
    ideal = "ideal"
    realistic = "realistic"


SetOption = Annotated[
    list[str] | None,
    typer.Option("--set", help="Parameter override NAME=VALUE (repeatable); see `sim params`."),
]


def check_output(path: Path | None) -> None:
    """Refuse an output path whose folder does not exist, before any work is done."""
    if path is not None and not path.resolve().parent.is_dir():
        raise GroundstationError(f"cannot write {path}: no folder {path.parent}")


FIGURE_FORMATS = (".png", ".pdf", ".svg")


def check_figure(path: Path | None) -> None:
    """Refuse a figure path matplotlib cannot write, before any work is done."""
    check_output(path)
    if path is not None and path.suffix.lower() not in FIGURE_FORMATS:
        raise GroundstationError(
            f"cannot write figure {path}: use one of {', '.join(FIGURE_FORMATS)}"
        )


def _overrides(assignments: list[str] | None) -> dict[str, float]:
    return dict(parse_assignment(a) for a in assignments or [])


@app.command("scenarios")
@report_errors
def scenarios(
    as_json: Annotated[bool, typer.Option("--json", help="Print as JSON.")] = False,
) -> None:
    """List the scenarios (the paper's figures 11-18)."""
    from sim_robot.scenarios import SCENARIOS

    if as_json:
        typer.echo(json.dumps({n: s.description for n, s in SCENARIOS.items()}, indent=2))
        return
    width = max(len(n) for n in SCENARIOS)
    for name, scenario in SCENARIOS.items():
        typer.echo(f"{name:<{width}}  {scenario.description}")


@app.command("params")
@report_errors
def params(
    as_json: Annotated[bool, typer.Option("--json", help="Print as JSON.")] = False,
    markdown: Annotated[bool, typer.Option("--markdown", help="Print a Markdown table.")] = False,
) -> None:
    """List the robot's parameters with units, defaults, ranges and descriptions."""
    from sim_robot.params import PARAM_SPECS

    if markdown:
        typer.echo(params_markdown())
        return

    if as_json:
        rows = [
            {
                "name": s.name,
                "default": s.default,
                "unit": s.unit,
                "min": s.minimum,
                "max": s.maximum,
                "type": s.kind,
                "description": s.description,
            }
            for s in PARAM_SPECS
        ]
        typer.echo(json.dumps(rows, indent=2))
        return
    typer.echo(f"{'NAME':<16} {'DEFAULT':>10} {'UNIT':<8} {'RANGE':<22} DESCRIPTION")
    for s in PARAM_SPECS:
        rng = s.describe_range(with_unit=False)
        typer.echo(f"{s.name:<16} {s.default:>10g} {s.unit:<8} {rng:<22} {s.description}")


def params_markdown() -> str:
    """The parameter table as Markdown (the README's copy is checked against it)."""
    from sim_robot.params import PARAM_SPECS

    lines = ["| name | default | unit | range | description |", "|---|---|---|---|---|"]
    for s in PARAM_SPECS:
        unit = s.unit or "-"
        rng = s.describe_range(with_unit=False)
        lines.append(f"| `{s.name}` | {s.default:g} | {unit} | {rng} | {s.description} |")
    return "\n".join(lines)


@app.command("scenario")
@report_errors
def scenario(
    name: Annotated[str, typer.Argument(help="Scenario name; see `sim scenarios`.")],
    out: Annotated[
        Path | None, typer.Option("--out", help="Write the on-board MCAP log here.")
    ] = None,
    plot: Annotated[
        Path | None, typer.Option("--plot", help="Write the paper-style figure (PNG).")
    ] = None,
    set_: SetOption = None,
    theta0: Annotated[float | None, typer.Option("--theta0", help="Initial pitch, deg.")] = None,
    x_ref: Annotated[float | None, typer.Option("--x-ref", help="Position reference, m.")] = None,
    pitch_ref: Annotated[
        float | None, typer.Option("--pitch-ref", help="Pitch reference, deg (position loop off).")
    ] = None,
    duration: Annotated[
        float | None, typer.Option("--duration", min=0.1, max=3600.0, help="Simulated time, s.")
    ] = None,
    actuators: Annotated[
        Actuators | None,
        typer.Option("--actuators", help="ideal (the paper's simulations) or realistic."),
    ] = None,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Noise seed.")] = 0,
    as_json: Annotated[bool, typer.Option("--json", help="Print the metrics as JSON.")] = False,
) -> None:
    """Run a scenario in lockstep, as fast as the machine allows."""
    from analysis.metrics import control_metrics
    from sim_robot.onboard_log import write_scenario_log
    from sim_robot.scenarios import run_scenario

    check_output(out)
    check_figure(plot)
    run = run_scenario(
        name,
        overrides=_overrides(set_),
        theta0_deg=theta0,
        x_ref=x_ref,
        pitch_ref_deg=pitch_ref,
        duration=duration,
        actuators=actuators.value if actuators else None,
        seed=seed,
    )
    metrics = control_metrics(run.telemetry, run.params)
    if out is not None:
        write_scenario_log(out, run)
    if plot is not None:
        from analysis.plots import pitch_position_figure

        pitch_position_figure(run.telemetry, plot, title=f"{name}: {run.scenario.description}")
    if as_json:
        typer.echo(json.dumps({"scenario": name, "seed": seed, **metrics}, indent=2))
    else:
        for key, value in metrics.items():
            typer.echo(f"{key:<28} {value}")
        if out is not None:
            typer.echo(f"log written to {out}")
        if plot is not None:
            typer.echo(f"figure written to {plot}")


@app.command("serve")
@report_errors
def serve(
    listen: Annotated[
        str,
        typer.Option("--listen", help="Endpoint URL (udpin:, tcpin:, udpout:, tcp:, DEVICE,BAUD)."),
    ] = DEFAULT_LISTEN,
    pty: Annotated[
        bool, typer.Option("--pty", help="Serve on a new virtual serial port; prints its path.")
    ] = False,
    set_: SetOption = None,
    log: Annotated[
        Path | None, typer.Option("--log", help="Write the on-board MCAP log here.")
    ] = None,
    key: Annotated[
        Path | None, typer.Option("--key", help="Signing key: accept only signed frames.")
    ] = None,
    duration: Annotated[
        float | None, typer.Option("--duration", min=0.0, help="Stop after this many seconds.")
    ] = None,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Noise seed.")] = 0,
) -> None:
    """Run the real-time robot: control loop at LOOP_RATE, MAVLink endpoint, on-board log."""
    from sim_robot.realtime import ServeConfig, serve_forever

    check_output(log)

    config = ServeConfig(
        listen=None if pty else listen,
        overrides=_overrides(set_),
        log=log,
        key=key,
        duration=duration,
        seed=seed,
    )
    serve_forever(config, announce=typer.echo)
