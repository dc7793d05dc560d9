"""The README: its parameter table is the declaration's own listing, it opens with the
two commands, and every link and picture of it and of docs/ is there."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest

from groundstation.cli.sim import params_markdown

README = Path(__file__).resolve().parents[2] / "README.md"


def test_readme_parameter_table_matches_the_declaration() -> None:
    text = README.read_text()
    begin, end = "<!-- params:begin -->\n", "\n<!-- params:end -->"
    table = text[text.index(begin) + len(begin) : text.index(end)]
    assert table == params_markdown(), "README is stale: groundstation sim params --markdown"


def _commands() -> dict[str, list[str]]:
    """Every command of the console script by its words (``log summary``), with its
    options' long names, --help aside."""
    import typer

    from groundstation.cli.main import app

    found: dict[str, list[str]] = {}

    def walk(command: Any, path: list[str], ctx: Any) -> None:
        if hasattr(command, "list_commands"):
            for name in command.list_commands(ctx):
                walk(command.get_command(ctx, name), [*path, name], ctx)
            return
        options = []
        for param in command.params:
            if param.param_type_name == "option":
                longest = max(param.opts, key=len)
                if longest != "--help":
                    options.append(longest)
        found[" ".join(path)] = options

    root = typer.main.get_command(app)
    walk(root, [], root.make_context("groundstation", [], resilient_parsing=True))
    return found


def _table_gaps(doc: Path, heading: str, prefix: str = "") -> list[str]:
    """What the command table of ``doc`` (the first after ``heading``) leaves out: a
    command of the CLI with no row, an option of a command that its rows do not name
    (a row may send the reader to --help instead). ``prefix``: the group a page's table
    leaves unsaid (``log `` in docs/analysis.md)."""
    commands = _commands()
    text = doc.read_text()
    section = text[text.index(heading) :]
    table = section[section.index("| command | does |") :].split("\n\n")[0]
    rows: dict[str, str] = {name: "" for name in commands}
    for line in table.splitlines()[2:]:
        cell = line.split(" | ")[0]
        for segment in re.findall(r"`([^`]*)`", cell):
            words = (prefix + segment).split()
            named = [c for c in commands if words[: len(c.split())] == c.split()]
            if named:
                rows[max(named, key=len)] += cell
    gaps = []
    for name, options in commands.items():
        row = rows[name]
        if not row:
            gaps.append(f"{name}: no row")
        elif "see --help" not in row:
            gaps += [
                f"{name} {option}"
                for option in options
                if not re.search(rf"(?<![\w-]){re.escape(option)}(?![\w-])", row)
            ]
    return gaps


def test_readme_command_table_names_every_command_and_option() -> None:
    """Each command of the CLI has a row that names it, and its rows name each of its
    options (or send the reader to --help): the table is checked against the program,
    not against a copy of it."""
    gaps = _table_gaps(README, "## Command line")
    assert not gaps, "README's command table lacks: " + ", ".join(gaps)


@pytest.mark.parametrize(("page", "prefix"), [("groundstation.md", ""), ("analysis.md", "log ")])
def test_the_docs_command_tables_name_every_option_of_their_commands(
    page: str, prefix: str
) -> None:
    """The pages' own tables cover some of the commands; those they have, they give
    whole."""
    gaps = _table_gaps(README.parent / "docs" / page, "# ", prefix)
    gaps = [gap for gap in gaps if not gap.endswith(": no row")]
    assert not gaps, f"docs/{page}'s command table lacks: " + ", ".join(gaps)


def test_readme_opens_with_the_two_commands() -> None:
    lines = [ln.strip() for ln in README.read_text().splitlines() if ln.strip()]
    assert lines[1].startswith("make demo") and lines[2].startswith("make test")


def _slug(heading: str) -> str:
    """A heading's anchor as Markdown renderers make it: lower case, punctuation dropped,
    spaces as hyphens."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def _anchors(path: Path) -> set[str]:
    text = re.sub(r"(?ms)^```.*?^```", "", path.read_text())
    return {_slug(m) for m in re.findall(r"(?m)^#+ (.+)$", text)}


DOCS = [README, *sorted((README.parent / "docs").glob("*.md"))]


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_every_link_and_picture_of_the_docs_is_there(doc: Path) -> None:
    broken = []
    for target in re.findall(r"\]\(([^)\s]+)\)", doc.read_text()):
        if re.match(r"[a-z]+:", target):
            continue
        file, _, anchor = target.partition("#")
        path = (doc.parent / file).resolve() if file else doc
        if not path.exists():
            broken.append(f"{target}: no such file")
        elif anchor and anchor not in _anchors(path):
            broken.append(f"{target}: no such heading in {path.name}")
    assert not broken, f"{doc.name}: " + "; ".join(broken)


def _between(text: str, name: str) -> str:
    begin, end = f"<!-- {name}:begin -->\n", f"\n<!-- {name}:end -->"
    return text[text.index(begin) + len(begin) : text.index(end)]


@pytest.fixture(scope="module")
def scenario_runs() -> dict[str, Any]:
    """Every scenario run once for the module (lockstep, seeded: a few seconds), with
    the defaults and with the plain cascade docs/robot.md sets beside them."""
    from analysis.scenario_table import scenario_metrics

    return {"defaults": scenario_metrics(), "POS_MODE=1": scenario_metrics({"POS_MODE": 1.0})}


def test_readme_scenario_table_is_what_the_scenarios_give_now(
    scenario_runs: dict[str, Any],
) -> None:
    from analysis.scenario_table import scenarios_markdown

    fresh = scenarios_markdown(scenario_runs["defaults"])
    table = _between(README.read_text(), "scenarios")
    assert table == fresh, "README is stale: groundstation sim scenarios --markdown"


def test_robot_doc_scenario_table_is_what_the_scenarios_give_now(
    scenario_runs: dict[str, Any],
) -> None:
    from analysis.scenario_table import scenarios_markdown

    fresh = scenarios_markdown(
        scenario_runs["defaults"], scenario_runs["POS_MODE=1"], "`POS_MODE=1`"
    )
    table = _between((README.parent / "docs" / "robot.md").read_text(), "scenarios")
    assert table == fresh, (
        "docs/robot.md is stale: groundstation sim scenarios --markdown --beside POS_MODE=1"
    )


def test_the_cli_prints_the_scenario_table_the_docs_hold(scenario_runs: dict[str, Any]) -> None:
    """`sim scenarios --markdown`, as a user runs it, prints the README's table."""
    from typer.testing import CliRunner

    from analysis.scenario_table import scenarios_markdown
    from groundstation.cli.main import app

    result = CliRunner().invoke(app, ["sim", "scenarios", "--markdown"])
    assert result.exit_code == 0, result.output
    assert result.output == scenarios_markdown(scenario_runs["defaults"]) + "\n"


def test_parameter_counts_in_the_docs_are_the_declarations() -> None:
    """Counts of the robot's parameters: the interop checks pass only when a tool lists
    every one (N/N), and the README counts the contract's and the simulator's."""
    from protocol.robot.params import CONTRACT_SPECS
    from sim_robot.params import PARAM_SPECS, SIM_SPECS

    interop = (README.parent / "docs" / "interop.md").read_text()
    claims = re.findall(r"(\d+)/(\d+) parameters", interop)
    claims += [(n, n) for n in re.findall(r"receives all (\d+)", interop)]
    claims += [(n, n) for n in re.findall(r"\((\d+) float parameters\)", interop)]
    assert len(claims) == 4, claims
    assert {int(n) for pair in claims for n in pair} == {len(PARAM_SPECS)}
    readme = README.read_text()
    section = readme[readme.index("## Parameters") : readme.index("<!-- params:begin -->")]
    assert f"({len(CONTRACT_SPECS)} parameters, every" in section
    assert f"with the\n{len(SIM_SPECS)} only the simulator has" in section
    assert f"{len(PARAM_SPECS)} in all" in section


def test_resend_figures_of_help_and_docs_are_the_clients() -> None:
    """What `param set --help`, the robot commands and the docs say about resending is
    what the client does (protocol.client's RESEND_S and ANSWER_DEADLINE_S)."""
    from typer.testing import CliRunner

    from groundstation.cli import robot
    from groundstation.cli.main import app
    from protocol.client import ANSWER_DEADLINE_S, RESEND_S

    said = f"every {RESEND_S:g} s until it comes, for up to {ANSWER_DEADLINE_S:g} s"
    result = CliRunner().invoke(app, ["param", "set", "--help"], env={"COLUMNS": "400"})
    assert said in " ".join(result.output.split())
    assert robot.__doc__ is not None and said in " ".join(robot.__doc__.split())
    docs = " ".join((README.parent / "docs" / "groundstation.md").read_text().split())
    assert f"every {RESEND_S:g} s until it comes or {ANSWER_DEADLINE_S:g} s pass" in docs


def test_the_interop_check_finds_the_docs_mavsdk_example() -> None:
    """`make interop` runs the MAVSDK example of docs/interop.md as it stands: the check
    finds the block, and it is the one the page shows under MAVSDK."""
    from interop.docs_example_check import EXAMPLE_URL, PAGE, example

    code = example()
    assert code is not None and EXAMPLE_URL in code
    assert "from mavsdk" in code and "asyncio.run(main())" in code
    assert f"```python\n{code}```" in PAGE.read_text()
