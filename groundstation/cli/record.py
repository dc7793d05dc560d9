"""``groundstation record``: the telemetry link, recorded to MCAP."""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from groundstation.cli.context import Options
from groundstation.cli.paths import check_distinct, check_writable, writing
from groundstation.cli.values import finite
from groundstation.errors import EXIT_CODES_HELP, report_errors
from groundstation.rerun.mode import OptionalRerunOption
from protocol.shutdown import stop_on_signals

if TYPE_CHECKING:
    from groundstation.notice import Notice

app = typer.Typer()


@app.command(epilog=EXIT_CODES_HELP)
@report_errors
def record(
    ctx: typer.Context,
    file: Annotated[Path, typer.Argument(help="The MCAP file to write.")],
    duration: Annotated[
        float | None,
        typer.Option("--duration", min=0.0, callback=finite, help="Stop after this many seconds."),
    ] = None,
    rerun: OptionalRerunOption = None,
) -> None:
    """Record every message of the link to MCAP until Ctrl-C (or SIGTERM, or --duration).

    One JSON channel per message type with its schema, every frame as received on
    /raw/mavlink, the parameters at the start as metadata and every change after. Chunks
    are flushed at least twice a second, so a killed recording loses at most that much.
    A robot that restarts starts a new segment; a link that comes back is picked up.

    With --rerun MODE the same messages also stream to Rerun (spawn without a display
    saves FILE.rrd beside the recording); the recording never waits for the viewer.
    """
    from groundstation.consumers import Consumers
    from groundstation.session import open_session

    options: Options = ctx.obj
    fallback = file.with_suffix(".rrd")  # where spawn saves without a display
    rrd = None if rerun is None else rerun.file(fallback)
    check_distinct(("FILE", file), ("--rerun", rrd))
    check_writable(file, inputs=[options.key])
    check_writable(rrd, inputs=[options.key])
    with (
        writing(file),
        stop_on_signals() as stop,
        open_session(options.connect, options.key, "record") as session,
    ):
        consumers = Consumers(session, notify=_say)
        consumers.subscribe(record=True, rerun=rerun is not None)
        session.wait_robot()
        params = session.param_list()
        try:
            consumers.record(file, source="groundstation record", params=params)
            typer.echo(f"recording {session.describe()} to {file} (Ctrl-C to stop)")
            if rerun is not None:
                for notice in consumers.stream(
                    rerun,
                    fallback=fallback,
                    name=f"record {file.name}",
                    params=params,
                ):
                    _say(notice)
            end = None if duration is None else time.monotonic() + duration
            while consumers.alive and not stop.is_set():
                if end is not None and time.monotonic() >= end:
                    break
                stop.wait(0.1)
        finally:
            lines = consumers.close()
        for line in lines:
            typer.echo(line)


def _say(notice: Notice) -> None:
    typer.echo(notice.line, err=notice.err)
