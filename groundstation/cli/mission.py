"""``groundstation mission``: upload, download, clear and status of the robot's mission.

Files: QGroundControl's ``.plan`` (with its geoFence), ``QGC WPL 110`` (MAVProxy's
``wp``; home as item 0) and ``N,E[,speed]`` CSV (see :mod:`groundstation.missionfile`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from groundstation.cli.context import Options
from groundstation.cli.paths import check_readable, check_writable
from groundstation.errors import EXIT_CODES_HELP, report_errors

app = typer.Typer(
    help="The robot's mission: upload, download, start, pause, clear, status.",
    no_args_is_help=True,
)


def _options(ctx: typer.Context) -> Options:
    options: Options = ctx.obj
    return options


@app.command(epilog=EXIT_CODES_HELP)
@report_errors
def upload(
    ctx: typer.Context,
    file: Annotated[
        Path, typer.Argument(help="A .plan, a QGC WPL 110 file or an N,E[,speed] CSV.")
    ],
) -> None:
    """Upload a mission (a .plan's geoFence too); the robot's previous one stays if
    this one is refused or cut short."""
    from groundstation import missions
    from groundstation.missionfile import read_mission_file
    from groundstation.session import open_session

    check_readable(file)
    content = read_mission_file(file)  # a bad line is refused before the robot is asked
    options = _options(ctx)
    with open_session(options.connect, options.key, "mission upload") as session:
        done = missions.upload(session, file, content)
    fence = "" if done.fence is None else f" and a fence of {done.fence} items"
    typer.echo(f"mission: uploaded {done.mission} items{fence} from {file}")


@app.command(epilog=EXIT_CODES_HELP)
@report_errors
def download(
    ctx: typer.Context,
    file: Annotated[
        Path,
        typer.Argument(
            help="Where to write it: .plan (with the fence), .csv, or anything else for"
            " QGC WPL 110 (.waypoints, .txt)."
        ),
    ],
) -> None:
    """Read the robot's mission back into a file."""
    from groundstation import missions
    from groundstation.session import open_session

    check_writable(file)
    options = _options(ctx)
    with open_session(options.connect, options.key, "mission download") as session:
        done = missions.download(session, file)
    fence = f" and a fence of {done.fence} items" if done.fence else ""
    typer.echo(f"mission: {done.mission} items{fence} written to {file}")


@app.command(epilog=EXIT_CODES_HELP)
@report_errors
def start(
    ctx: typer.Context,
    item: Annotated[
        int | None,
        typer.Option("--item", min=1, help="Start at this item (default: the current one)."),
    ] = None,
) -> None:
    """Run the mission (MAV_CMD_MISSION_START) from the current item: where a pause left
    it, or the first after it was complete. The robot must be balancing."""
    from groundstation.session import open_session
    from protocol import messages as m

    options = _options(ctx)
    with open_session(options.connect, options.key, "mission start") as session:
        session.command(m.Cmd.MISSION_START, float(item or 0))
    typer.echo("mission: started" + (f" at item {item}" if item else ""))


@app.command(epilog=EXIT_CODES_HELP)
@report_errors
def pause(ctx: typer.Context) -> None:
    """Stop the mission where the robot is and hold balance (MAV_CMD_DO_PAUSE_CONTINUE);
    `mission start` resumes it at the current item."""
    from groundstation.session import open_session
    from protocol import messages as m

    options = _options(ctx)
    with open_session(options.connect, options.key, "mission pause") as session:
        session.command(m.Cmd.DO_PAUSE_CONTINUE, 0.0)
    typer.echo("mission: paused")


@app.command(epilog=EXIT_CODES_HELP)
@report_errors
def clear(ctx: typer.Context) -> None:
    """Empty the robot's mission (the fence stays: `fence clear`)."""
    from groundstation.session import open_session

    options = _options(ctx)
    with open_session(options.connect, options.key, "mission clear") as session:
        session.mission_clear(0)
    typer.echo("mission: cleared")


@app.command(epilog=EXIT_CODES_HELP)
@report_errors
def status(ctx: typer.Context) -> None:
    """The robot's mission (items, current item, state) and fence."""
    from groundstation import missions
    from groundstation.session import open_session

    options = _options(ctx)
    with open_session(options.connect, options.key, "mission status") as session:
        report = missions.status(session)
    for line in report.lines():
        typer.echo(line)
