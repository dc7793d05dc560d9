"""``groundstation monitor`` and ``groundstation drive``: the live dashboard and the
keyboard RF remote, on one session with the robot.

Both are thin shells over :class:`groundstation.dashboard.app.Dashboard`. The dashboard
reads its own subscription of the session; everything else that consumes the telemetry
is attached to the same session beside it (:class:`groundstation.consumers.Consumers`):
the recorder with ``--record`` and the Rerun feed with ``--rerun MODE``. Leaving
``drive`` (``q``, Ctrl-C, SIGTERM, a closed terminal, a crash) centres the sticks and,
if the robot is in its MANUAL mode, asks it to hold balance, before the terminal is
given back.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from groundstation.cli.context import Options
from groundstation.cli.paths import check_distinct, check_writable, writing
from groundstation.errors import (
    EXIT_CODES_HELP,
    GroundstationError,
    NoAnswer,
    Refused,
    UsageError,
    report_errors,
)
from groundstation.rerun.mode import OptionalRerunOption

if TYPE_CHECKING:
    from collections.abc import Callable

    from groundstation.dashboard.app import CommandRunner, Dashboard
    from groundstation.dashboard.plane import Plan
    from groundstation.dashboard.transmitter import Transmitter
    from groundstation.rerun.mode import RerunMode
    from groundstation.session import Session
    from protocol.client import Subscription

app = typer.Typer()

RecordOption = Annotated[
    Path | None,
    typer.Option(
        "--record",
        help="Also record the link to this MCAP file, as `groundstation record` does.",
    ),
]


@app.command(epilog=EXIT_CODES_HELP)
@report_errors
def monitor(
    ctx: typer.Context, record: RecordOption = None, rerun: OptionalRerunOption = None
) -> None:
    """Live terminal dashboard: mode, pitch, position, torques, loop timing, link quality,
    the last 10 s of pitch and position, and the robot's messages. q quits.

    The display drops frames when it falls behind, never messages: a recording (in
    another process or with --record) loses nothing, nor does it wait for --rerun's viewer.
    """
    run_live(ctx.obj, record=record, rerun=rerun, drive=False)


@app.command(epilog=EXIT_CODES_HELP)
@report_errors
def drive(
    ctx: typer.Context, record: RecordOption = None, rerun: OptionalRerunOption = None
) -> None:
    """Keyboard RF remote on the live dashboard (the robot's MANUAL mode).

    Hold arrows or WASD to drive and turn; space stops; + and - change the speed, [ and ]
    the turn rate; b balances; x turns the motors off; q quits. With no key for 0.5 s the
    robot holds still; quitting, Ctrl-C, a closed terminal or a crash stop it.
    """
    run_live(ctx.obj, record=record, rerun=rerun, drive=True)


def _need_terminal(command: str) -> None:
    # Textual reads keys from stdin and draws on stderr.
    if not (sys.stdin.isatty() and sys.__stderr__ is not None and sys.__stderr__.isatty()):
        raise UsageError(
            f"{command} needs a terminal on stdin and stderr; `groundstation status --watch`"
            " prints the same values as text"
        )


def command_runner(session: Session) -> CommandRunner:
    """The b and x keys: balance and motors off, as the commands of the same names."""
    from protocol import messages as m

    commands = {"balance": m.Cmd.BALANCE, "motors off": m.Cmd.STOP}

    def run(name: str) -> tuple[bool, str]:
        try:
            session.command(commands[name])
        except (Refused, NoAnswer) as exc:
            return False, str(exc)
        return True, f"{name}: accepted"

    return run


def open_dashboard(
    session: Session, sub: Subscription, *, drive: bool, handle_signals: bool = True
) -> Dashboard:
    """The dashboard on ``session``, shown from ``sub``; with ``drive``, the remote too,
    scaled by the robot's DRV_SPEED and TRN_RATE, its transmitter already streaming
    (stop it with :func:`stop_driving`)."""
    from groundstation.dashboard.app import Dashboard, SessionFeed
    from groundstation.dashboard.remote import Remote
    from groundstation.dashboard.transmitter import Transmitter

    transmitter = None
    if drive:
        remote = Remote(session.param_get("DRV_SPEED"), session.param_get("TRN_RATE"))
        transmitter = Transmitter(remote, session.connection.send, session.target)
    return Dashboard(
        SessionFeed(session, sub),
        url=session.describe(),
        robot_system=session.target,
        transmitter=transmitter,
        commands=command_runner(session) if drive else None,
        plan=plan_loader(session),
        handle_signals=handle_signals,
    )


def plan_loader(session: Session) -> Callable[[], Plan]:
    """What the dashboard calls (on a thread of its own) to draw the robot's mission and
    fence from above: both downloaded and placed about its start."""
    from groundstation.dashboard.plane import Plan
    from groundstation.missions import robot_plan

    def load() -> Plan:
        got = robot_plan(session)
        ids = got.ids
        return Plan(got.waypoints, got.fence, ids.items, ids.mission_id, ids.fence_id)

    return load


def run_live(
    options: Options, *, record: Path | None, rerun: RerunMode | None = None, drive: bool
) -> None:
    """Open the session, attach the consumers, run the dashboard, and stop it all."""
    from groundstation.consumers import Consumers
    from groundstation.session import open_session

    command = "drive" if drive else "monitor"
    fallback = rerun_fallback(command, record)  # where spawn saves without a display
    rrd = None if rerun is None else rerun.file(fallback)
    check_distinct(("--record", record), ("--rerun", rrd))
    check_writable(record, inputs=[options.key])
    check_writable(rrd, inputs=[options.key])
    _need_terminal(command)
    with (
        writing(record) if record is not None else contextlib.nullcontext(),
        open_session(options.connect, options.key, command) as session,
    ):
        # Taken first: what comes while the robot is found is shown and recorded too.
        # Nothing is said while the dashboard holds the terminal.
        consumers = Consumers(session)
        consumers.subscribe(record=record is not None, rerun=rerun is not None)
        view_sub = session.subscribe()
        session.wait_robot()
        transmitter: Transmitter | None = None
        dash: Dashboard | None = None
        try:
            params = session.param_list() if record is not None or rerun is not None else {}
            if record is not None:
                consumers.record(record, source=f"groundstation {command}", params=params)
            if rerun is not None:
                for notice in consumers.stream(
                    rerun,
                    fallback=fallback,
                    name=f"{command} {session.describe()}",
                    params=params,
                ):
                    typer.echo(notice.line, err=notice.err)
            dash = open_dashboard(session, view_sub, drive=drive)
            transmitter = dash.transmitter
            dash.run()
            if dash.outcome.signal == "SIGHUP":
                _terminal_gone()
        finally:
            # Whatever ended it (q, a signal, a crash of the display), the robot first.
            held = stop_driving(session, transmitter, dash) if transmitter is not None else None
            lines = consumers.close()
        for line in lines:
            typer.echo(line)
        if dash.outcome.failure is not None:
            raise NoAnswer(f"{session.describe()}: {dash.outcome.failure}")
        if dash.return_code:
            raise GroundstationError("the dashboard stopped on an internal error (shown above)")
        if held is not None:
            typer.echo(f"drive: {held}")


def rerun_fallback(command: str, record: Path | None) -> Path:
    """Where ``spawn`` saves without a display: beside the recording, else a file named
    after the command and the time in the current folder."""
    if record is not None:
        return record.with_suffix(".rrd")
    return Path(f"{command}-{time.strftime('%Y%m%d-%H%M%S')}.rrd")


def _terminal_gone() -> None:
    """The terminal hung up: what is still said (where the robot was left, a warning)
    goes nowhere, rather than failing on a terminal that is not there."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    for fd in (1, 2):
        os.dup2(devnull, fd)
    os.close(devnull)


def stop_driving(session: Session, transmitter: Transmitter, dash: Dashboard | None) -> str | None:
    """The end of ``drive``, however it came: the sticks centred and sent several
    times, then the robot asked to leave MANUAL (see :func:`leave_manual`)."""
    transmitter.close()
    return None if dash is None else leave_manual(session, dash)


def leave_manual(session: Session, dash: Dashboard) -> str | None:
    """After ``drive``: a robot still in MANUAL (sticks centred, standing still) is asked
    to hold balance, so that the next command (a turn, say) is not refused. Where the
    robot was left, in words."""
    from protocol import messages as m

    snap = dash.take_in()
    mode = snap.mode
    if mode == "MANUAL":
        try:
            session.command(m.Cmd.BALANCE, tries=2, timeout=0.5)
            mode = "BALANCE"
        except (Refused, NoAnswer) as exc:
            print(f"groundstation: warning: sticks centred, but {exc}", file=sys.stderr)
    if snap.x_m is None:
        return None
    yaw = snap.yaw_deg or 0.0
    return f"sticks centred; the robot is at x {snap.x_m:+.3f} m, yaw {yaw:+.1f} deg, {mode}"
