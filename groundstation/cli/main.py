"""The ``groundstation`` console script: the top-level command and its groups.

One file per command group, joined with ``add_typer``. Each command is a thin shell over
a library function; validation lives in the ``Annotated`` signatures.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated

import typer

from groundstation.cli import check as check_cli
from groundstation.cli import fence as fence_cli
from groundstation.cli import live as live_cli
from groundstation.cli import log as log_cli
from groundstation.cli import mission as mission_cli
from groundstation.cli import param as param_cli
from groundstation.cli import record as record_cli
from groundstation.cli import robot as robot_cli
from groundstation.cli import sim as sim_cli
from groundstation.cli import status as status_cli
from groundstation.cli.context import DEFAULT_CONNECT, Options
from groundstation.cli.paths import check_distinct, check_writable, check_writable_folder
from groundstation.errors import (
    EXIT_CODES_HELP,
    EXIT_INTERRUPTED,
    kept_files,
    on_interrupt,
    report_errors,
    take_ctrl_c_outside_the_compiler,
)
from groundstation.rerun.mode import SPAWN, RerunOption
from protocol import signing

app = typer.Typer(
    help="Ground station, simulator and log analyser for the two-wheeled self-balancing robot.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    epilog=EXIT_CODES_HELP,
)
# The robot commands, status and record are top-level commands; the groups have names.
app.add_typer(robot_cli.app)
app.add_typer(status_cli.app)
app.add_typer(check_cli.app)
app.add_typer(record_cli.app)
app.add_typer(live_cli.app)
app.add_typer(param_cli.app, name="param")
app.add_typer(mission_cli.app, name="mission")
app.add_typer(fence_cli.app, name="fence")
app.add_typer(sim_cli.app, name="sim")
app.add_typer(log_cli.app, name="log")


@app.callback()
def top(
    ctx: typer.Context,
    connect: Annotated[
        str,
        typer.Option(
            "--connect",
            envvar="GROUNDSTATION_CONNECT",
            help="Robot link: udpout:HOST:PORT, udpin:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT"
            " or DEVICE,BAUD.",
        ),
    ] = DEFAULT_CONNECT,
    key: Annotated[
        Path | None,
        typer.Option("--key", help="32-byte signing key file (see `groundstation keygen`)."),
    ] = None,
) -> None:
    """Drive the robot, watch and record its telemetry, analyse its logs."""
    ctx.obj = Options(connect=connect, key=key)


@app.command()
@report_errors
def keygen(
    file: Annotated[Path, typer.Argument(help="Where to write the new key (mode 0600).")],
) -> None:
    """Write a new random 32-byte MAVLink signing key."""
    check_writable(file)  # an existing file is refused by write_key, never overwritten
    signing.write_key(file)
    typer.echo(f"wrote signing key {file}")


@app.command()
@report_errors
def demo(
    out: Annotated[
        Path, typer.Option("--out", help="Folder for the demo's logs and figures.")
    ] = Path("demo-out"),
    rerun: RerunOption = SPAWN,
) -> None:
    """Run the end-to-end demo: simulator, recording, Rerun, analysis.

    The scripted session streams to Rerun as it is recorded: spawn (the default) opens
    the viewer, or without a display saves OUT/recording.rrd and says where.
    """
    from groundstation.demo import run_demo

    check_distinct(("--out", out), ("--rerun", rerun.file(out / "recording.rrd")))
    check_writable_folder(out)
    with on_interrupt(lambda: kept_files(sorted(out.iterdir())) if out.is_dir() else "nothing"):
        run_demo(out, rerun)


def _non_finite(text: str) -> bool:
    try:
        return not math.isfinite(float(text))
    except ValueError:
        return False


def non_finite_given(exc: Exception, argv: Sequence[str]) -> str | None:
    """The NaN or infinity a refused number was given as, or None. Typer checks an
    option's range before anything of ours sees the value, and NaN fails every
    comparison, so ``--magnitude nan`` is refused with "should be at most 45": the one
    line should name what is wrong instead."""
    param = getattr(exc, "param", None)
    descriptor = getattr(param, "type_descriptor", None)
    if param is None or getattr(descriptor, "annotation", None) is not float:
        return None
    opts = [o for o in param.opts if o.startswith("-")]
    if opts:
        for i, arg in enumerate(argv):
            for opt in opts:
                if arg == opt and i + 1 < len(argv) and _non_finite(argv[i + 1]):
                    return argv[i + 1]
                if arg.startswith(opt + "=") and _non_finite(arg[len(opt) + 1 :]):
                    return arg[len(opt) + 1 :]
        return None
    # An argument: the one non-finite word on the line that is not an option's.
    words = [a for i, a in enumerate(argv) if _non_finite(a) and not argv[i - 1].startswith("-")]
    return words[0] if len(words) == 1 else None


def main() -> None:
    """The console script: usage errors too become one line on stderr."""
    take_ctrl_c_outside_the_compiler()
    try:
        code = app(standalone_mode=False)
    except (KeyboardInterrupt, typer.Abort):  # Ctrl-C before a command began (click's Abort)
        print("groundstation: interrupted; nothing was done", file=sys.stderr)
        sys.exit(EXIT_INTERRUPTED)
    except typer.TyperException as exc:
        given = non_finite_given(exc, sys.argv[1:])
        if given is not None:
            exc.message = f"{given} is not a finite number"
        format_message = getattr(exc, "format_message", None)
        message = format_message() if format_message else str(exc)
        if type(exc).__name__ == "NoArgsIsHelpError":
            # A group called without a command: its help, as usual.
            print(message, file=sys.stderr)
        else:
            print(f"groundstation: error: {message} (see --help)", file=sys.stderr)
        sys.exit(int(getattr(exc, "exit_code", 2)))
    sys.exit(code if isinstance(code, int) else 0)
