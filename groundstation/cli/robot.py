"""The robot commands, at the top level: ``balance``, ``stop``, ``forward``, ``back``,
``turn``, ``goto``, ``pitch``, ``sysid``, ``rtl``.

Each sends one command, waits for its COMMAND_ACK (sent again every 0.25 s until it
comes, for up to 6 s) and, with ``--wait``, watches the telemetry until the motion is
done (see :mod:`groundstation.motion`), printing its progress: it fails at once (exit 1) when the
robot leaves the motion or a later command replaces it, and within LINK_LOST_S s
(exit 3) when the robot falls silent.
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Callable
from enum import StrEnum
from typing import TYPE_CHECKING, Annotated

import typer

from groundstation.cli.context import Options
from groundstation.cli.values import finite, float32
from groundstation.errors import EXIT_CODES_HELP, UsageError, report_errors

if TYPE_CHECKING:
    from groundstation.motion import Motion

app = typer.Typer()

# Negative numbers (goto -0.4, pitch -5) are values, not options.
NUMBERS = {"ignore_unknown_options": True}

WaitOption = Annotated[
    bool, typer.Option("--wait", help="Also wait until the motion is done, printing progress.")
]
TimeoutOption = Annotated[
    float | None,
    typer.Option(
        "--timeout",
        min=0.1,
        callback=finite,
        help="With --wait: give up after this many seconds (default: the motion's own"
        " duration and 15 s to settle).",
    ),
]


def run_motion(
    ctx: typer.Context, motion: Motion, wait: bool, timeout: float | None = None
) -> None:
    """Send ``motion`` from the top-level options' session and report how it went."""
    from groundstation import motion as motions
    from groundstation.session import open_session

    options: Options = ctx.obj
    with open_session(options.connect, options.key, motion.name) as session:
        if wait and motion.watch is not None:
            typer.echo(f"{motion.name}: sent, waiting until done")
            progress = ProgressPrinter()
            done = motions.run(session, motion, wait=True, timeout=timeout, progress=progress)
            progress.finish()
            typer.echo(f"{motion.name}: done: {done}")
        else:
            motions.run(session, motion, wait=False)
            typer.echo(f"{motion.name}: accepted")


class ProgressPrinter:
    """Progress lines: rewritten in place on a terminal, one per line otherwise."""

    def __init__(self) -> None:
        self.tty = sys.stdout.isatty()
        self.shown = False

    def __call__(self, text: str) -> None:
        if self.tty:
            sys.stdout.write("\r\033[K  " + text)
            sys.stdout.flush()
        else:
            typer.echo("  " + text)
        self.shown = True

    def finish(self) -> None:
        if self.tty and self.shown:
            sys.stdout.write("\r\033[K")
            sys.stdout.flush()


@app.command(epilog=EXIT_CODES_HELP)
@report_errors
def balance(ctx: typer.Context, wait: WaitOption = False, timeout: TimeoutOption = None) -> None:
    """Stand up and hold balance where the robot is (the paper's "upright and balance")."""
    from groundstation import motion

    run_motion(ctx, motion.balance(), wait, timeout)


@app.command(epilog=EXIT_CODES_HELP)
@report_errors
def stop(ctx: typer.Context, wait: WaitOption = False) -> None:
    """Motors off (a robot off its stand falls over)."""
    from groundstation import motion

    run_motion(ctx, motion.stop(), wait)


SpeedOption = Annotated[
    float,
    typer.Option(
        "--speed",
        min=0.01,
        callback=float32,
        help="Speed, m/s (at most the robot's DRV_SPEED_MAX).",
    ),
]
DistanceOption = Annotated[
    float,
    typer.Option(
        "--distance",
        min=0.0,
        callback=float32,
        help="Distance, m, then hold there; 0 drives until the next command.",
    ),
]


DriveWaitOption = Annotated[
    bool,
    typer.Option(
        "--wait",
        help="With --distance: also wait until the robot holds there, printing progress."
        " Without a distance the drive has no end, and --wait is refused (exit 2).",
    ),
]


def run_drive(
    ctx: typer.Context, speed: float, distance: float, wait: bool, timeout: float | None
) -> None:
    """``forward`` and ``back``: a drive by ``distance`` (0: on until the next command)."""
    from groundstation import motion

    drive = motion.drive(speed, distance)
    if wait and drive.watch is None:
        raise UsageError(
            f"{drive.name}: --wait needs --distance: without one the robot drives on until"
            " the next command (balance, or stop)"
        )
    run_motion(ctx, drive, wait, timeout)


@app.command(epilog=EXIT_CODES_HELP)
@report_errors
def forward(
    ctx: typer.Context,
    speed: SpeedOption = 0.3,
    distance: DistanceOption = 0.0,
    wait: DriveWaitOption = False,
    timeout: TimeoutOption = None,
) -> None:
    """Drive forward along a speed- and acceleration-limited position reference."""
    run_drive(ctx, speed, distance, wait, timeout)


@app.command(epilog=EXIT_CODES_HELP)
@report_errors
def back(
    ctx: typer.Context,
    speed: SpeedOption = 0.3,
    distance: DistanceOption = 0.0,
    wait: DriveWaitOption = False,
    timeout: TimeoutOption = None,
) -> None:
    """Drive backwards (as forward, the other way)."""
    run_drive(ctx, -speed, distance, wait, timeout)


class Side(StrEnum):
    left = "left"
    right = "right"


@app.command(epilog=EXIT_CODES_HELP)
@report_errors
def turn(
    ctx: typer.Context,
    side: Annotated[Side, typer.Argument(help="left (counter-clockwise from above) or right.")],
    angle: Annotated[
        float, typer.Option("--angle", min=0.0, max=3600.0, callback=float32, help="Angle, deg.")
    ] = 90.0,
    rate: Annotated[
        float,
        typer.Option(
            "--rate",
            min=0.0,
            max=720.0,
            callback=float32,
            help="Turn rate, deg/s (0: the robot's TRN_RATE).",
        ),
    ] = 0.0,
    wait: WaitOption = False,
    timeout: TimeoutOption = None,
) -> None:
    """Turn on the spot, or while driving (PI rotation loop)."""
    from groundstation import motion

    signed = angle if side is Side.left else -angle
    run_motion(ctx, motion.turn(signed, rate), wait, timeout)


@app.command(epilog=EXIT_CODES_HELP, context_settings=NUMBERS)
@report_errors
def goto(
    ctx: typer.Context,
    x: Annotated[
        float, typer.Argument(callback=float32, help="Target position along the track, m.")
    ],
    speed: Annotated[
        float,
        typer.Option(
            "--speed",
            min=0.0,
            callback=float32,
            help="Speed limit, m/s (0: the robot's DRV_SPEED).",
        ),
    ] = 0.0,
    wait: WaitOption = False,
    timeout: TimeoutOption = None,
) -> None:
    """Go to position x_ref = X (PD position loop), along a shaped reference."""
    from groundstation import motion

    run_motion(ctx, motion.goto(x, speed), wait, timeout)


@app.command(epilog=EXIT_CODES_HELP, context_settings=NUMBERS)
@report_errors
def pitch(
    ctx: typer.Context,
    deg: Annotated[
        float,
        typer.Argument(callback=float32, help="Pitch reference, deg, positive leaning forward."),
    ],
    wait: WaitOption = False,
    timeout: TimeoutOption = None,
) -> None:
    """The paper's pitch-reference mode: theta_ref = DEG with the position loop off."""
    from groundstation import motion

    run_motion(ctx, motion.pitch(deg), wait, timeout)


class SysidAxisName(StrEnum):
    pitch = "pitch"
    position = "position"
    yaw = "yaw"


def _contract_default(field: str) -> float:
    from protocol.robot.params import ContractParams

    return float(getattr(ContractParams(), field))


@app.command(epilog=EXIT_CODES_HELP)
@report_errors
def sysid(
    ctx: typer.Context,
    axis: Annotated[
        SysidAxisName, typer.Option("--axis", help="The reference the chirp is added to.")
    ],
    magnitude: Annotated[
        float,
        typer.Option(
            "--magnitude",
            min=0.0,
            max=45.0,
            callback=float32,
            help="Amplitude: deg for pitch and yaw, m for position.",
        ),
    ],
    f_start: Annotated[
        float,
        typer.Option("--from", min=0.01, max=50.0, callback=float32, help="Start frequency, Hz."),
    ],
    f_stop: Annotated[
        float,
        typer.Option("--to", min=0.01, max=50.0, callback=float32, help="Stop frequency, Hz."),
    ],
    duration: Annotated[
        float,
        typer.Option(
            "--duration",
            min=0.1,
            max=600.0,
            callback=float32,
            help="The sweep, s (SID_T_REC), between the fades.",
        ),
    ],
    fade_in: Annotated[
        float,
        typer.Option(
            "--fade-in", min=0.0, max=60.0, callback=float32, help="Time to full amplitude, s."
        ),
    ] = _contract_default("sid_t_fade_in_s"),
    fade_out: Annotated[
        float,
        typer.Option(
            "--fade-out", min=0.0, max=60.0, callback=float32, help="Time back to zero, s."
        ),
    ] = _contract_default("sid_t_fade_out_s"),
    wait: Annotated[
        bool,
        typer.Option(
            "--wait",
            help="Also wait until the chirp is over, printing progress; a key (on a terminal)"
            " or Ctrl-C aborts it.",
        ),
    ] = False,
) -> None:
    """A logarithmic chirp on the chosen reference while balancing, for `log identify`.

    The robot must hold balance at rest; any other command, off-centre sticks, or a tilt
    beyond SID_TILT_MAX aborts the chirp, and it holds balance there. The on-board log
    and a recording carry what it injected (BALANCE_SYSID)."""
    from groundstation import motion
    from protocol.messages import SysidAxis

    chirp = motion.sysid(
        int(SysidAxis[axis.name.upper()]), magnitude, f_start, f_stop, duration, fade_in, fade_out
    )
    if not wait:
        run_motion(ctx, chirp, wait=False)
        return
    run_chirp(ctx, chirp)


def run_chirp(ctx: typer.Context, chirp: Motion) -> None:
    """``sysid --wait``: the chirp watched to its end; a key on a terminal, or Ctrl-C,
    sends balance, which aborts it."""
    from groundstation import motion as motions
    from groundstation.errors import Refused
    from groundstation.session import open_session

    options: Options = ctx.obj
    with open_session(options.connect, options.key, chirp.name) as session:
        stop_keys = threading.Event()
        aborted = threading.Event()

        def abort() -> None:
            if not aborted.is_set():
                aborted.set()
                session.command(motions.balance().command)

        if sys.stdin.isatty():
            threading.Thread(
                target=_abort_on_key, args=(stop_keys, abort), daemon=True, name="sysid-key"
            ).start()
        typer.echo(f"{chirp.name}: sent, waiting until done (a key or Ctrl-C aborts)")
        progress = ProgressPrinter()
        try:
            done = motions.run(session, chirp, wait=True, progress=progress)
        except KeyboardInterrupt:
            abort()
            progress.finish()
            why = f"{chirp.name}: aborted (Ctrl-C): balance sent, the robot holds"
            raise Refused(why) from None
        except Refused as exc:
            progress.finish()
            if aborted.is_set():
                raise Refused(f"{chirp.name}: aborted (a key): {exc}") from None
            raise
        finally:
            stop_keys.set()
        progress.finish()
        typer.echo(f"{chirp.name}: done: {done}")


def _abort_on_key(stop: threading.Event, abort: Callable[[], None]) -> None:
    """Wait for a key on the terminal (cbreak mode, restored after); then ``abort()``."""
    import select
    import termios
    import tty

    fd = sys.stdin.fileno()
    try:
        saved = termios.tcgetattr(fd)
    except termios.error:
        return
    try:
        tty.setcbreak(fd)
        while not stop.is_set():
            ready, _, _ = select.select([fd], [], [], 0.1)
            if ready:
                sys.stdin.read(1)
                abort()
                return
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)


@app.command(epilog=EXIT_CODES_HELP)
@report_errors
def rtl(ctx: typer.Context) -> None:
    """Return to the start point (MAV_CMD_NAV_RETURN_TO_LAUNCH): turn towards it, drive
    there, hold balance. A mission under way pauses at its current item."""
    from groundstation.session import open_session
    from protocol import messages as m

    options: Options = ctx.obj
    with open_session(options.connect, options.key, "rtl") as session:
        session.command(m.Cmd.NAV_RETURN_TO_LAUNCH)
    typer.echo("rtl: accepted")
