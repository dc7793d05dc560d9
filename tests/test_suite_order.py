"""The longest test files go first (tests/conftest.py): each one named is there, and the
collection starts with them in that order."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.conftest import LONGEST_FIRST

ROOT = Path(__file__).resolve().parent.parent


def test_each_file_named_longest_is_a_test_file() -> None:
    assert len(set(LONGEST_FIRST)) == len(LONGEST_FIRST)
    for name in LONGEST_FIRST:
        assert (ROOT / name).is_file(), name


def test_the_collection_starts_with_the_longest_files(request: pytest.FixtureRequest) -> None:
    session = request.session
    seen: list[str] = []
    for item in session.items:
        name = item.path.resolve().relative_to(ROOT).as_posix()
        if not seen or seen[-1] != name:
            seen.append(name)
    collected = [n for n in LONGEST_FIRST if n in seen]
    # Run alone (a part of the suite), only the files collected are ordered.
    assert seen[: len(collected)] == collected
