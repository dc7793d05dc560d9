"""Garbage into a balancing `sim serve` and into the ground station's Connection.

The runs are bench/fuzz.py's, at a tenth of its volume or less (its full runs send
100,000 datagrams each): a robot over UDP with and without signing, its serial line
(a pty) while a ground station uses it, and the ground station receiving garbage from
the robot's address while it lists, sets and commands. Each must survive (still
running, nothing changed, the plant within 2 deg of upright) and count what it got: over
UDP exactly what a second parser, fed the same datagrams, counts; on the serial line
every byte. The last run is bench/fuzz.py's run 6, smaller: bad paths into the commands
that write and read files, each refused or written through as documented. The seed is
printed; ``PROTOCOL_SEED`` sets it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from bench import fuzz


def garbage_was_counted(run: Any) -> None:
    c = run.counted
    assert c["junk_bytes"] > 0 and c["bad_crc"] > 0 and c["unknown_ids"] > 0


@pytest.mark.parametrize("signed", [True, False], ids=["signed", "unsigned"])
def test_datagrams_into_a_balancing_robot_change_nothing(seed: int, signed: bool) -> None:
    run = fuzz.robot_udp(5000 if signed else 3000, seed, signed=signed)
    print(run.line())
    assert run.alive, "sim serve died or stopped reading"
    assert not run.changed
    assert run.worst_pitch_deg < 2.0
    assert run.counted["bytes_in"] == run.bytes_sent  # every datagram reached it
    assert run.counted == run.expected  # ... and was counted as a second parser counts
    garbage_was_counted(run)
    if signed:
        assert run.counted["signing_rejects"] > 0


def test_serial_garbage_while_a_ground_station_uses_the_line(seed: int) -> None:
    run = fuzz.robot_serial(300_000, seed)
    print(run.line())
    assert run.alive and not run.changed and run.worst_pitch_deg < 2.0
    assert run.counted["bytes_in"] == run.bytes_sent + run.other_bytes  # every byte
    garbage_was_counted(run)
    assert run.counted["signing_rejects"] > 0


@pytest.mark.parametrize("signed", [True, False], ids=["signed", "unsigned"])
def test_the_ground_station_takes_garbage_from_the_robot_and_works_on(
    seed: int, signed: bool
) -> None:
    run = fuzz.ground_station(3000, seed, signed=signed)
    print(run.line())
    assert run.alive and not run.changed
    assert run.work_done >= 7  # sets, commands and a whole list, all verified
    assert run.counted["bytes_in"] > run.bytes_sent  # the garbage and the robot's frames
    garbage_was_counted(run)
    if not signed:
        # Each datagram closes its own frames: the garbage is counted as alone.
        for name in ("junk_bytes", "bad_crc", "unknown_ids"):
            assert run.counted[name] == run.expected[name], name


def test_bad_paths_into_the_commands_that_write_and_read_files(seed: int, tmp_path: Path) -> None:
    from bench.fuzz_files import files, scenario_log

    outcome = files(20, seed, scenario_log(tmp_path))
    print(outcome.line())
    assert not outcome.failures, outcome.failures
    assert sum(outcome.cases.values()) == 20


def test_numbers_beyond_float32_on_the_command_line_are_usage_errors() -> None:
    # bench/fuzz.py's run 7, smaller: every value that travels in MAVLink, refused (2).
    tries, failures = fuzz.float32_values(5, 1)
    assert tries >= 50 and failures == [], failures[:5]
