"""The packages' layering, read from their own imports: protocol at the bottom,
sim_robot on it, analysis on both, groundstation on all three. Nothing imports a package
above its own, lazily inside a function or not, so that a real robot's firmware can take
``protocol`` alone and the analyser runs without the ground station."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Each package and the project's packages it may import.
ALLOWED = {
    "protocol": set(),
    "sim_robot": {"protocol"},
    "analysis": {"protocol", "sim_robot"},
    "groundstation": {"protocol", "sim_robot", "analysis"},
}


def project_imports(path: Path) -> list[tuple[int, str]]:
    """(line, top-level package) of every import of one of the project's packages."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        else:
            continue
        found += [(node.lineno, n.split(".")[0]) for n in names if n.split(".")[0] in ALLOWED]
    return found


def test_the_reader_finds_imports_of_every_form(tmp_path: Path) -> None:
    path = tmp_path / "probe.py"
    path.write_text(
        "import protocol.messages\nfrom analysis.load import x\n"
        "def f():\n    import groundstation.cli as c\n    from . import y\n",
        encoding="utf-8",
    )
    assert project_imports(path) == [(1, "protocol"), (2, "analysis"), (4, "groundstation")]


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_no_package_imports_one_above_it(package: str) -> None:
    wrong = [
        f"{path.relative_to(ROOT)}:{line} imports {name}"
        for path in sorted((ROOT / package).rglob("*.py"))
        for line, name in project_imports(path)
        if name != package and name not in ALLOWED[package]
    ]
    assert wrong == []
