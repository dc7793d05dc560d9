"""The commands read chunk by chunk into compact columns: the same results as from the
whole log read at once, on logs of many chunks (an on-board log and a recording)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from analysis.load import load_log
from analysis.load.streamed import compact, load_streamed
from analysis.refilter import LOG_MESSAGES, SENSOR_MESSAGES, refilter
from analysis.summary import SUMMARY_MESSAGES, summarise
from analysis.tune import tune
from protocol.log import stream_log


@pytest.fixture(params=["scenario", "recording"])
def log_path(request: pytest.FixtureRequest) -> Path:
    if request.param == "scenario":
        path: Path = request.getfixturevalue("scenario_log")
    else:
        path = request.getfixturevalue("recording").path
    chunks = sum(1 for _ in stream_log(path, {"BALANCE_STATE": ("time_usec",)}))
    assert chunks > 3, f"{path} has {chunks} chunks: too few to test the joins"
    return path


def _differences(a: object, b: object, at: str = "") -> list[str]:
    """Where two JSON-ready results differ, as printed (NaN equal to itself)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return [
            d
            for k in sorted(a.keys() | b.keys())
            for d in _differences(a.get(k), b.get(k), f"{at}.{k}")
        ]
    if isinstance(a, list | tuple) and isinstance(b, list | tuple) and len(a) == len(b):
        return [
            d
            for i, (x, y) in enumerate(zip(a, b, strict=True))
            for d in _differences(x, y, f"{at}[{i}]")
        ]
    same = json.dumps(a, default=repr) == json.dumps(b, default=repr)
    return [] if same else [f"{at}: {a!r} != {b!r}"]


def _same(a: object, b: object) -> bool:
    differences = _differences(a, b)
    print("\n".join(differences))  # shown when the test fails
    return not differences


def test_streamed_columns_hold_the_values_the_whole_log_reader_reads(log_path) -> None:
    whole = load_log(log_path, SENSOR_MESSAGES)
    streamed = load_streamed(log_path, SENSOR_MESSAGES)
    assert streamed.tables.keys() == whole.tables.keys()
    assert streamed.params == whole.params
    assert streamed.param_changes == whole.param_changes
    assert streamed.channels == whole.channels
    for name, t in whole.tables.items():
        s = streamed.tables[name]
        assert s.columns.keys() == t.columns.keys(), name
        for k, v in t.columns.items():
            if v.dtype == object:
                assert list(s.columns[k]) == list(v), (name, k)
            else:
                assert np.array_equal(s.columns[k].astype(v.dtype), v, equal_nan=True), (name, k)
        assert np.array_equal(s.log_time_ns, t.log_time_ns)
        assert np.array_equal(s.sequence, t.sequence)
    state = streamed.tables["BALANCE_STATE"].columns
    assert state["pitch"].dtype == np.float32  # the wire's float32: half the memory


def test_summary_streamed_equals_the_whole_logs(log_path) -> None:
    assert _same(
        summarise(log_path).as_dict(), summarise(load_log(log_path, SUMMARY_MESSAGES)).as_dict()
    )


def test_a_median_of_float32_reports_is_taken_in_float64(tmp_path: Path) -> None:
    # Two reports whose middle, averaged in float32, rounds the other way at 2 decimals:
    # (1000 + 0.01) / 2 is 500.00499999... in float64 and 500.0050049 in float32.
    from protocol.log import LogWriter

    path = tmp_path / "loop.mcap"
    with LogWriter(path, source="test") as log:
        for k, p99 in enumerate((1000.0, 0.01)):
            fields = {"time_usec": k * 1_000_000, "rate": 200.0, "period_mean": 5000.0}
            fields |= {"period_err_p99": p99, "period_err_max": 1000.0, "load": 10.0}
            log.write_fields("BALANCE_LOOP", fields | {"ticks": 200 * k, "overruns": 0}, k)
    want = round(float(np.median(np.float32([1000.0, 0.01]).astype(np.float64))), 2)
    assert want == 500.0 and round(float(np.median(np.float32([1000.0, 0.01]))), 2) == 500.01
    for log_or_path in (path, load_log(path, SUMMARY_MESSAGES)):
        loop = summarise(log_or_path).telemetry.robot_loop
        assert loop is not None and loop.period_err_p99_median_us == want


def test_refilter_streamed_equals_the_whole_logs(log_path) -> None:
    kw = {"q_bias": 0.0003, "r": 0.2}
    a = refilter(log_path, **kw)
    b = refilter(load_log(log_path, LOG_MESSAGES), **kw)
    assert _same(a.summary(), b.summary())
    for k, v in b.estimate.items():
        assert np.array_equal(a.estimate[k], v, equal_nan=True), k
    assert np.array_equal(a.log_time_ns, b.log_time_ns)
    assert np.array_equal(a.sequence, b.sequence)


@pytest.mark.parametrize("method", ["als", "ml"])
def test_tune_streamed_equals_the_whole_logs(scenario_log, method) -> None:
    a = tune(scenario_log, method, with_surface=False)
    b = tune(load_log(scenario_log, LOG_MESSAGES), method, with_surface=False)
    assert _same(a.as_dict(), b.as_dict())


def test_a_truncated_log_streams_as_it_reads_whole(scenario_log, tmp_path) -> None:
    # No summary to size the columns by: they grow as the chunks come.
    cut = tmp_path / "cut.mcap"
    shutil.copy(scenario_log, cut)
    with open(cut, "r+b") as f:
        f.truncate(cut.stat().st_size * 2 // 3)
    assert _same(summarise(cut).as_dict(), summarise(load_log(cut, SUMMARY_MESSAGES)).as_dict())


def test_a_column_is_narrowed_only_when_float32_holds_it() -> None:
    exact = np.array([0.5, np.nan, float(np.float32(0.1))])
    assert compact(exact).dtype == np.float32
    assert compact(np.array([0.1, 0.2])).dtype == np.float64
    ints = np.arange(3)
    assert compact(ints) is ints


def test_an_integer_column_is_narrowed_and_widened_as_its_values_need() -> None:
    from analysis.load.streamed import _Columns, narrow_int
    from protocol.log.table import Table

    assert narrow_int("mode", np.array([0, 3, 9])).dtype == np.int8
    assert narrow_int("flags", np.array([0, 300])).dtype == np.int16
    assert narrow_int("time_usec", np.array([0, 3])).dtype == np.int64  # a time is scaled

    def chunk(values: list[int]) -> Table:
        n = len(values)
        col = np.array(values, dtype=np.int64)
        return Table("X", {"count": col}, np.arange(n), np.arange(n))

    joined = _Columns(chunk([1, 2]), 0)
    for part in ([1, 2], [3, 70_000], [-5]):
        joined.add(chunk(part))
    out = joined.table().columns["count"]
    assert out.dtype == np.int32 and out.tolist() == [1, 2, 3, 70_000, -5]


@pytest.mark.parametrize("restart", [False, True])
def test_truth_rows_are_matched_alike_with_and_without_a_restart(restart: bool) -> None:
    from protocol.log.segments import match_rows

    rng = np.random.default_rng(3)
    a = np.sort(rng.choice(5000, 800, replace=False)).astype(np.int64)
    b = np.sort(np.concatenate([rng.choice(a, 600, replace=False), rng.choice(5000, 50)]))
    if restart:  # the robot's clock goes back to zero in both tables
        a, b = np.concatenate([a, a[:100]]), np.concatenate([b, b[:80]])
    got = match_rows(a, b)
    # Each row of A: the first row of B with its time in the same boot, or -1.
    boot_a = np.concatenate([[0], np.cumsum(np.diff(a) < 0)])
    boot_b = np.concatenate([[0], np.cumsum(np.diff(b) < 0)])
    want = [
        next((j for j in range(b.size) if b[j] == t and boot_b[j] == e), -1)
        for t, e in zip(a.tolist(), boot_a.tolist(), strict=True)
    ]
    assert got.tolist() == want
    assert (got >= 0).sum() > 500


@pytest.mark.parametrize("case", ["same", "repeat", "restart", "other"])
def test_rows_of_the_same_times_match_as_they_are(case: str) -> None:
    from protocol.log.segments import match_rows, same_rows

    a = np.arange(200_000, dtype=np.int64) * 5000  # longer than a block of the check
    if case == "repeat":
        a[150_000] = a[149_999]
    elif case == "restart":
        a[70_000:] -= a[70_000]
    b = a.copy()
    if case == "other":
        b[-1] += 1
    got = match_rows(a, b)
    assert same_rows(a, b) == (case == "same")
    if case == "same":
        assert got.tolist() == list(range(a.size))
    else:  # as the search finds them
        assert (got[got >= 0] < b.size).all() and got[0] == 0


def test_sequences_are_kept_only_for_the_tables_asked(scenario_log: Path) -> None:
    log = load_streamed(scenario_log, LOG_MESSAGES, sequences=("BALANCE_STATE",))
    whole = load_log(scenario_log, LOG_MESSAGES)
    state, truth = log.tables["BALANCE_STATE"], log.tables["BALANCE_TRUTH"]
    assert np.array_equal(state.sequence, whole.tables["BALANCE_STATE"].sequence)
    assert not truth.sequence.any() and len(truth) == len(whole.tables["BALANCE_TRUTH"])
    none = load_streamed(scenario_log, SUMMARY_MESSAGES, sequences=False)
    assert not any(t.sequence.any() for t in none.tables.values())
