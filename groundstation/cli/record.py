"""``groundstation record``: the telemetry link, recorded to MCAP."""

from __future__ import annotations

import sys
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from groundstation.cli.context import Options
from groundstation.cli.paths import check_writable
from groundstation.errors import EXIT_CODES_HELP, NoAnswer, report_errors
from groundstation.rerun.mode import OptionalRerunOption
from protocol.shutdown import stop_on_signals

if TYPE_CHECKING:
    from groundstation.session import Session

app = typer.Typer()


@app.command(epilog=EXIT_CODES_HELP)
@report_errors
def record(
    ctx: typer.Context,
    file: Annotated[Path, typer.Argument(help="The MCAP file to write.")],
    duration: Annotated[
        float | None, typer.Option("--duration", min=0.0, help="Stop after this many seconds.")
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
    from groundstation.cli import rerun_stream
    from groundstation.recorder import Recorder, open_recording
    from groundstation.session import open_session

    check_writable(file)
    options: Options = ctx.obj
    with stop_on_signals() as stop, open_session(options.connect, options.key, "record") as session:
        # Subscribed first: what arrives while the parameters are listed is kept too.
        # The feed's first (it imports rerun, which takes a while), then the recorder's
        # at once: the two see the same messages.
        rerun_sub = rerun_stream.subscribe(session, rerun)
        sub = session.subscribe()
        session.wait_robot()
        params = session.param_list()
        writer = open_recording(
            file, source="groundstation record", params=params, metadata={"url": session.describe()}
        )
        segments = threading.Event()
        recorder = Recorder(
            writer, robot_system=session.target, on_segment=lambda _: segments.set(), path=file
        )
        pump = session.attach(recorder, "recorder", sub=sub)
        typer.echo(f"recording {session.describe()} to {file} (Ctrl-C to stop)")
        stream = None
        if rerun is not None and rerun_sub is not None:
            stream = rerun_stream.start(
                session,
                rerun,
                rerun_sub,
                fallback=file.with_suffix(".rrd"),
                recording_name=f"record {file.name}",
                params=params,
            )
        end = None if duration is None else time.monotonic() + duration
        try:
            while not stop.is_set() and pump.alive:
                if end is not None and time.monotonic() >= end:
                    break
                stop.wait(0.1)
                if segments.is_set():
                    segments.clear()
                    _relist(session)
        finally:
            pump.stop()
            recorder.close(dropped=pump.dropped)
            rerun_line = stream.close() if stream is not None else None
        if pump.error is not None:
            raise pump.error
        typer.echo(f"recorded {recorder.summary(pump.dropped)} -> {file}")
        if rerun_line is not None:
            typer.echo(rerun_line)


def _relist(session: Session) -> None:
    """The robot restarted: its parameters may have changed, and listing them again
    records them as PARAM_VALUE messages of the new segment. A robot gone again is
    said, and the recording goes on."""
    typer.echo("the robot restarted: new segment, listing its parameters")
    try:
        session.param_list()
    except NoAnswer as exc:
        print(f"groundstation: warning: {exc}", file=sys.stderr)
