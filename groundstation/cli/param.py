"""``groundstation param``: list, get, set (verified), save, load and diff parameter files.

Files are MAVProxy's ``.parm`` (``NAME VALUE``) or QGroundControl's ``.params``; both
are read, and ``save`` writes the one its file name says (see
:mod:`groundstation.parmfile`).
"""

from __future__ import annotations

import fnmatch
import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from groundstation.cli.context import Options
from groundstation.cli.paths import check_writable
from groundstation.cli.values import float32
from groundstation.errors import (
    EXIT_CODES_HELP,
    Refused,
    UsageError,
    on_interrupt,
    report_errors,
)

if TYPE_CHECKING:
    from groundstation.parmfile import ParamLine
    from protocol.params import ParamSpec

app = typer.Typer(
    help="The robot's parameters: list, get, set, save, load, diff.", no_args_is_help=True
)

NUMBERS = {"ignore_unknown_options": True}


def _specs() -> dict[str, ParamSpec]:
    """The declarations a robot's parameters are shown and checked by (units, ranges,
    descriptions), in the order a robot lists them: the contract's, which every robot
    implements, with the simulator's own (SIM_...), which only a simulated robot has, in
    their places."""
    from protocol.robot.params import CONTRACT_SPECS
    from sim_robot.params import SIM_SPECS, listing

    return {s.name: s for s in listing(CONTRACT_SPECS, SIM_SPECS)}


def _fmt(value: float) -> str:
    from groundstation.parmfile import format_value

    return format_value(value)


def _options(ctx: typer.Context) -> Options:
    options: Options = ctx.obj
    return options


@app.command("list", epilog=EXIT_CODES_HELP)
@report_errors
def list_(
    ctx: typer.Context,
    pattern: Annotated[
        str, typer.Argument(help="Names to show, a shell pattern (KF_*, *_KP); all by default.")
    ] = "*",
    as_json: Annotated[bool, typer.Option("--json", help="Print as JSON.")] = False,
) -> None:
    """List the robot's parameters with units, ranges and descriptions ('*' marks a value
    that differs from the default)."""
    from groundstation.session import open_session

    options = _options(ctx)
    with open_session(options.connect, options.key, "param list") as session:
        values = session.param_list()
    specs = _specs()
    names = [n for n in values if fnmatch.fnmatchcase(n, pattern.upper())]
    names.sort(key=lambda n: (list(specs).index(n) if n in specs else len(specs), n))
    if not names:
        raise Refused(f"no parameter matches {pattern!r} (of {len(values)})")
    if as_json:
        rows = []
        for n in names:
            spec = specs.get(n)
            row: dict[str, object] = {"name": n, "value": values[n]}
            if spec is not None:
                row.update(
                    default=spec.default,
                    unit=spec.unit,
                    min=spec.minimum,
                    max=spec.maximum,
                    description=spec.description,
                )
            rows.append(row)
        typer.echo(json.dumps(rows, indent=2))
        return
    typer.echo(f"{'NAME':<16} {'VALUE':>11}  {'UNIT':<10} {'RANGE':<20} DESCRIPTION")
    for n in names:
        spec = specs.get(n)
        value = _fmt(values[n])
        if spec is None:
            typer.echo(f"{n:<16} {value:>11}  {'':<10} {'':<20} (not in the declaration)")
            continue
        mark = "*" if _fmt(spec.default) != value else " "
        typer.echo(
            f"{n:<16} {value:>10}{mark}  {spec.unit:<10}"
            f" {spec.describe_range(with_unit=False):<20} {spec.description}"
        )


@app.command("get", epilog=EXIT_CODES_HELP)
@report_errors
def get(
    ctx: typer.Context,
    name: Annotated[str, typer.Argument(help="Parameter name (see `param list`).")],
) -> None:
    """Print one parameter's value as the robot holds it."""
    from groundstation.session import open_session

    options = _options(ctx)
    with open_session(options.connect, options.key, "param get") as session:
        value = session.param_get(name.upper())
    typer.echo(f"{name.upper()} {_fmt(value)}")


@app.command("set", epilog=EXIT_CODES_HELP, context_settings=NUMBERS)
@report_errors
def set_(
    ctx: typer.Context,
    name: Annotated[str, typer.Argument(help="Parameter name (see `param list`).")],
    value: Annotated[
        float, typer.Argument(callback=float32, help="New value, in the parameter's unit.")
    ],
) -> None:
    """Set one parameter, verified: the robot's echo must carry the value (sent again
    every 0.25 s until it comes, for up to 6 s); a refusal exits 1 with the robot's
    reason."""
    from groundstation.session import open_session

    name = name.upper()
    options = _options(ctx)
    with open_session(options.connect, options.key, "param set") as session:
        old = session.param_get(name)  # an unknown name is refused here, with hints
        held = session.param_set(name, value)
    typer.echo(f"{name} {_fmt(held)} (was {_fmt(old)})")


@app.command("save", epilog=EXIT_CODES_HELP)
@report_errors
def save(
    ctx: typer.Context,
    file: Annotated[
        Path, typer.Argument(help="File to write: .params (QGroundControl) or .parm (MAVProxy).")
    ],
) -> None:
    """Save every parameter of the robot to a file."""
    from groundstation.parmfile import write_param_file
    from groundstation.session import open_session

    options = _options(ctx)
    check_writable(file, inputs=[options.key])
    with open_session(options.connect, options.key, "param save") as session:
        values = session.param_list()
        source = session.describe()
    write_param_file(file, values, source=source)
    typer.echo(f"saved {len(values)} parameters to {file}")


def _checked(
    file: Path, lines: list[ParamLine], robot: dict[str, float], system: int
) -> list[tuple[str, float, int]]:
    """The file's (name, value, line), refused whole if any name is unknown to the robot,
    any value outside the declared range, or the file (QGroundControl's) is for another
    vehicle than ``system``, before anything is sent."""
    from protocol.errors import ParamError

    specs = _specs()
    problems: list[str] = []
    for p in lines:
        if p.vehicle is not None and p.vehicle != system:
            raise UsageError(
                f"{file}:{p.line}: the file's parameters are for vehicle {p.vehicle}, the"
                f" robot is vehicle {system}; nothing was sent"
            )
        if p.name not in robot:
            problems.append(f"{file}:{p.line}: the robot has no parameter {p.name}")
            continue
        spec = specs.get(p.name)
        if spec is not None:
            try:
                spec.check(p.value)
            except ParamError as exc:
                problems.append(f"{file}:{p.line}: {exc}")
    if problems:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        raise Refused(f"{problems[0]}{more}; nothing was sent")
    return [(p.name, p.value, p.line) for p in lines]


@app.command("load", epilog=EXIT_CODES_HELP)
@report_errors
def load(
    ctx: typer.Context,
    file: Annotated[
        Path, typer.Argument(help="A .parm (MAVProxy) or .params (QGroundControl) file.")
    ],
    dry_run: Annotated[
        bool, typer.Option("--dry-run", help="Only show what would change.")
    ] = False,
) -> None:
    """Load a parameter file: every value is checked first (the whole file is refused if
    one is out of range), then only the values that differ are set, each verified."""
    from groundstation.parmfile import read_param_file
    from groundstation.session import open_session
    from protocol.services import same_float32

    # Read once (a stream, /dev/stdin, has nothing the second time); a bad line is
    # refused before the robot is asked anything.
    lines = read_param_file(file)
    options = _options(ctx)
    with open_session(options.connect, options.key, "param load") as session:
        robot = session.param_list()
        wanted = _checked(file, lines, robot, session.target)
        changes = [(n, v) for n, v, _ in wanted if not same_float32(robot[n], v)]
        done: list[str] = []
        sent: list[str] = []  # the one sent and not yet confirmed, if any
        with on_interrupt(lambda: _kept_of_load(done, sent, len(changes), dry_run)):
            for name, value in changes:
                verb = "would set" if dry_run else "set"
                typer.echo(f"{verb} {name} {_fmt(robot[name])} -> {_fmt(value)}")
                if not dry_run:
                    sent[:] = [name]
                    session.param_set(name, value)
                    done.append(name)
                    sent.clear()
    same = len(wanted) - len(changes)
    if dry_run:
        typer.echo(f"{len(changes)} would change, {same} already equal (dry run: nothing sent)")
    else:
        typer.echo(f"{len(changes)} changed, {same} already equal, from {file}")


def _kept_of_load(done: list[str], sent: list[str], changes: int, dry_run: bool) -> str:
    """What an interrupted load left on the robot: the changes it confirmed, the one
    sent and not yet confirmed (the robot may have taken it), and the rest, not sent."""
    if dry_run:
        return "nothing was sent (dry run)"
    kept = (
        f"{len(done)} of the {changes} changes set and kept by the robot ({', '.join(done)})"
        if done
        else f"none of the {changes} changes confirmed by the robot"
    )
    if sent:
        kept += f"; {sent[0]} sent, not confirmed (check it with `param get {sent[0]}`)"
    rest = changes - len(done) - len(sent)
    return kept + (f"; the other {rest} not sent" if rest else "")


@app.command("diff", epilog=EXIT_CODES_HELP)
@report_errors
def diff(
    ctx: typer.Context,
    file: Annotated[Path, typer.Argument(help="A .parm or .params file.")],
) -> None:
    """Show where the robot's parameters differ from a file (as float32, what travels)."""
    from groundstation.parmfile import read_param_file
    from groundstation.session import open_session
    from protocol.services import same_float32

    lines = read_param_file(file)
    options = _options(ctx)
    with open_session(options.connect, options.key, "param diff") as session:
        robot = session.param_list()
    in_file = {p.name: p.value for p in lines}
    shown = 0
    for name in sorted(set(robot) | set(in_file)):
        ours, theirs = robot.get(name), in_file.get(name)
        if ours is None:
            typer.echo(f"{name:<16} {'-':>11} {_fmt(theirs or 0.0):>11}  (not on the robot)")
        elif theirs is None:
            typer.echo(f"{name:<16} {_fmt(ours):>11} {'-':>11}  (not in the file)")
        elif not same_float32(ours, theirs):
            typer.echo(f"{name:<16} {_fmt(ours):>11} {_fmt(theirs):>11}")
        else:
            continue
        shown += 1
    typer.echo(f"{shown} difference{'' if shown == 1 else 's'} between the robot and {file}")
