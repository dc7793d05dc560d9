"""The README's parameter table is the declaration's own listing."""

from __future__ import annotations

from pathlib import Path

from groundstation.cli.sim import params_markdown

README = Path(__file__).resolve().parents[2] / "README.md"


def test_readme_parameter_table_matches_the_declaration() -> None:
    text = README.read_text()
    begin, end = "<!-- params:begin -->\n", "\n<!-- params:end -->"
    table = text[text.index(begin) + len(begin) : text.index(end)]
    assert table == params_markdown(), "README is stale: groundstation sim params --markdown"


def test_readme_opens_with_the_two_commands() -> None:
    lines = [ln.strip() for ln in README.read_text().splitlines() if ln.strip()]
    assert lines[1].startswith("make demo") and lines[2].startswith("make test")
