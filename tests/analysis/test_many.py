"""The folder commands on a real Dask cluster agree with the single-file commands."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from analysis.errors import LogFileError, SchedulerError, SchedulerUrlError
from analysis.many import (
    SUMMARY_COLUMNS,
    log_files,
    summarise_many,
    summary_row,
    tune_many,
    tune_row,
    write_parquet,
)


@pytest.fixture(scope="module")
def cluster():
    from distributed import LocalCluster

    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address="127.0.0.1:0"
    ) as c:
        yield c


@pytest.fixture(scope="module")
def fleet(tmp_path_factory, scenario_log, recording) -> Path:
    root = tmp_path_factory.mktemp("fleet")
    (root / "day1").mkdir()
    shutil.copy(scenario_log, root / "a.mcap")
    shutil.copy(recording.path, root / "day1" / "b.mcap")
    (root / "day1" / "broken.mcap").write_bytes(b"not a log")
    return root


def test_summary_of_a_folder_on_a_cluster_equals_each_file(cluster, fleet, tmp_path) -> None:
    rows = summarise_many(fleet, scheduler=cluster.scheduler_address)
    files = log_files(fleet)
    assert [r["log"] for r in rows] == [str(p) for p in files]
    for path, row in zip(files, rows, strict=True):
        assert row == summary_row(path)
    broken = next(r for r in rows if r["log"].endswith("broken.mcap"))
    assert "not an MCAP file" in broken["error"]
    import pyarrow.parquet as pq

    out = write_parquet(rows, SUMMARY_COLUMNS, tmp_path / "t.parquet")
    table = pq.read_table(out)
    assert table.num_rows == 3 and table.column("log").to_pylist() == [str(p) for p in files]


def test_the_local_cluster_says_nothing_when_the_dashboard_port_is_taken(fleet) -> None:
    # Another cluster (or anything) on Dask's default 8787: the command's own local
    # cluster takes a port of its own on loopback, with no warning on stderr.
    import socket
    import warnings

    with socket.socket() as held:
        held.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            held.bind(("0.0.0.0", 8787))
            held.listen()
        except OSError:
            pass  # taken already: the case itself
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            rows = summarise_many(fleet, workers=1)
    assert len(rows) == 3
    assert not [w for w in caught if "already in use" in str(w.message)], caught


def test_tune_of_a_folder_on_a_cluster_equals_each_file(cluster, fleet) -> None:
    rows = tune_many(fleet, "als", scheduler=cluster.scheduler_address)
    for path, row in zip(log_files(fleet), rows, strict=True):
        assert row == tune_row(path, "als")


def test_bad_folders_and_schedulers(tmp_path, fleet) -> None:
    with pytest.raises(LogFileError, match=r"no \.mcap logs"):
        summarise_many(tmp_path)
    with pytest.raises(LogFileError, match="no such folder"):
        summarise_many(tmp_path / "nope")
    import socket

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens there now
    with pytest.raises(SchedulerError, match="cannot reach the Dask scheduler"):
        summarise_many(fleet, scheduler=f"tcp://127.0.0.1:{port}")
    for malformed in ("127.0.0.1:8786", "tcp://[::1", "tcp://127.0.0.1:99999", "tcp://host"):
        with pytest.raises(SchedulerUrlError, match="tcp://HOST:PORT"):
            summarise_many(fleet, scheduler=malformed)
