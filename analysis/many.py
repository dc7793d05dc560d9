"""Many tasks at once on Dask: `log summary DIR`, `log tune DIR`, and the simulations of
`sim sweep` and `sim tune-controller` (:func:`map_tasks`).

One task per log file, each a plain function of its path that returns one flat row
(:func:`summary_row`, :func:`tune_row`), so a log that cannot be read becomes a row with
its ``error`` instead of stopping the fleet's table. By default the tasks run on a
``distributed.LocalCluster`` of worker processes on this machine (one per core, one
thread each: the kernels are compiled and hold no GIL, but the decoding around them
does); ``scheduler="tcp://HOST:PORT"`` sends the same tasks to a running Dask cluster,
whose workers must have this package installed and see the same paths.
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import signal
import threading
from collections.abc import Callable, Iterator, Sequence
from functools import partial
from pathlib import Path
from typing import Any, Final, TypeVar

from analysis.errors import (
    AnalysisError,
    BadValueError,
    LogFileError,
    SchedulerError,
    SchedulerUrlError,
)
from analysis.outputs import atomic_output

T = TypeVar("T")
R = TypeVar("R")

SUMMARY_COLUMNS: Final = (
    "log",
    "source",
    "scenario",
    "duration_s",
    "segments",
    "samples_lost",
    "loss_percent",
    "robot_restarts",
    "falls",
    "fell",
    "pitch_settling_s",
    "position_settling_s",
    "max_abs_pitch_deg",
    "holding_rms_pitch_error_deg",
    "holding_rms_position_error_m",
    "peak_torque_nm",
    "saturated_fraction",
    "error",
)
TUNE_COLUMNS: Final = (
    "log",
    "method",
    "samples",
    "KF_Q_ANGLE",
    "KF_Q_BIAS",
    "KF_R",
    "KF_Q_ANGLE_identifiable",
    "KF_Q_BIAS_identifiable",
    "KF_R_identifiable",
    "nis_mean",
    "nis_consistent",
    "ljung_box_p",
    "rmse_logged_deg",
    "rmse_tuned_deg",
    "error",
)


def log_files(folder: str | Path) -> list[Path]:
    """The MCAP logs under ``folder`` (recursively), sorted; LogFileError when none."""
    root = Path(folder)
    if not root.is_dir():
        raise LogFileError(f"{root}: no such folder")
    files = sorted(p for p in root.rglob("*.mcap") if p.is_file() and not p.name.startswith("."))
    if not files:
        raise LogFileError(f"{root}: no .mcap logs in this folder")
    return files


def _blank(columns: Sequence[str], path: str | Path) -> dict[str, Any]:
    row: dict[str, Any] = dict.fromkeys(columns)
    row["log"] = str(path)
    return row


def summary_row(path: str | Path) -> dict[str, Any]:
    """One log's summary as a flat row of SUMMARY_COLUMNS."""
    from analysis.summary import summarise

    row = _blank(SUMMARY_COLUMNS, path)
    try:
        s = summarise(path)
    except AnalysisError as exc:
        row["error"] = str(exc)
        return row
    bs, run, hold = s.telemetry.balance_state, s.run, s.holding
    row.update(
        source=s.source,
        scenario=s.scenario,
        duration_s=s.telemetry.duration_s,
        segments=bs.segments if bs else None,
        samples_lost=bs.samples_lost if bs else None,
        loss_percent=bs.loss_percent if bs else None,
        robot_restarts=bs.robot_restarts if bs else None,
        falls=s.falls.count if s.falls else None,
        fell=run.fell if run else None,
        pitch_settling_s=run.pitch_settling_s if run else None,
        position_settling_s=run.position_settling_s if run else None,
        max_abs_pitch_deg=run.max_abs_pitch_deg if run else None,
        holding_rms_pitch_error_deg=hold.rms_pitch_error_deg if hold else None,
        holding_rms_position_error_m=hold.rms_position_error_m if hold else None,
        peak_torque_nm=run.peak_torque_nm if run else None,
        saturated_fraction=run.saturated_fraction if run else None,
    )
    return row


def tune_row(path: str | Path, method: str = "ml") -> dict[str, Any]:
    """One log's tuning as a flat row of TUNE_COLUMNS."""
    from analysis.tune import tune

    row = _blank(TUNE_COLUMNS, path)
    row["method"] = method
    try:
        r = tune(path, method, with_surface=False)
    except AnalysisError as exc:
        row["error"] = str(exc)
        return row
    row["samples"] = r.samples
    for iv in r.intervals:
        row[iv.name] = iv.value
        row[f"{iv.name}_identifiable"] = iv.identifiable
    row.update(
        nis_mean=r.nis.mean,
        nis_consistent=r.nis.consistent,
        ljung_box_p=r.whiteness.p_value,
        rmse_logged_deg=r.rmse_deg.get("logged"),
        rmse_tuned_deg=r.rmse_deg.get("tuned"),
    )
    return row


_SCHEDULER_URL: Final = re.compile(r"(?:tcp|tls)://(\[[0-9A-Fa-f:.]+\]|[^\s:/\[\]]+):([0-9]{1,5})")


def check_scheduler(scheduler: str) -> None:
    """Refuse (SchedulerUrlError) a scheduler address that is not ``tcp://HOST:PORT`` or
    ``tls://HOST:PORT`` (an IPv6 host in brackets) with a port from 1 to 65535, or
    ``inproc://...``."""
    if scheduler.startswith("inproc://"):
        return
    match = _SCHEDULER_URL.fullmatch(scheduler)
    if match is None or not 1 <= int(match.group(2)) <= 65535:
        raise SchedulerUrlError(
            f"scheduler {scheduler!r}: give it as tcp://HOST:PORT (a port from 1 to 65535)"
        )


def dask_client(scheduler: str | None, workers: int | None) -> tuple[Any, Any]:
    """A Dask client and the local cluster it owns (None with ``scheduler``)."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler is not None:
        check_scheduler(scheduler)
        try:
            return Client(scheduler, timeout="5s"), None
        except ValueError as exc:  # an address distributed cannot parse after all
            raise SchedulerUrlError(f"scheduler {scheduler!r}: {exc}") from None
        except (OSError, TimeoutError) as exc:
            raise SchedulerError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
    n = workers or os.cpu_count() or 1
    with (
        dask.config.set({"distributed.worker.daemon": False, "logging.distributed": "error"}),
        _ctrl_c_ignored(),
    ):
        cluster = LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            # Its HTTP server on loopback, on a port of its own: never a warning that
            # 8787 is taken (another cluster, or anything else), never on every interface.
            dashboard_address="127.0.0.1:0",
        )
    return Client(cluster), cluster


@contextlib.contextmanager
def _ctrl_c_ignored() -> Iterator[None]:
    """SIGINT ignored while the local workers start, so that they keep ignoring it: Ctrl-C
    on a terminal reaches its whole process group, and the workers are this process's to
    stop (as it closes the cluster), not each to die of with a traceback."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    before = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, before)


def map_tasks(
    fn: Callable[[T], R],
    items: Sequence[T],
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[R]:
    """``fn`` of every item on Dask (one task each); the answers in the order of
    ``items``. A local cluster of ``workers`` processes unless ``scheduler``."""
    from distributed import as_completed

    client, cluster = dask_client(scheduler, workers)
    try:
        futures = client.map(fn, list(items), pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        out: list[R | None] = [None] * len(futures)
        for done, fut in enumerate(as_completed(futures), start=1):
            out[index[fut.key]] = fut.result()
            if progress is not None:
                progress(done, len(futures))
        return [r for r in out if r is not None]
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def run_many(
    fn: Callable[[Path], dict[str, Any]],
    paths: Sequence[Path],
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[dict[str, Any]]:
    """``fn`` of every path on Dask; rows in the order of ``paths``."""
    return map_tasks(fn, paths, scheduler=scheduler, workers=workers, progress=progress)


def summarise_many(folder: str | Path, **kw: Any) -> list[dict[str, Any]]:
    """summary_row of every log under ``folder`` (see :func:`run_many`)."""
    return run_many(summary_row, log_files(folder), **kw)


def tune_many(folder: str | Path, method: str = "ml", **kw: Any) -> list[dict[str, Any]]:
    """tune_row of every log under ``folder`` (see :func:`run_many`)."""
    from analysis.tune.tuner import METHODS

    if method not in METHODS:
        raise BadValueError(f"unknown tuning method {method!r}; methods: {', '.join(METHODS)}")
    return run_many(partial(tune_row, method=method), log_files(folder), **kw)


def write_parquet(rows: Sequence[dict[str, Any]], columns: Sequence[str], out: str | Path) -> Path:
    """The rows as one Parquet table at ``out`` (columns in the order given)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    data = {c: [_plain(r.get(c)) for r in rows] for c in columns}
    # A stream, not the path: pyarrow removes a path it failed to write, and the path
    # may be a device (or a symlink to one).
    with atomic_output(out) as tmp, open(tmp, "wb") as f:
        pq.write_table(pa.table(data), f)
    return Path(out)


def _plain(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v
