"""Keep every test, and every process a test starts, out of the real home directory; and
the seeded randomness every test shares (``seed``, ``rng``)."""

from __future__ import annotations

import os
import random
import shutil
import tempfile
import zlib
from pathlib import Path

import pytest

_HOME_VARS = (
    ("HOME", ""),
    ("XDG_CONFIG_HOME", ".config"),
    ("XDG_DATA_HOME", ".local/share"),
    ("XDG_CACHE_HOME", ".cache"),
    ("XDG_STATE_HOME", ".local/state"),
    # Where a ground station says which serial device it holds (groundstation.serial_share).
    ("XDG_RUNTIME_DIR", ".run"),
)


def pytest_configure(config: pytest.Config) -> None:
    # One private home for the session: subprocesses inherit it, and matplotlib builds
    # its font cache there once rather than once per test.
    home = Path(tempfile.mkdtemp(prefix="balancebot-test-home-"))
    config.stash[_home_key] = home
    for var, sub in _HOME_VARS:
        path = home / sub
        path.mkdir(parents=True, exist_ok=True)
        os.environ[var] = str(path)
    os.environ["MPLBACKEND"] = "Agg"
    os.environ.pop("GROUNDSTATION_CONNECT", None)


def pytest_unconfigure(config: pytest.Config) -> None:
    home = config.stash.get(_home_key, None)
    if home is not None:
        shutil.rmtree(home, ignore_errors=True)


_home_key = pytest.StashKey[Path]()


@pytest.fixture
def seed(request: pytest.FixtureRequest) -> int:
    """A per-test seed (PROTOCOL_SEED overrides it), printed so a failure shows it."""
    env = os.environ.get("PROTOCOL_SEED")
    value = int(env) if env else zlib.crc32(request.node.nodeid.encode())
    print(f"seed={value} (rerun with PROTOCOL_SEED={value})")
    return value


@pytest.fixture
def rng(seed: int) -> random.Random:
    return random.Random(seed)
