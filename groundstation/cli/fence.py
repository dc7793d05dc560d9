"""``groundstation fence``: the geofence the robot keeps, set and cleared.

The fence travels by the mission protocol (mission_type 1): a circle about the start
(NAV_FENCE_CIRCLE_INCLUSION) and a polygon (NAV_FENCE_POLYGON_VERTEX_INCLUSION), in
metres from the start. The robot refuses a fence it stands outside of.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from groundstation.cli.context import Options
from groundstation.cli.paths import check_readable
from groundstation.cli.values import float32
from groundstation.errors import EXIT_CODES_HELP, report_errors

app = typer.Typer(help="The robot's geofence: set, clear.", no_args_is_help=True)


def _options(ctx: typer.Context) -> Options:
    options: Options = ctx.obj
    return options


@app.command("set", epilog=EXIT_CODES_HELP)
@report_errors
def set_(
    ctx: typer.Context,
    radius: Annotated[
        float | None,
        typer.Option(
            "--radius",
            min=0.01,
            callback=float32,
            help="A circle of this radius (m) about the start.",
        ),
    ] = None,
    polygon: Annotated[
        Path | None,
        typer.Option(
            "--polygon", help="A polygon: a file of N,E lines (metres from the start), 3 or more."
        ),
    ] = None,
) -> None:
    """Set the fence (replacing the one the robot holds); the robot keeps inside every
    zone given."""
    from groundstation import missions
    from groundstation.session import open_session

    if polygon is not None:
        check_readable(polygon)
    items = missions.fence_items(radius, polygon)
    options = _options(ctx)
    with open_session(options.connect, options.key, "fence set") as session:
        session.mission_upload(items, 1)
    zones = []
    if radius is not None:
        zones.append(f"a circle of {radius:g} m about the start")
    if polygon is not None:
        zones.append(f"a polygon of {len(items) - (radius is not None)} points")
    typer.echo("fence: set, " + " and ".join(zones))


@app.command(epilog=EXIT_CODES_HELP)
@report_errors
def clear(ctx: typer.Context) -> None:
    """Remove the fence."""
    from groundstation.session import open_session

    options = _options(ctx)
    with open_session(options.connect, options.key, "fence clear") as session:
        session.mission_clear(1)
    typer.echo("fence: cleared")
