"""``groundstation monitor`` and ``groundstation drive``: the live dashboard and the
keyboard RF remote, on one session with the robot.

Both are thin shells over :class:`groundstation.dashboard.app.Dashboard`. The dashboard
reads its own subscription of the session; everything else that consumes the telemetry
is attached to the same session beside it (:class:`Consumers`): the recorder with
``--record`` and the Rerun feed with ``--rerun MODE``. Leaving ``drive`` (``q``, Ctrl-C,
SIGTERM, a closed terminal, a crash) centres the sticks and, if the robot is in its
MANUAL mode, asks it to hold balance, before the terminal is given back.
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from groundstation.cli.context import Options
from groundstation.cli.paths import check_writable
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
    from collections.abc import Mapping

    from groundstation.cli.rerun_stream import RerunStream
    from groundstation.dashboard.app import CommandRunner, Dashboard
    from groundstation.dashboard.transmitter import Transmitter
    from groundstation.recorder import Recorder
    from groundstation.rerun.mode import RerunMode
    from groundstation.session import Consumer, Pump, Session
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


class Consumers:
    """What consumes the session's telemetry beside the dashboard, each from its own
    queue on its own thread: the recorder (``--record``, :meth:`record`) and the Rerun
    feed (``--rerun MODE``, :meth:`stream`); any other with :meth:`attach`."""

    def __init__(self, session: Session):
        self.session = session
        self.pumps: list[tuple[str, Pump]] = []
        self.recorder: Recorder | None = None
        self.record_path: Path | None = None
        self.rerun: RerunStream | None = None

    def attach(self, consumer: Consumer, name: str, sub: Subscription | None = None) -> Pump:
        """Run ``consumer`` on its own thread, fed every message (from ``sub`` if given)."""
        pump = self.session.attach(consumer, name, sub=sub)
        self.pumps.append((name, pump))
        return pump

    def record(
        self, path: Path, sub: Subscription, source: str, params: Mapping[str, float]
    ) -> None:
        """Record to ``path`` as ``record`` does, from ``sub`` (taken before the robot
        was first heard, so the recording misses nothing); ``params``: the robot's, as
        listed at the start."""
        from groundstation.recorder import Recorder, open_recording

        session = self.session
        writer = open_recording(
            path, source=source, params=dict(params), metadata={"url": session.describe()}
        )

        def relist(_: int) -> None:
            # A robot restart: list its parameters into the new segment, off the pump.
            threading.Thread(target=self._relist, name="relist", daemon=True).start()

        self.recorder = Recorder(writer, robot_system=session.target, on_segment=relist, path=path)
        self.record_path = path
        self.attach(self.recorder, "recorder", sub=sub)

    def stream(
        self,
        mode: RerunMode,
        sub: Subscription,
        *,
        fallback: Path,
        name: str,
        params: Mapping[str, float],
    ) -> None:
        """Stream to Rerun as ``record --rerun`` does, from ``sub`` (taken with the
        recorder's); says where the data goes."""
        from groundstation.cli import rerun_stream

        self.rerun = rerun_stream.start(
            self.session, mode, sub, fallback=fallback, recording_name=name, params=params
        )

    def _relist(self) -> None:
        # The recording goes on if the robot is gone again.
        with contextlib.suppress(GroundstationError):
            self.session.param_list()

    def close(self) -> list[str]:
        """Stop every consumer: feed what is queued, then close it (the recorder
        finishes its file); lines for the user. A consumer that failed raises its error
        once all are stopped."""
        lines: list[str] = []
        error: BaseException | None = None
        for name, pump in self.pumps:
            pump.stop()
            if pump.consumer is self.recorder and self.recorder is not None:
                self.recorder.close(dropped=pump.dropped)
                if pump.error is None:
                    summary = self.recorder.summary(pump.dropped)
                    lines.append(f"recorded {summary} -> {self.record_path}")
            else:
                pump.consumer.close()
                if pump.dropped:
                    lines.append(f"{name}: {pump.dropped} messages dropped behind it")
            error = error or pump.error
        self.pumps.clear()
        if self.rerun is not None:
            lines.append(self.rerun.close())
            self.rerun = None
        if error is not None:
            raise error
        return lines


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
        handle_signals=handle_signals,
    )


def run_live(
    options: Options, *, record: Path | None, rerun: RerunMode | None = None, drive: bool
) -> None:
    """Open the session, attach the consumers, run the dashboard, and stop it all."""
    from groundstation.cli import rerun_stream
    from groundstation.session import open_session

    command = "drive" if drive else "monitor"
    _need_terminal(command)
    if record is not None:
        check_writable(record)
    with open_session(options.connect, options.key, command) as session:
        # Taken first: what comes while the robot is found is shown and recorded too.
        # The feed's first (it imports rerun, which takes a while), then the others at
        # once: they see the same messages.
        rerun_sub = rerun_stream.subscribe(session, rerun)
        view_sub = session.subscribe()
        record_sub = session.subscribe() if record is not None else None
        session.wait_robot()
        consumers = Consumers(session)
        transmitter: Transmitter | None = None
        dash: Dashboard | None = None
        try:
            params = session.param_list() if record is not None or rerun is not None else {}
            if record is not None and record_sub is not None:
                consumers.record(record, record_sub, f"groundstation {command}", params)
            if rerun is not None and rerun_sub is not None:
                consumers.stream(
                    rerun,
                    rerun_sub,
                    fallback=rerun_fallback(command, record),
                    name=f"{command} {session.describe()}",
                    params=params,
                )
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
