"""``groundstation sim``: the simulated robot, lockstep scenarios and the real-time robot."""

from __future__ import annotations

import contextlib
import json
import math
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from groundstation.cli.context import DEFAULT_LISTEN
from groundstation.cli.paths import (
    check_distinct,
    check_figure,
    check_writable,
    check_writable_folder,
    writing,
)
from groundstation.cli.values import finite, float32, serial_baud
from groundstation.errors import (
    EXIT_CODES_HELP,
    UsageError,
    kept_files,
    on_interrupt,
    report_errors,
)
from protocol.errors import ParamError
from protocol.params import parse_assignment
from sim_robot.errors import SettingError

if TYPE_CHECKING:
    from sim_robot.sweep import Axis, SweepResult

app = typer.Typer(help="The simulated robot.", no_args_is_help=True)


class Actuators(StrEnum):
    ideal = "ideal"
    realistic = "realistic"


SetOption = Annotated[
    list[str] | None,
    typer.Option("--set", help="Parameter override NAME=VALUE (repeatable); see `sim params`."),
]


# The scenario's own settings, changed alike by `sim scenario` and `sim sweep`.
Theta0Option = Annotated[
    float | None, typer.Option("--theta0", callback=finite, help="Initial pitch, deg.")
]
XRefOption = Annotated[
    float | None, typer.Option("--x-ref", callback=finite, help="Position reference, m.")
]
PitchRefOption = Annotated[
    float | None,
    typer.Option("--pitch-ref", callback=finite, help="Pitch reference, deg (position loop off)."),
]
DurationOption = Annotated[
    float | None,
    typer.Option("--duration", min=0.1, max=3600.0, callback=finite, help="Simulated time, s."),
]
ActuatorsOption = Annotated[
    Actuators | None,
    typer.Option("--actuators", help="ideal (the paper's simulations) or realistic."),
]


def _overrides(assignments: list[str] | None) -> dict[str, float]:
    """The ``--set NAME=VALUE`` overrides; one that is not of that form, or whose value is
    not a finite number, is a usage error (a name or a range is the table's to refuse)."""
    try:
        pairs = [parse_assignment(a) for a in assignments or []]
    except ParamError as exc:
        raise UsageError(f"--set: {exc}") from None
    for name, value in pairs:
        if not math.isfinite(value):
            raise UsageError(f"--set: {name}: {value} is not a finite number")
    return dict(pairs)


ParamsOption = Annotated[
    Path | None,
    typer.Option(
        "--params",
        help="A .parm of the robot to simulate (SIM_ plant and MDL_ model values, as `log"
        " identify --parm` writes them); --set wins over it.",
    ),
]


def _plant_values(path: Path | None, assignments: list[str] | None) -> dict[str, float]:
    """The overrides of ``--params FILE`` and then ``--set`` (which win). A name in the
    file that the simulated robot lacks, or a value outside its range, is a usage error
    naming the file and the line."""
    overrides = _overrides(assignments)
    if path is None:
        return overrides
    from groundstation.parmfile import read_param_file
    from sim_robot.params import PARAM_SPECS

    specs = {spec.name: spec for spec in PARAM_SPECS}
    values: dict[str, float] = {}
    for line in read_param_file(path):
        spec = specs.get(line.name)
        if spec is None:
            raise UsageError(
                f"{path}:{line.line}: {line.name}: the simulated robot has no such parameter"
                " (`sim params` lists them)"
            )
        try:
            values[line.name] = spec.check(line.value)
        except ParamError as exc:
            raise UsageError(f"{path}:{line.line}: {exc}") from None
    return {**values, **overrides}


def _axes(grid: list[str] | None) -> list[Axis]:
    """The ``--grid`` axes; a malformed one (not NAME=LO:HI:N with numbers) is a usage
    error, as a malformed ``--set`` is."""
    from sim_robot.sweep import parse_axis

    try:
        return [parse_axis(text) for text in grid or []]
    except SettingError as exc:
        raise UsageError(str(exc)) from None


@app.command("scenarios")
@report_errors
def scenarios(
    as_json: Annotated[bool, typer.Option("--json", help="Print as JSON.")] = False,
    markdown: Annotated[
        bool,
        typer.Option(
            "--markdown", help="Run each scenario (seed 0) and print its figures as a table."
        ),
    ] = False,
    beside: Annotated[
        list[str] | None,
        typer.Option(
            "--beside",
            help="With --markdown: a column of the same runs with this override NAME=VALUE"
            " (repeatable).",
        ),
    ] = None,
) -> None:
    """List the scenarios (the paper's figures 11-18)."""
    from sim_robot.scenarios import SCENARIOS

    if markdown:
        typer.echo(scenarios_markdown_of_runs(_overrides(beside) if beside else None))
        return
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


def scenarios_markdown_of_runs(beside: dict[str, float] | None = None) -> str:
    """The scenario table of the README (and with ``beside``, docs/robot.md's: a column
    of the same runs with those overrides), from runs made now."""
    from analysis.scenario_table import scenario_metrics, scenarios_markdown

    if beside is None:
        return scenarios_markdown(scenario_metrics())
    title = ", ".join(f"`{k}={v:g}`" for k, v in beside.items())
    return scenarios_markdown(scenario_metrics(), scenario_metrics(beside), title)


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
@on_interrupt(lambda: "nothing was written (the log and the figure come after the run)")
def scenario(
    name: Annotated[str, typer.Argument(help="Scenario name; see `sim scenarios`.")],
    out: Annotated[
        Path | None, typer.Option("--out", help="Write the on-board MCAP log here.")
    ] = None,
    plot: Annotated[
        Path | None, typer.Option("--plot", help="Write the paper-style figure (PNG).")
    ] = None,
    set_: SetOption = None,
    params: ParamsOption = None,
    theta0: Theta0Option = None,
    x_ref: XRefOption = None,
    pitch_ref: PitchRefOption = None,
    duration: DurationOption = None,
    actuators: ActuatorsOption = None,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Noise seed.")] = 0,
    as_json: Annotated[bool, typer.Option("--json", help="Print the metrics as JSON.")] = False,
) -> None:
    """Run a scenario in lockstep, as fast as the machine allows."""
    from analysis.metrics import control_metrics
    from sim_robot.onboard_log import write_scenario_log
    from sim_robot.scenarios import (
        describe_settings,
        overrides_in_force,
        run_scenario,
        settings_dict,
    )

    check_distinct(("--out", out), ("--plot", plot))
    check_writable(out, inputs=[params])
    check_figure(plot)
    from groundstation.cli.progress import progress_bar

    with progress_bar(name) as bar:
        run = run_scenario(
            name,
            overrides=_plant_values(params, set_),
            theta0_deg=theta0,
            x_ref=x_ref,
            pitch_ref_deg=pitch_ref,
            duration=duration,
            actuators=actuators.value if actuators else None,
            seed=seed,
            progress=bar,
        )
    metrics = control_metrics(run.telemetry, run.params)
    figures = metrics.as_dict()
    if run.settings.path:
        from sim_robot.path_figures import path_metrics

        truth = run.telemetry["BALANCE_TRUTH"]
        figures["path"] = path_metrics(truth["north"], truth["east"], run.settings.path).as_dict()
    # What was run, the caller's changes included: the figure and the JSON say it.
    description = describe_settings(run.settings, run.params, run.seed)
    written: list[Path] = []
    with on_interrupt(lambda: kept_files(written)):  # each file whole or not at all
        if out is not None:
            from analysis.outputs import atomic_output

            with atomic_output(out) as tmp:  # a log written at once: whole or not at all
                write_scenario_log(tmp, run)
            written.append(out)
        if plot is not None:
            from analysis.plots import pitch_position_figure

            title = f"{name}: " + description.replace("; ", "\n")
            pitch_position_figure(run.telemetry, plot, title=title)
            written.append(plot)
    if as_json:
        what = {
            "scenario": name,
            "seed": seed,
            "description": description,
            "settings": settings_dict(run.settings),
            "overrides": overrides_in_force(run.settings, run.params),
        }
        typer.echo(json.dumps({**what, **figures}, indent=2))
    else:
        typer.echo(f"{name}: {description}")
        for key, value in figures.items():
            if isinstance(value, dict):
                for sub, v in value.items():
                    typer.echo(f"{key + '.' + sub:<28} {v}")
            else:
                typer.echo(f"{key:<28} {value}")
        if out is not None:
            typer.echo(f"log written to {out}")
        if plot is not None:
            typer.echo(f"figure written to {plot}")


class SweepFigure(StrEnum):
    pitch_settling_s = "pitch_settling_s"
    position_settling_s = "position_settling_s"
    max_abs_pitch_deg = "max_abs_pitch_deg"
    max_abs_position_error_m = "max_abs_position_error_m"
    final_position_error_m = "final_position_error_m"
    position_overshoot_m = "position_overshoot_m"
    fell_after_s = "fell_after_s"
    max_waypoint_miss_m = "max_waypoint_miss_m"
    cross_track_rms_m = "cross_track_rms_m"


@app.command("sweep")
@report_errors
@on_interrupt(lambda: "nothing was written (the map comes after the run)")
def sweep(
    name: Annotated[str, typer.Argument(help="Scenario name; see `sim scenarios`.")],
    grid: Annotated[
        list[str] | None,
        typer.Option(
            "--grid",
            help="An axis NAME=LO:HI:N (twice): a parameter (see `sim params`), theta0 (deg)"
            " or x_ref (m).",
        ),
    ] = None,
    set_: SetOption = None,
    theta0: Theta0Option = None,
    x_ref: XRefOption = None,
    pitch_ref: PitchRefOption = None,
    duration: DurationOption = None,
    actuators: ActuatorsOption = None,
    seed: Annotated[int, typer.Option("--seed", min=0, help="First noise seed.")] = 0,
    seeds: Annotated[
        int, typer.Option("--seeds", min=1, help="Seeds per cell (a cell shows the worst).")
    ] = 1,
    figure: Annotated[
        SweepFigure | None,
        typer.Option("--figure", help="What the map and the table show (default: by scenario)."),
    ] = None,
    plot: Annotated[
        Path | None, typer.Option("--plot", help="Write the map as a heatmap (PNG).")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print every cell as JSON.")] = False,
    scheduler: Annotated[
        str | None,
        typer.Option("--scheduler", help="Run the robots on a Dask scheduler, tcp://HOST:PORT."),
    ] = None,
) -> None:
    """Map a scenario over a grid of two parameters: many robots at once, seeded.

    With --scheduler the robots run as tasks on a Dask cluster's workers (which must have
    this package installed), for grids one machine cannot hold; the figures are the same."""
    import time

    from groundstation.cli.progress import progress_bar
    from sim_robot.errors import SweepTooLargeError
    from sim_robot.sweep import default_figure, plan_sweep, run_sweep, sweep_json_text

    check_figure(plot)
    if scheduler is not None:
        from analysis.many import check_scheduler

        check_scheduler(scheduler)
    axes = _axes(grid)
    try:
        with progress_bar("checking the grid") as bar:
            plan = plan_sweep(
                name,
                axes,
                overrides=_overrides(set_),
                theta0_deg=theta0,
                x_ref=x_ref,
                pitch_ref_deg=pitch_ref,
                duration=duration,
                actuators=actuators.value if actuators else None,
                seed=seed,
                seeds=seeds,
                progress=bar,
            )
    except SweepTooLargeError as exc:
        # Nothing was run: the grid as asked cannot be, here (a usage error).
        raise UsageError(str(exc)) from None
    shown = figure.value if figure else default_figure(plan)
    started = time.perf_counter()
    with contextlib.ExitStack() as stack:
        run_block = None
        if scheduler is not None:
            from analysis.simulations import CellRunner

            runner = stack.enter_context(CellRunner(scheduler=scheduler))
            run_block = runner.run
        bar = stack.enter_context(progress_bar(f"{plan.n_robots:,} robots"))
        if run_block is None:
            result = run_sweep(plan, progress=bar)
        else:
            result = run_sweep(plan, progress=bar, run_block=run_block)
    wall = time.perf_counter() - started
    if plot is not None:
        from analysis.outputs import atomic_output
        from sim_robot.sweep_figure import sweep_figure

        with atomic_output(plot) as tmp:  # the temporary file keeps the suffix: the format
            sweep_figure(result, tmp, figure=shown)
    if as_json:
        for piece in sweep_json_text(result):
            typer.echo(piece, nl=False)
        typer.echo()
        return
    for line in sweep_table(result, shown):
        typer.echo(line)
    n0, n1 = plan.shape
    typer.echo(
        f"{n0 * n1} cells x {len(plan.seeds)} seed(s), {int(result.fell.sum())} fell;"
        f" {result.robot_steps:,} robot-steps in {wall:.1f} s"
    )
    if plot is not None:
        typer.echo(f"map written to {plot}")


def sweep_table(result: SweepResult, figure: str) -> list[str]:
    """The map as text: axis 1 down, axis 0 across, FELL where a seed fell, - for none."""
    from sim_robot.sweep import describe_plan, figure_unit

    plan = result.plan
    a0, a1 = plan.axes
    values = result.figures[figure]
    lines = [f"{plan.scenario.name}: {describe_plan(plan)}"]
    lines.append(f"{figure} [{figure_unit(figure)}], {a1.name} down, {a0.name} across")
    head = f"{a1.name:>12} " + " ".join(f"{v:>9.4g}" for v in a0.values)
    lines.append(head)
    for j, v1 in enumerate(a1.values):
        cells = []
        for i in range(len(a0.values)):
            v = float(values[i, j])
            if result.fell[i, j]:
                cells.append(f"{'FELL':>9}")
            elif v != v:  # NaN: the figure does not exist
                cells.append(f"{'-':>9}")
            else:
                cells.append(f"{v:>9.4g}")
        lines.append(f"{v1:>12.4g} " + " ".join(cells))
    return lines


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
    baud: Annotated[
        int | None,
        typer.Option(
            "--baud",
            callback=serial_baud,
            help="With --pty: carry at most BAUD/10 bytes/s each way, as that serial line.",
        ),
    ] = None,
    set_: SetOption = None,
    params: ParamsOption = None,
    log: Annotated[
        Path | None, typer.Option("--log", help="Write the on-board MCAP log here.")
    ] = None,
    log_dir: Annotated[
        Path | None,
        typer.Option(
            "--log-dir",
            help="Keep on-board logs in this folder, one per arming, for `log download`.",
        ),
    ] = None,
    log_dir_mb: Annotated[
        float,
        typer.Option(
            "--log-dir-mb",
            min=0.001,
            callback=finite,
            help="Cap of the log folder (MB); the oldest logs are removed first.",
        ),
    ] = 256.0,
    key: Annotated[
        Path | None, typer.Option("--key", help="Signing key: accept only signed frames.")
    ] = None,
    duration: Annotated[
        float | None,
        typer.Option("--duration", min=0.0, callback=finite, help="Stop after this many seconds."),
    ] = None,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Noise seed.")] = 0,
) -> None:
    """Run the real-time robot: control loop at LOOP_RATE, MAVLink endpoint, on-board log."""
    from sim_robot.realtime import ServeConfig, serve_forever

    check_writable(log, inputs=[key, params])
    if baud is not None and not pty:
        raise UsageError(
            "--baud is the rate of --pty's line (a serial device's baud is in its URL:"
            " --listen /dev/ttyUSB0,57600)"
        )
    if log_dir is not None:
        check_writable_folder(log_dir)

    config = ServeConfig(
        listen=None if pty else listen,
        baud=baud,
        overrides=_plant_values(params, set_),
        log=log,
        log_dir=log_dir,
        log_dir_max_bytes=int(log_dir_mb * 1024 * 1024),
        key=key,
        duration=duration,
        seed=seed,
    )
    with writing(log) if log is not None else contextlib.nullcontext():
        serve_forever(config, announce=typer.echo)


@app.command("reset", epilog=EXIT_CODES_HELP)
@report_errors
def reset(
    ctx: typer.Context,
    tilt: Annotated[
        float,
        typer.Option(
            "--tilt", min=-89.0, max=89.0, callback=float32, help="Tilt to hold it at, deg."
        ),
    ] = 0.0,
    balance: Annotated[
        bool, typer.Option("--balance", help="Then balance, and wait until it does.")
    ] = False,
) -> None:
    """Stand a fallen simulated robot upright again, held still with the motors off (what
    a person's hands do with a real robot), through --connect. Then `balance`."""
    from groundstation import motion
    from groundstation.cli.context import Options
    from groundstation.session import open_session

    options: Options = ctx.obj
    with open_session(options.connect, options.key, "sim reset") as session:
        motion.run(session, motion.reset(tilt), wait=False)
        typer.echo(f"sim reset: the robot stands at {tilt:g} deg, held, motors off")
        if balance:
            done = motion.run(session, motion.balance(), wait=True)
            typer.echo(f"balance: done: {done}")


def _register_tune() -> None:
    from groundstation.cli import sim_tune

    sim_tune.register(app)


_register_tune()
