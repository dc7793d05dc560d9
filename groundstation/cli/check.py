"""``groundstation check``: the link and the robot examined (:mod:`groundstation.check`)."""

from __future__ import annotations

import json
from typing import Annotated

import typer

from groundstation.cli.context import Options
from groundstation.errors import report_errors

app = typer.Typer()

CHECK_EXIT_HELP = (
    "Exit status: 0 all is well; 1 something is wrong (a stream too slow for a feature,"
    " a wrong key, heavy loss, a request answered wrongly); 2 usage error; 3 nothing"
    " answered at all."
)


@app.command(epilog=CHECK_EXIT_HELP)
@report_errors
def check(
    ctx: typer.Context,
    as_json: Annotated[bool, typer.Option("--json", help="The report as one JSON object.")] = False,
) -> None:
    """Examine the link and the robot in at most 15 s, moving nothing.

    The link (line rate when known, loss, latency, duplicates, signing), what the robot
    sends and at what rates against what each feature needs (the dashboard, standard
    ground stations, exact replay and tuning), which standard requests it answers, how it
    answers the dialect's commands (each probed with an argument it must refuse), and
    what to change.
    """
    from groundstation.check import render, run_check
    from groundstation.session import open_session

    options: Options = ctx.obj
    with open_session(options.connect, options.key, "check") as session:
        report = run_check(session)
    if as_json:
        typer.echo(json.dumps(report.to_json()))
    else:
        for line in render(report):
            typer.echo(line)
    raise typer.Exit(report.exit_code)
