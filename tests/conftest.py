"""Keep every test, and every process a test starts, out of the real home directory; the
seeded randomness every test shares (``seed``, ``rng``); and the longest test files
first, so that the workers of ``make test`` end together."""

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

#: The test files that take longest (as ``make test`` names its slowest tests), longest
#: first. pytest-xdist hands each worker a file at a time in the order collected
#: (``make test`` keeps it with --no-loadscope-reorder; by default it puts the files with
#: the most tests first, and the long end-to-end files, of few tests each, came last and
#: ran alone at the end). These go first, the rest after in their own order.
LONGEST_FIRST = (
    "tests/end_to_end/test_robot_commands.py",
    "tests/end_to_end/test_fence.py",
    "tests/end_to_end/test_line_rate.py",
    "tests/end_to_end/test_faults.py",
    "tests/end_to_end/test_loss.py",
    "tests/groundstation/test_output_paths.py",
    "tests/end_to_end/test_log_download.py",
    "tests/end_to_end/test_missions.py",
    "tests/end_to_end/test_fuzz.py",
    "tests/protocol/test_fuzz_mcap.py",
    "tests/sim_robot/test_sweep_scale.py",
    "tests/sim_robot/test_realtime.py",
    "tests/end_to_end/test_record.py",
    "tests/end_to_end/test_rerun_commands.py",
    "tests/groundstation/test_cli_exit_codes.py",
    "tests/groundstation/test_rerun_log.py",
    "tests/end_to_end/test_drive_terminal.py",
    "tests/end_to_end/test_param_commands.py",
    "tests/analysis/test_cli_log.py",
)
_ROOT = Path(__file__).resolve().parent.parent


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    rank = {name: k for k, name in enumerate(LONGEST_FIRST)}

    def key(item: pytest.Item) -> int:
        try:
            name = item.path.resolve().relative_to(_ROOT).as_posix()
        except ValueError:
            return len(rank)
        return rank.get(name, len(rank))

    items.sort(key=key)  # stable: the order within a file, and of the others, is kept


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
