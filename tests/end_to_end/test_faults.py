"""Faults end to end: the robot, the ground station, the serial line, the recorder and the
disk each fail under a running system, and it goes on, loses nothing and stays safe.

The scenarios are bench/faults.py's (real `sim serve` and `groundstation` processes, real
sockets and ptys, the robot watched on a link that sends no heartbeat); the benchmark
repeats them and prints the figures, these run each once and assert the goals: frames
missing from a recording (their MAVLink sequence numbers), the time from a killed drive to
the robot standing still (its own telemetry) against FS_MAN_TIMEOUT, a replugged device
picked up, a killed recording recovered into a file every reader opens, a full disk on a
real 256 KiB filesystem.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader

from analysis.load import load_log
from bench import faults
from protocol import messages as m
from protocol.log import log_records, read_log

Fixture = Callable[..., Any]


@pytest.mark.parametrize("listen", ["udpin:127.0.0.1:0", "tcpin:127.0.0.1:0"], ids=["udp", "tcp"])
def test_a_robot_killed_and_restarted_loses_nothing_the_recorder_received(
    tmp_path: Path, listen: str
) -> None:
    run = faults.robot_restart(tmp_path, listen)
    assert run.segments == 1
    # Inside each segment the robot's sequence numbers run on without a gap (loopback
    # drops nothing), and each holds the seconds of the robot's own time the run waited
    # for (2 s, then 1.5 s) of the 200 Hz stream.
    assert run.gaps == [0, 0], run
    assert min(run.frames) > 300, run
    # The tail: a second receiver of the first robot got nothing the file lacks (the robot
    # may die between its sends to the two: one tick).
    assert run.tail_missing_ms <= 10.0, run


@pytest.mark.parametrize("other_gcs", [False, True], ids=["alone", "with-status-watch"])
def test_a_drive_killed_mid_drive_stops_the_robot(tmp_path: Path, other_gcs: bool) -> None:
    run = faults.drive_kill(tmp_path, other_gcs=other_gcs)
    assert run.speed_m_s > 0.1, "it was not driving when killed"
    assert run.manual_lost and not run.fell
    assert run.to_still_s is not None, "it never stood still"
    # The remote's silence: FS_MAN_TIMEOUT, braking from the speed it had, a margin.
    assert run.man_timeout_s <= run.to_still_s + 0.05
    assert run.to_still_s <= run.still_bound_s, run.to_still_s
    # It holds balance where it stopped, whoever else is connected.
    assert all(s.state.mode == m.BalanceMode.BALANCE for s in run.after[-50:])
    if other_gcs:
        # `status --watch` is a ground station too: its heartbeats keep the link up.
        assert run.to_gcs_lost_s is None
    else:
        # No ground station left: the link-loss failsafe, at FS_GCS_TIMEOUT of silence on
        # the robot's own clock (to the tick, with the text's one decimal).
        assert run.to_gcs_lost_s is not None and run.gcs_silence_s is not None
        assert run.gcs_timeout_s - 0.05 <= run.gcs_silence_s <= run.gcs_timeout_s + 0.06


def test_a_serial_device_unplugged_and_back_is_recorded_again(tmp_path: Path) -> None:
    run = faults.serial_replug(tmp_path)
    assert run.segments == 1 and run.second_part > 100, run
    assert run.pickup_s <= 3.0, run
    # The path now names another node: a second ground station on the same path still
    # finds the recorder's relay rather than the device locked by it.
    assert run.shared, run.status_error


def test_log_recover_makes_a_killed_recording_whole_for_every_reader(
    robot: Fixture, spawn: Fixture, gs: Fixture, tmp_path: Path
) -> None:
    r = robot()
    killed = tmp_path / "killed.mcap"
    rec = spawn(r.url, "record", str(killed))
    rec.wait_for("recording")
    time.sleep(2.0)
    rec.finish(signal.SIGKILL)
    contents = read_log(killed)
    records = log_records(contents)
    assert contents.truncated and records
    # The seeking reader cannot open the killed file: that is why recover exists.
    with open(killed, "rb") as f, pytest.raises(Exception):  # noqa: B017
        list(make_reader(f, validate_crcs=True).iter_messages())

    fixed = tmp_path / "fixed.mcap"
    gs(None, "log", "recover", str(killed), "--out", str(fixed)).ok()
    expected = Counter((x.name, x.log_time_ns, x.sequence) for x in records)

    fixed_contents = read_log(fixed)
    fixed_records = log_records(fixed_contents)
    assert not fixed_contents.truncated and not fixed_contents.corrupt
    assert Counter((x.name, x.log_time_ns, x.sequence) for x in fixed_records) == expected
    # As text, so that a NaN field (BALANCE_LINK's rate not asked) equals itself.
    assert [repr(x.fields) for x in fixed_records] == [repr(x.fields) for x in records]

    log = load_log(fixed)
    assert not log.truncated and not log.problems
    got = Counter(
        (name, t, s)
        for name, table in log.tables.items()
        for t, s in zip(table.log_time_ns.tolist(), table.sequence.tolist(), strict=True)
    )
    assert got == expected

    with open(fixed, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        seen = Counter(
            (ch.topic.removeprefix("/mavlink/"), msg.log_time, msg.sequence)
            for _s, ch, msg in reader.iter_messages(log_time_order=False)
            if ch.topic != "/raw/mavlink"
        )
    assert seen == expected
    assert summary.statistics.message_count == len(records) + contents.raw_frames

    info = json.loads(gs(None, "log", "info", "--json", str(fixed)).ok())
    assert not info["truncated"] and not info["problems"]
    by_name = {c["name"]: c["messages"] for c in info["channels"]}
    for name, count in Counter(x.name for x in records).items():
        assert by_name[name] == count, name


def _mount_command() -> list[str] | None:
    """How this machine gives a process a private tmpfs: as root a mount namespace,
    unprivileged a user namespace too (None if neither works here)."""
    unshare = shutil.which("unshare")
    if unshare is None:
        return None
    base = [unshare, "-m"] if os.geteuid() == 0 else [unshare, "-rm"]
    probe = subprocess.run(
        [*base, "sh", "-c", "mount -t tmpfs -o size=64k tmpfs /mnt"],
        capture_output=True,
        timeout=30,
    )
    return base if probe.returncode == 0 else None


def test_a_full_disk_on_a_small_filesystem(robot: Fixture, gs: Fixture, tmp_path: Path) -> None:
    base = _mount_command()
    if base is None:
        pytest.skip(
            "cannot mount a tmpfs here (neither root nor unshare -rm); the RLIMIT_FSIZE "
            "and /dev/full cases of test_record.py still run"
        )
    r = robot()
    disk = tmp_path / "disk"
    disk.mkdir()
    kept = tmp_path / "kept.mcap"
    # In a mount namespace of its own: a 256 KiB tmpfs over ``disk``, the recorder on it,
    # and the file copied out after the recorder stopped (the mount goes with the namespace).
    script = (
        f'mount -t tmpfs -o size=256k tmpfs "{disk}" && '
        f'"{sys.executable}" -m groundstation.cli --connect "{r.url}" record "{disk}/full.mcap"; '
        f'rc=$?; cp "{disk}/full.mcap" "{kept}"; exit $rc'
    )
    proc = subprocess.run([*base, "sh", "-c", script], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert lines[0].startswith("groundstation: error:") and "disk full" in lines[0], lines[0]
    assert f"{disk}/full.mcap" in lines[0]
    assert 100_000 < kept.stat().st_size <= 256 * 1024

    contents = read_log(kept)
    records = log_records(contents)
    assert contents.truncated and len(records) > 100
    fixed = tmp_path / "fixed.mcap"
    gs(None, "log", "recover", str(kept), "--out", str(fixed)).ok()
    fixed_contents = read_log(fixed)
    fixed_records = log_records(fixed_contents)
    assert not fixed_contents.truncated and not fixed_contents.corrupt
    assert [(x.name, x.sequence) for x in fixed_records] == [(x.name, x.sequence) for x in records]
    with open(fixed, "rb") as f:
        n = sum(1 for _ in make_reader(f, validate_crcs=True).iter_messages())
    assert n == len(records) + contents.raw_frames
    # The robot and the link went on: another command still works.
    gs(r.url, "balance").ok()
