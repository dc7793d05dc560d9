"""``groundstation log view FILE [--rerun MODE]``: a log in the Rerun viewer.

The ``log`` command group registers it with :func:`register` (``log_view.register(app)``).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from groundstation.errors import report_errors
from groundstation.rerun.mode import SPAWN, RerunMode, RerunOption, SinkKind
from protocol.shutdown import stop_on_signals

if TYPE_CHECKING:
    from collections.abc import Callable

    import rerun.blueprint as rrb

    from groundstation.rerun.offline import LogView
    from groundstation.rerun.sink import Sink

#: How long the sink may take to take a whole log (s): files and loopback viewers take
#: hundreds of thousands of rows a second.
CLOSE_TIMEOUT_S = 30.0


@report_errors
def view(
    file: Annotated[
        Path,
        typer.Argument(
            help="An MCAP log: the robot's on-board log (sim scenario --out, sim serve --log)"
            " or a ground-station recording.",
            show_default=False,
        ),
    ],
    rerun: RerunOption = SPAWN,
) -> None:
    """Show a log in Rerun: pitch, position, yaw, torques, filter, events, the 3D robot."""
    # report_errors gives each error its own status: 2 a file it cannot use, 3 no viewer.
    from groundstation.cli.paths import check_readable, check_writable

    check_readable(file)
    # Without a display, spawn saves FILE.rrd beside the log: an output like any other.
    check_writable(rerun.file(file.with_suffix(".rrd")), inputs=[file])
    _view(file, rerun)


def _view(file: Path, rerun: RerunMode) -> None:
    from groundstation.rerun.offline import load_log, send_log, view_blueprint

    # Without a display, spawn saves FILE.rrd beside the log (the sink's note says so).
    log = load_log(file)
    for note in log.notes:
        print(f"groundstation: note: {note}", file=sys.stderr)

    def send(sink: Sink) -> str:
        return f"{file}: {_describe(send_log(sink, log), log)}"

    show(rerun, view_blueprint(log), file.with_suffix(".rrd"), file.name, send)


def show(
    rerun: RerunMode,
    blueprint: rrb.Blueprint,
    fallback: Path,
    recording_name: str,
    send: Callable[[Sink], str],
    *,
    err: bool = False,
) -> None:
    """Open ``rerun``'s sink, ``send`` to it (it returns what was sent, in words), say
    where it went (on stderr with ``err``), keep a served viewer up until Ctrl-C, and
    close the sink; raises ViewerNotAnswering if the sink did not take it all within
    CLOSE_TIMEOUT_S."""
    from groundstation.rerun.errors import ViewerNotAnswering
    from groundstation.rerun.sink import open_sink

    sink = open_sink(rerun, blueprint=blueprint, fallback=fallback, recording_name=recording_name)
    if sink.note:
        print(f"groundstation: {sink.note}", file=sys.stderr)
    try:
        what = send(sink)
        typer.echo(f"{what} -> {sink.where}", err=err)
        if sink.kind is SinkKind.SERVE:
            typer.echo(f"open {sink.where} in a browser; Ctrl-C stops the server", err=err)
            _wait_for_interrupt()
    finally:
        delivered = sink.close(CLOSE_TIMEOUT_S)
    if not delivered:
        raise ViewerNotAnswering(
            f"{sink.where} did not take everything within {CLOSE_TIMEOUT_S:g} s"
        )


def _describe(sent: dict[str, int], log: LogView) -> str:
    """What was sent: messages per type and the robot time they span."""
    from groundstation.rerun.offline import REQUIRED

    parts = [f"{n:,} {name}" for name, n in sent.items() if n]
    state = log.tables[REQUIRED]
    span = ""
    if state.robot_ns is not None and len(state.robot_ns):
        span = f" over {(state.robot_ns[-1] - state.robot_ns[0]) / 1e9:.1f} s of robot time"
    return ", ".join(parts) + span


def _wait_for_interrupt() -> None:
    """Block until Ctrl-C or SIGTERM, so the served viewer stays up; then return normally."""
    with stop_on_signals() as stop:
        stop.wait()


def register(app: typer.Typer) -> None:
    """Add ``view`` to the ``log`` command group ``app``."""
    app.command("view")(view)
