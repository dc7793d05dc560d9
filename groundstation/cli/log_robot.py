"""``groundstation log list|download|erase``: the robot's on-board logs, through --connect.

The ``log`` command group registers them with :func:`register`. The work is
:mod:`groundstation.onboard_logs`'; these are its shells.
"""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path
from typing import Annotated

import typer

from groundstation.cli.context import Options
from groundstation.cli.paths import check_writable
from groundstation.cli.progress import download_bar
from groundstation.errors import EXIT_CODES_HELP, Interrupted, UsageError, report_errors


@report_errors
def list_(ctx: typer.Context) -> None:
    """The robot's on-board logs (MAVLink's log protocol): id, start, size.

    Ids run 1.. oldest first and shift when old logs are removed. While the robot is
    armed its newest log is being written, and is marked so.
    """
    from groundstation.onboard_logs import list_logs
    from groundstation.session import open_session

    options: Options = ctx.obj
    with open_session(options.connect, options.key, "log list") as session:
        listing = list_logs(session)
    if not listing.entries:
        typer.echo("no logs on the robot")
        return
    rows = [["id", "start (UTC)", "bytes", ""]]
    for e in listing.entries:
        start = datetime.fromtimestamp(e.time_utc, UTC).strftime("%Y-%m-%d %H:%M:%S")
        note = "being written (the robot is armed)" if e.id == listing.writing_id else ""
        rows.append([str(e.id), start, str(e.size), note])
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    for r in rows:
        typer.echo("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip())


@report_errors
def download(
    ctx: typer.Context,
    log_id: Annotated[
        int | None,
        typer.Argument(
            help="The log's id (see `log list`); or --latest.", min=1, show_default=False
        ),
    ] = None,
    latest: Annotated[bool, typer.Option("--latest", help="The newest finished log.")] = False,
    out: Annotated[
        Path | None,
        typer.Option("--out", help="Where to write it (default log-YYYYmmdd-HHMMSS.mcap)."),
    ] = None,
    unfinished: Annotated[
        bool,
        typer.Option("--unfinished", help="Also the log being written: what it holds when listed."),
    ] = False,
) -> None:
    """Download an on-board log over MAVLink's log protocol, checked and resumable.

    The file grows as OUT.part; the same command again resumes it, after checking it is
    still the same log (start time and size: ids shift when old logs are removed).
    Missing blocks are asked for again; the result is checked complete and opened as a
    log before it is renamed to OUT. A robot that is armed serves its finished logs too,
    pacing them to its line, so its control loop keeps its period.
    """
    from groundstation.onboard_logs import default_name, list_logs
    from groundstation.onboard_logs import download as fetch
    from groundstation.onboard_logs.partial import partial_paths
    from groundstation.onboard_logs.transfer import choose
    from groundstation.session import open_session

    if (log_id is None) == (not latest):
        raise UsageError("give a log id or --latest (not both)")
    if out is not None:
        # Before the robot is asked anything: an output that cannot be written.
        check_writable(out, partial_paths(out)[0])
    options: Options = ctx.obj
    with open_session(options.connect, options.key, "log download") as session:
        listing = list_logs(session)
        entry = choose(listing, log_id, unfinished=unfinished)
        target = out if out is not None else default_name(entry)
        if target.exists():
            raise UsageError(f"{target} exists: remove it, or give another --out")
        part, _ = partial_paths(target)
        check_writable(part)
        if listing.armed:
            typer.echo(
                f"note: the robot is armed: its newest log ({listing.writing_id}) is being"
                " written; the download runs beside its control loop, paced to its line",
                err=True,
            )
        try:
            with download_bar(f"log {entry.id}") as bar:
                done = fetch(session, entry, target, listing, progress=bar, unfinished=unfinished)
        except KeyboardInterrupt:
            raise Interrupted(
                f"kept {part}: run the same command again to resume"
                if part.exists()
                else "nothing was written"
            ) from None
    moved = f" (it was log {done.moved_from}: older logs were removed)" if done.moved_from else ""
    resumed = f", resumed at {done.resumed_from} bytes" if done.resumed_from else ""
    typer.echo(
        f"downloaded log {done.entry.id}{moved} to {done.path}: {done.entry.size} bytes"
        f"{resumed}, {done.rate_bytes_s / 1000:.0f} kB/s, {done.requests} requests;"
        f" opened as a log of {done.messages} messages"
        + (" (unfinished: it was being written)" if done.truncated else "")
    )


@report_errors
def erase(ctx: typer.Context) -> None:
    """Erase the robot's finished on-board logs (the log being written stays)."""
    from groundstation.onboard_logs import erase as erase_logs
    from groundstation.session import open_session

    options: Options = ctx.obj
    with open_session(options.connect, options.key, "log erase") as session:
        erased, left = erase_logs(session)
    typer.echo(f"erased {erased} logs" + (f"; {left} being written stays" if left else ""))


def register(app: typer.Typer) -> None:
    app.command("list", epilog=EXIT_CODES_HELP)(list_)
    app.command("download", epilog=EXIT_CODES_HELP)(download)
    app.command("erase", epilog=EXIT_CODES_HELP)(erase)
