"""The re-filtered log: every original channel kept, the estimate beside them."""

from __future__ import annotations

import contextlib

import numpy as np
from mcap.reader import make_reader

from analysis.load import load_log
from analysis.refilter import SCHEMA_NAME, TOPIC, refilter, write_refiltered
from protocol.log import read_log


def test_refiltered_log_is_read_by_every_reader(recording, tmp_path) -> None:
    result = refilter(recording.path, q_bias=0.001, r=0.3)
    out = write_refiltered(result, tmp_path / "ref.mcap")
    # The indexed reader of the mcap library: summary, statistics, channels.
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        counts = {
            c.topic: summary.statistics.channel_message_counts[i]
            for i, c in summary.channels.items()
        }
        decoded = [m for _s, _c, m in reader.iter_messages(topics=[TOPIC], log_time_order=True)]
    src = load_log(recording.path)
    for ch in src.channels:
        assert counts[ch.topic] == ch.count, ch.topic
    assert counts[TOPIC] == len(result.time_us) == len(decoded)
    # The streaming reader of the protocol package, and ours.
    info = read_log(out)
    assert not info.truncated and not info.problems
    back = load_log(out)
    est = back.tables[SCHEMA_NAME].columns
    assert np.array_equal(est["time_usec"], result.time_us)
    both = np.isfinite(result.estimate["innovation"])

    def f32(a: np.ndarray) -> np.ndarray:
        return a.astype(np.float32).astype(np.float64)

    # Stored as the log stores every float: the float32 value, exactly.
    assert np.array_equal(est["pitch"], f32(result.estimate["pitch"]))
    assert np.array_equal(est["innovation"][both], f32(result.estimate["innovation"])[both])
    assert np.isnan(est["innovation"][~both]).all()
    # Original tables are unchanged.
    for name, table in src.tables.items():
        for field, col in table.columns.items():
            if col.dtype != object:
                assert np.array_equal(back.tables[name].columns[field], col, equal_nan=True), (
                    name,
                    field,
                )
    assert back.info == src.info and back.params == src.params


def test_refiltering_a_refiltered_log_replaces_its_estimate(scenario_log, tmp_path) -> None:
    first = write_refiltered(refilter(scenario_log, r=0.3), tmp_path / "a.mcap")
    second = write_refiltered(refilter(first, r=0.5), tmp_path / "b.mcap")
    log = load_log(second)
    assert sum(1 for c in log.channels if c.topic == TOPIC) == 1
    again = refilter(scenario_log, r=0.5)
    expected = again.estimate["pitch"].astype(np.float32).astype(np.float64)
    assert np.array_equal(log.tables[SCHEMA_NAME].columns["pitch"], expected)


def test_a_failed_write_leaves_nothing_behind(scenario_log, tmp_path) -> None:
    result = refilter(scenario_log)
    result.path = str(tmp_path / "vanished.mcap")  # the source is gone by write time
    target = tmp_path / "out.mcap"
    with contextlib.suppress(OSError):
        write_refiltered(result, target)
    assert not target.exists() and list(tmp_path.iterdir()) == []
