"""The replay a block of rows at a time equals the replay of the whole log at once."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.load import load_log
from analysis.load.streamed import load_streamed
from analysis.refilter import LOG_MESSAGES
from analysis.replay import OUT_KEYS, check_replay, filter_log, fold, fold_blocks


def _whole(fl, **kw) -> np.ndarray:
    [(lo, hi, out)] = list(fold_blocks(fl, block=len(fl), **kw))
    assert (lo, hi) == (0, len(fl))
    return out.copy()


def _joined(fl, block: int, **kw) -> np.ndarray:
    parts, ends = [], []
    for lo, hi, out in fold_blocks(fl, block=block, **kw):
        assert lo == (ends[-1] if ends else 0) and hi - lo <= block
        parts.append(out.copy())
        ends.append(hi)
    assert ends[-1] == len(fl)
    return np.concatenate(parts, axis=1)


def _straddling(fl, near: int) -> int:
    """The first block size from ``near`` up whose boundaries fall where a boundary could
    break the fold: the parameter change inside a block, a segment starting inside one,
    and a segment spanning one. Where the events fall depends on what the recording
    caught, so the sizes are chosen from the recording rather than fixed."""
    starts = [s.start for s in fl.segments]
    change = int(np.flatnonzero(np.diff(fl.r) != 0)[0]) + 1
    for block in range(near, len(fl)):
        if (
            change % block != 0
            and any(s % block for s in starts[1:])
            and any(s.start // block != (s.stop - 1) // block for s in fl.segments)
        ):
            return block
    raise AssertionError(f"no block size from {near} straddles the recording's events")


@pytest.mark.parametrize("near", [1, 7, 333, 500])
def test_blocks_carry_the_state_across_restarts_gaps_and_parameter_changes(
    recording, near: int
) -> None:
    fl = filter_log(load_log(recording.path))
    # The log has what a block boundary could break: segments after gaps and a robot
    # restart, restarts of the filter, and a parameter changed mid-run; the block sizes
    # put boundaries inside segments and next to each of them (one row a block: every
    # row is a boundary).
    assert len(fl.segments) > 10 and fl.startup_resets >= 1
    assert np.any(np.diff(fl.r) != 0)
    block = 1 if near == 1 else _straddling(fl, near)
    assert block < len(fl) // 2  # more than one block
    for kw in ({}, {"q_angle": 0.002, "q_bias": 0.0003, "r": 0.2}):
        assert np.array_equal(_joined(fl, block, **kw), _whole(fl, **kw), equal_nan=True)


@pytest.mark.parametrize("block", [5, 1000])
def test_the_replay_check_by_blocks_is_that_of_the_whole_fold(recording, block: int) -> None:
    fl = filter_log(load_log(recording.path))
    out = _whole(fl)
    dp = np.abs(out[0] - fl.seed[0])
    db = np.abs(out[1] - fl.seed[1])
    check = check_replay(fl, block=block)
    assert check == check_replay(fl, block=len(fl))
    assert check.max_pitch_diff_rad == float(np.nanmax(dp))
    for s in check.segments:
        seg = s.segment
        assert s.max_pitch_diff_rad == float(np.nanmax(dp[seg.start : seg.stop]))
        assert s.max_bias_diff_rad_s == float(np.nanmax(db[seg.start : seg.stop]))


def test_fold_keeps_what_is_asked_in_the_precision_asked(recording) -> None:
    fl = filter_log(load_log(recording.path))
    full = fold(fl, r=0.2)
    some = fold(fl, r=0.2, keys=("pitch", "S"), float32=("S",))
    assert set(some) == {"pitch", "S"} and some["S"].dtype == np.float32
    assert np.array_equal(some["pitch"], full["pitch"])
    assert np.array_equal(some["S"], full["S"].astype(np.float32), equal_nan=True)
    assert set(full) == set(OUT_KEYS)


def test_the_compact_replay_equals_the_float64_one(recording) -> None:
    """The streamed loader's float32 columns and one-byte modes, the parameters held as one
    value: the replay reads them as float64 and gives the same numbers."""
    wide = filter_log(load_log(recording.path, LOG_MESSAGES))
    narrow = filter_log(load_streamed(recording.path, LOG_MESSAGES), consume=True)
    assert narrow.seed.dtype == np.float32 and narrow.mode.dtype == np.int8
    assert wide.seed.dtype == np.float64
    assert np.array_equal(narrow.action, wide.action)
    assert np.array_equal(narrow.unexplained, wide.unexplained)
    for name in ("q_angle", "q_bias", "r", "p0"):
        assert np.array_equal(getattr(narrow, name), getattr(wide, name))
    assert not narrow.q_angle.flags.writeable  # never changed: one value, no row of its own
    assert narrow.r.flags.writeable  # changed mid-run: a value per row
    assert np.array_equal(_joined(narrow, 999), _whole(wide), equal_nan=True)
    assert check_replay(narrow) == check_replay(wide)
