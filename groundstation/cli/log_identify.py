"""``groundstation log identify`` and ``log whatif``: the plant from a log, and the log
replayed through it with other gains.

The ``log`` command group registers them with :func:`register`.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated, Any

import typer

from groundstation.cli.paths import (
    check_distinct,
    check_figure,
    check_readable,
    check_writable,
    check_writable_folder,
)
from groundstation.cli.progress import progress_bar
from groundstation.errors import UsageError, on_interrupt, report_errors
from groundstation.rerun.mode import OptionalRerunOption
from protocol.errors import ParamError
from protocol.params import parse_assignment


def _assignments(option: str, texts: list[str] | None) -> dict[str, float]:
    """``NAME=VALUE`` options as a dict; a malformed one is a usage error."""
    out: dict[str, float] = {}
    for text in texts or []:
        try:
            name, value = parse_assignment(text)
        except ParamError as exc:
            raise UsageError(f"{option}: {exc}") from None
        if not math.isfinite(value):
            raise UsageError(f"{option}: {name}: {value} is not a finite number")
        out[name.upper()] = value
    return out


def _echo_json(data: Any) -> None:
    from groundstation.cli.log import _clean, _json_default

    typer.echo(json.dumps(_clean(data), indent=2, default=_json_default, allow_nan=False))


@report_errors
@on_interrupt(lambda: "nothing was written (the .parm and the figure come after the fit)")
def identify(
    files: Annotated[
        list[Path],
        typer.Argument(help="On-board logs (BALANCE_STATE and BALANCE_SENSORS at the loop rate)."),
    ],
    fit: Annotated[
        list[str] | None,
        typer.Option("--fit", help="Parameters to fit, NAME,NAME... (default: the plant's)."),
    ] = None,
    fix: Annotated[
        list[str] | None,
        typer.Option("--fix", help="A parameter known, NAME=VALUE (repeatable): held, not fitted."),
    ] = None,
    parm: Annotated[
        Path | None, typer.Option("--parm", help="Write the SIM_* and MDL_* values (.parm).")
    ] = None,
    plot: Annotated[
        Path | None, typer.Option("--plot", help="The held-out validation figure (PNG).")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print as JSON.")] = False,
) -> None:
    """The plant's physical parameters from logs: the simulator's plant fitted to the
    logged sensors and torques, with a report card (estimates, 95 % intervals,
    correlations, what the log cannot pin down) and a validation on the held-out end."""
    from analysis.errors import BadValueError
    from analysis.identify import describe, parse_fit
    from analysis.identify import identify as run
    from analysis.outputs import atomic_output

    check_readable(*files)
    check_distinct(("--parm", parm), ("--plot", plot))
    check_writable(parm, inputs=files)
    check_figure(plot, inputs=files)
    fixed = _assignments("--fix", fix)
    try:
        names = parse_fit(fit)
    except BadValueError as exc:
        raise UsageError(str(exc)) from None
    try:
        with progress_bar("identifying") as bar:
            result = run(files, fit=names, fixed=fixed, progress=bar)
    except BadValueError as exc:
        raise UsageError(str(exc)) from None
    written = []
    if plot is not None:
        from analysis.plots.identify import identify_figure

        written.append(identify_figure(result, plot))
    if parm is not None:
        with atomic_output(parm) as tmp:
            tmp.write_text(result.parm())
        written.append(parm)
    if as_json:
        data = result.as_dict()
        data["parm"] = result.parm()
        data["written"] = [str(p) for p in written]
        _echo_json(data)
        return
    for line in describe(result):
        typer.echo(line)
    for p in written:
        typer.echo(f"wrote {p}")


def read_parm_values(path: Path) -> dict[str, float]:
    """The values of a .parm (MAVProxy's or QGroundControl's), read by the one reader."""
    from groundstation.parmfile import read_param_file

    return {line.name: line.value for line in read_param_file(path)}


@report_errors
@on_interrupt(lambda: "each replay's log is written whole or not at all; the figure comes last")
def whatif(
    file: Annotated[Path, typer.Argument(help="An on-board log of the session (from boot).")],
    params: Annotated[
        Path, typer.Option("--params", help="The identified plant: a .parm of `log identify`.")
    ],
    set_: Annotated[
        list[str] | None,
        typer.Option("--set", help="A new value NAME=VALUE (repeatable): the gains to try."),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option("--out", help="Folder for the two replays' logs (default: beside FILE)."),
    ] = None,
    plot: Annotated[
        Path | None, typer.Option("--plot", help="Overlay of the log and both replays (PNG).")
    ] = None,
    seed: Annotated[
        int | None,
        typer.Option("--seed", min=0, help="Sensor noise of the replays (default: the log's)."),
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print as JSON.")] = False,
    rerun: OptionalRerunOption = None,
) -> None:
    """The logged session replayed through the identified plant, first with the logged
    gains (it must reproduce the log), then with the new ones (--set), side by side as
    `log compare` shows runs."""
    from analysis.compare import table_rows
    from analysis.errors import BadValueError
    from analysis.whatif import GOAL_PITCH_DEG, GOAL_POSITION_M, outputs_of
    from analysis.whatif import whatif as run
    from groundstation.cli.log import _compare_in_rerun, _table

    check_readable(file, params)
    changes = _assignments("--set", set_)
    outs = outputs_of(file, out)
    fallback = file.with_name(f"{file.stem}-whatif.rrd")
    rrd = None if rerun is None else rerun.file(fallback)
    # The folder (or, beside FILE, the two logs), the figure and the recording: no two
    # of them one file.
    logs = [("--out", out)] if out is not None else [("--out", o) for o in outs]
    check_distinct(*logs, ("--plot", plot), ("--rerun", rrd))
    if out is not None:
        check_writable_folder(out, inputs=[file, params], suffix=".mcap")
    if out is None or out.is_dir():
        check_writable(*outs, inputs=[file, params])
    check_figure(plot, inputs=[file, params])
    check_writable(rrd, inputs=[file, params])
    identified = read_parm_values(params)
    if out is not None:
        out.mkdir(exist_ok=True)
    try:
        with progress_bar(f"replaying {file.name}"):
            result = run(file, identified, changes, out_dir=out, seed=seed)
    except BadValueError as exc:
        raise UsageError(str(exc)) from None
    if plot is not None:
        from analysis.plots import compare_figure

        compare_figure(result.runs, plot, title=f"what if: {file.name}")
    if as_json:
        data = result.as_dict()
        data["written"] += [str(plot)] if plot is not None else []
        _echo_json(data)
    else:
        for line in _table(table_rows(result.runs)):
            typer.echo(line)
        if result.from_s > 0.0:
            typer.echo(
                f"the log starts mid-session: replayed from {result.from_s:.2f} s, where the"
                " robot balances, starting from its logged estimate"
            )
        verdict = "reproduces the log" if result.reproduces else "does NOT reproduce the log"
        typer.echo(
            f"the replay with the logged gains {verdict}: pitch RMS"
            f" {result.rms_pitch_deg:.3f} deg (goal {GOAL_PITCH_DEG:g}), position RMS"
            f" {result.rms_position_m * 100:.2f} cm (goal {GOAL_POSITION_M * 100:g})"
        )
        changed = ", ".join(f"{k}={v:g}" for k, v in result.changes.items()) or "nothing"
        typer.echo(f"new gains: {changed}")
        for p in (*result.written, *([plot] if plot is not None else [])):
            typer.echo(f"wrote {p}")
    if rerun is not None:
        _compare_in_rerun([file, *result.written], rerun, fallback, err=as_json)


def register(app: typer.Typer) -> None:
    """Add ``identify`` and ``whatif`` to the ``log`` command group ``app``."""
    app.command("identify")(identify)
    app.command("whatif")(whatif)
