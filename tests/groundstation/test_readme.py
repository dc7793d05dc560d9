"""The README: its parameter table is the declaration's own listing, it opens with the
two commands, and every link and picture of it and of docs/ is there."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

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
