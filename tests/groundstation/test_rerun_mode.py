"""The ``--rerun MODE`` parser: every form it accepts, and one clear line for each it refuses."""

from __future__ import annotations

from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from groundstation.rerun.errors import RerunError
from groundstation.rerun.mode import (
    DEFAULT_VIEWER_URL,
    DEFAULT_WEB_PORT,
    SPAWN,
    RerunMode,
    RerunOption,
    SinkKind,
    parse_rerun_mode,
    viewer_address,
)


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("spawn", SPAWN),
        ("SPAWN", SPAWN),
        ("connect", RerunMode(SinkKind.CONNECT, url=DEFAULT_VIEWER_URL)),
        ("connect=9877", RerunMode(SinkKind.CONNECT, url="rerun+http://127.0.0.1:9877/proxy")),
        (
            "connect=10.0.0.5:9876",
            RerunMode(SinkKind.CONNECT, url="rerun+http://10.0.0.5:9876/proxy"),
        ),
        (
            "connect=rerun+https://viewer.example:443/proxy",
            RerunMode(SinkKind.CONNECT, url="rerun+https://viewer.example:443/proxy"),
        ),
        ("serve", RerunMode(SinkKind.SERVE, web_port=DEFAULT_WEB_PORT)),
        ("serve=0", RerunMode(SinkKind.SERVE, web_port=0)),
        ("serve=8080", RerunMode(SinkKind.SERVE, web_port=8080)),
    ],
)
def test_accepted_forms(text: str, expected: RerunMode) -> None:
    assert parse_rerun_mode(text) == expected
    # The canonical text parses back to the same mode (what --help and reports show).
    assert parse_rerun_mode(str(expected)) == expected


def test_save_takes_an_rrd_in_an_existing_folder(tmp_path: Path) -> None:
    mode = parse_rerun_mode(f"save={tmp_path / 'run.rrd'}")
    assert mode == RerunMode(SinkKind.SAVE, path=tmp_path / "run.rrd")
    assert parse_rerun_mode(str(mode)) == mode


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("", "unknown Rerun mode"),
        ("show", "unknown Rerun mode 'show': use spawn, connect[=URL], save=FILE.rrd or serve"),
        ("spawn=1", "spawn takes no value"),
        ("save", "save needs a file"),
        ("save=", "save needs a file"),
        ("save=run.mcap", "a Rerun recording is a .rrd file"),
        ("save=/no/such/folder/run.rrd", "no folder /no/such/folder"),
        ("connect=", "connect= needs a viewer URL"),
        ("connect=70000", "port must be a number in 1..65535"),
        ("connect=localhost", "use HOST:PORT"),
        ("connect=host:port", "port must be a number"),
        ("connect=http://127.0.0.1:9876/proxy", "the scheme must be one of rerun://"),
        ("connect=rerun+http://127.0.0.1:9876/", "its path must be /proxy"),
        ("connect=rerun+http://127.0.0.1:99999/proxy", "the port is not a number in 1..65535"),
        ("serve=web", "serve: port must be a number in 0..65535"),
    ],
)
def test_refused_forms_say_why(text: str, says: str) -> None:
    with pytest.raises(RerunError) as err:
        parse_rerun_mode(text)
    message = str(err.value)
    assert says in message
    assert err.value.exit_code == 2
    assert "\n" not in message


def test_viewer_address_of_each_url_form() -> None:
    assert viewer_address(DEFAULT_VIEWER_URL) == ("127.0.0.1", 9876)
    assert viewer_address("rerun+https://viewer.example/proxy") == ("viewer.example", 443)
    assert viewer_address(parse_rerun_mode("connect=10.1.2.3:5000").url) == ("10.1.2.3", 5000)


def _app() -> typer.Typer:
    app = typer.Typer()

    @app.command()
    def run(rerun: RerunOption = SPAWN) -> None:
        typer.echo(f"mode {rerun}")

    return app


def test_the_typer_option_parses_and_defaults_to_spawn(tmp_path: Path) -> None:
    runner = CliRunner()
    assert runner.invoke(_app(), []).output.strip() == "mode spawn"
    out = runner.invoke(_app(), ["--rerun", f"save={tmp_path / 'a.rrd'}"]).output
    assert out.strip() == f"mode save={tmp_path / 'a.rrd'}"


def test_the_typer_option_refuses_a_bad_value_as_a_usage_error() -> None:
    result = CliRunner().invoke(_app(), ["--rerun", "bogus"])
    assert result.exit_code == 2
    assert "unknown Rerun mode 'bogus'" in result.output
