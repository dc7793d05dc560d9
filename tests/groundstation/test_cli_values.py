"""Numbers on the command line: every float option and argument of every command is
checked as it is parsed (a usage error, exit 2, before any work), and those that travel in
MAVLink must fit a float32 (``goto 1e308`` once packed into a traceback)."""

from __future__ import annotations

import struct
import subprocess
import sys
from collections.abc import Iterator
from typing import Any

import pytest
import typer.main
from typer.testing import CliRunner

from groundstation.cli.main import app, non_finite_given
from groundstation.cli.values import FLOAT32_MAX, finite, fits_float32, float32

runner = CliRunner()

# The values a command's other required parameters take, so that parsing reaches the one
# under test (nothing runs: the refusal comes first).
_REQUIRED = {
    "side": "left",
    "name": "fig11",
    "file": "x.mcap",
    "path": "x.mcap",
    "x": "0",
    "deg": "0",
    "value": "1",
}
# What travels in MAVLink, packed as a float32: each must be checked as one.
MAVLINK_VALUES = {
    ("forward", "speed"), ("forward", "distance"), ("back", "speed"), ("back", "distance"),
    ("turn", "angle"), ("turn", "rate"), ("goto", "x"), ("goto", "speed"), ("pitch", "deg"),
    ("param set", "value"), ("sim reset", "tilt"),
}  # fmt: skip


def _float_params() -> Iterator[tuple[str, Any, Any]]:
    """(command path, command, parameter) for every float parameter of the CLI."""

    def walk(command: Any, path: tuple[str, ...]) -> Iterator[tuple[str, Any, Any]]:
        if hasattr(command, "commands"):
            for name, sub in command.commands.items():
                yield from walk(sub, (*path, name))
            return
        for p in command.params:
            if p.type_descriptor.annotation is float:
                yield " ".join(path), command, p

    yield from walk(typer.main.get_command(app), ())


def _argv(path: str, command: Any, target: Any, text: str) -> list[str]:
    args: list[str] = path.split()
    for p in command.params:
        is_option = bool(p.opts and p.opts[0].startswith("-"))
        if p is target:
            args += [p.opts[0], text] if is_option else [text]
        elif p.required and not is_option:
            args.append(_REQUIRED[p.name])
    return args


FLOATS = list(_float_params())


def test_the_walk_finds_the_commands_floats() -> None:
    found = {(path, p.name) for path, _, p in FLOATS}
    assert found >= MAVLINK_VALUES
    assert len(found) > len(MAVLINK_VALUES) + 10  # times, noises, scenario settings


@pytest.mark.parametrize(("path", "command", "param"), FLOATS, ids=lambda v: str(v)[:30])
def test_every_float_refuses_nan_and_infinity_as_a_usage_error(
    path: str, command: Any, param: Any
) -> None:
    for text in ("nan", "inf", "-inf"):
        result = runner.invoke(app, _argv(path, command, param, text))
        assert result.exit_code == 2, (path, param.name, text, result.output)
        assert result.exception is None or isinstance(result.exception, SystemExit)
        # The one line names the value, whatever checked it first (a range fails on NaN
        # with "should be at most ..."): the console script finds it on the line.
        argv = _argv(path, command, param, text)
        with pytest.raises(typer.BadParameter) as refused:
            app(argv, standalone_mode=False)
        assert refused.value.param.name == param.name
        assert non_finite_given(refused.value, argv) == text


def test_a_number_that_is_not_one_is_named_so_on_its_one_line() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "groundstation.cli", "sysid", "--axis", "pitch", "--magnitude",
         "nan", "--from", "1", "--to", "5", "--duration", "10"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines() == [
        "groundstation: error: Invalid value for '--magnitude': nan is not a finite number"
        " (see --help)"
    ]


@pytest.mark.parametrize(
    ("path", "command", "param"),
    [f for f in FLOATS if (f[0], f[2].name) in MAVLINK_VALUES],
    ids=lambda v: str(v)[:30],
)
def test_every_value_that_travels_in_mavlink_must_fit_a_float32(
    path: str, command: Any, param: Any
) -> None:
    # Typer wraps the callback it is given; the wrapper keeps its name.
    assert (param.callback.__module__, param.callback.__name__) == (float32.__module__, "float32")
    for text in ("1e308", "3.5e38", "1e39", "-1e39"):
        result = runner.invoke(app, _argv(path, command, param, text))
        assert result.exit_code == 2, (path, param.name, text, result.output)
        # The range (min/max) or the float32 check refuses it, never the packing.
        assert result.exception is None or isinstance(result.exception, SystemExit)


def test_the_float32_check_is_what_struct_packs() -> None:
    # The boundary against a second implementation: struct's own float32 packing.
    for v in (0.0, 1.0, -1.0, FLOAT32_MAX, -FLOAT32_MAX, 3.4028235e38, 3.40282357e38, 3.5e38,
              1e39, 1e308, 1e-50):  # fmt: skip
        try:
            struct.pack("<f", v)
            packs = True
        except OverflowError:
            packs = False
        assert fits_float32(v) is packs, v
    assert not fits_float32(float("nan")) and not fits_float32(float("inf"))
    assert finite(None) is None and float32(None) is None and float32(2.5) == 2.5


@pytest.mark.parametrize(
    "argv",
    [["goto", "1e308"], ["goto", "3.5e38"], ["pitch", "1e39"], ["forward", "--distance", "1e39"],
     ["goto", "0", "--speed", "1e39"], ["param", "set", "KF_R", "1e39"]],
    ids=" ".join,
)  # fmt: skip
def test_a_value_beyond_float32_is_one_line_and_status_2(argv: list[str]) -> None:
    # As a user runs it: nothing is sent (no robot is listening on the port), one line.
    proc = subprocess.run(
        [sys.executable, "-m", "groundstation.cli", "--connect", "udpout:127.0.0.1:9", *argv],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert "beyond what MAVLink carries" in lines[0] and "float32" in lines[0], lines[0]
