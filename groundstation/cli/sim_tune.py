"""``groundstation sim tune-controller``: gains for an identified plant, robust over its
95 % box. The ``sim`` command group registers it with :func:`register`."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from groundstation.cli.log_identify import _assignments, read_parm_values
from groundstation.cli.paths import check_readable, check_writable
from groundstation.cli.progress import progress_bar
from groundstation.errors import UsageError, on_interrupt, report_errors


@report_errors
@on_interrupt(lambda: "nothing was written (the .parm comes after the search)")
def tune_controller(
    params: Annotated[
        Path, typer.Option("--params", help="The identified plant: a .parm of `log identify`.")
    ],
    parm: Annotated[
        Path | None, typer.Option("--parm", help="Write the tuned gains (.parm).")
    ] = None,
    fix: Annotated[
        list[str] | None,
        typer.Option(
            "--fix", help="A value for what the log could not pin down, NAME=VALUE (repeatable)."
        ),
    ] = None,
    keep_model: Annotated[
        bool,
        typer.Option(
            "--keep-model",
            help="Leave the controller's model (MDL_*) as it is; tune the gains only.",
        ),
    ] = False,
    scheduler: Annotated[
        str | None,
        typer.Option(
            "--scheduler", help="Run the simulations on a Dask scheduler, tcp://HOST:PORT."
        ),
    ] = None,
    generations: Annotated[
        int, typer.Option("--generations", min=1, max=100, help="Search generations.")
    ] = 6,
    population: Annotated[
        int, typer.Option("--population", min=4, max=1000, help="Candidates per generation.")
    ] = 24,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Noise and search seed.")] = 0,
    as_json: Annotated[bool, typer.Option("--json", help="Print as JSON.")] = False,
) -> None:
    """Balance gains (BAL_K1, BAL_K2, BAL_C1) and the speed-aware cascade's (POS_SPD_KP,
    POS_X_KP, POS_BRAKE) that settle fig17 fastest with bounded overshoot and no fall at
    every corner of the identified plant's 95 % box; reported against the current gains."""
    from analysis.errors import BadValueError, MissingDataError
    from analysis.identify.report import read_box
    from analysis.many import check_scheduler
    from analysis.retune import describe
    from analysis.retune import tune_controller as run
    from analysis.whatif import check_names

    check_readable(params)
    check_writable(parm, inputs=[params])
    if scheduler is not None:
        check_scheduler(scheduler)
    fixed = _assignments("--fix", fix)
    values = read_parm_values(params)
    try:
        check_names(values, "--params")
        check_names(fixed, "--fix")
    except BadValueError as exc:
        raise UsageError(str(exc)) from None
    box = read_box(params.read_text(errors="replace"))
    plant = {k: v for k, v in values.items() if k.startswith("SIM_")}
    base = {} if keep_model else {k: v for k, v in values.items() if k.startswith("MDL_")}
    try:
        with progress_bar("tuning") as bar:
            result = run(
                plant,
                box,
                fixed=fixed,
                base=base,
                generations=generations,
                population=population,
                seed=seed,
                scheduler=scheduler,
                progress=bar,
            )
    except (BadValueError, MissingDataError) as exc:
        # A plant the .parm does not hold (a name it lacks, a parameter left unpinned
        # without --fix): the caller's to give.
        raise UsageError(str(exc)) from None
    if parm is not None:
        from analysis.outputs import atomic_output

        with atomic_output(parm) as tmp:
            tmp.write_text(result.parm())
    if as_json:
        data = result.as_dict()
        data["written"] = [str(parm)] if parm is not None else []
        typer.echo(json.dumps(data, indent=2, default=float))
        return
    for line in describe(result):
        typer.echo(line)
    if parm is not None:
        typer.echo(f"wrote {parm}")


def register(app: typer.Typer) -> None:
    """Add ``tune-controller`` to the ``sim`` command group ``app``."""
    app.command("tune-controller")(tune_controller)
