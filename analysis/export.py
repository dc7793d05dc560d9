"""`log export`: a log's tables as CSV or Parquet, one file per message type.

The layout, for ``--out DIR``: ``DIR/<MESSAGE>.csv`` or ``DIR/<MESSAGE>.parquet``, one
per message type in the log, with the columns ``log_time_ns`` (log time: receive time
in a recording, robot time in an on-board log, ns), ``sequence`` (the MCAP sequence),
then the dialect's fields in order; float fields as float64 holding the float32 values
the wire carried, integers as int64, strings as text. The Parquet files carry the log's
metadata (``log``, ``params`` as JSON) in their schema metadata. Each file is written
whole (to a temporary name, then renamed).
"""

from __future__ import annotations

import csv
import json
from collections.abc import Collection
from pathlib import Path
from typing import Any, Final

import numpy as np

from analysis.errors import BadValueError
from analysis.load import Table, load_log
from analysis.outputs import atomic_output, check_writable_folder

FORMATS: Final = ("csv", "parquet")


def _arrow_table(table: Table, metadata: dict[str, str] | None = None) -> Any:
    import pyarrow as pa

    arrays: dict[str, Any] = {
        "log_time_ns": pa.array(table.log_time_ns),
        "sequence": pa.array(table.sequence),
    }
    for name, col in table.columns.items():
        if col.dtype == object:
            arrays[name] = pa.array(
                [None if v is None else (v if isinstance(v, str) else json.dumps(v)) for v in col],
                type=pa.string(),
            )
        else:
            arrays[name] = pa.array(col)
    t = pa.table(arrays)
    if metadata:
        t = t.replace_schema_metadata({k.encode(): v.encode() for k, v in metadata.items()})
    return t


def export_log(
    path: str | Path,
    fmt: str,
    out: str | Path,
    messages: Collection[str] | None = None,
) -> list[Path]:
    """Export the tables of the log at ``path`` into folder ``out`` (created if its parent
    exists). Returns the files written."""
    if fmt not in FORMATS:
        raise BadValueError(f"unknown export format {fmt!r}; formats: {', '.join(FORMATS)}")
    folder = check_writable_folder(out)
    log = load_log(path, messages)
    wanted = [n for n in log.tables if messages is None or n in messages]
    if messages is not None:
        missing = sorted(set(messages) - set(log.tables))
        if missing:
            raise BadValueError(f"{path}: no {', '.join(missing)} messages in the log")
    folder.mkdir(exist_ok=True)
    written = []
    meta = {"log": json.dumps(log.info), "params": json.dumps(log.params), "source_log": str(path)}
    for name in wanted:
        table = log.tables[name]
        target = folder / f"{name}.{fmt}"
        with atomic_output(target) as tmp:
            if fmt == "parquet":
                import pyarrow.parquet as pq

                # A stream, not the path: pyarrow removes a path it failed to write,
                # and the path may be a device (or a symlink to one).
                with open(tmp, "wb") as f:
                    pq.write_table(_arrow_table(table, meta), f, compression="zstd")
            else:
                _write_csv(table, tmp)
        written.append(target)
    return written


def _write_csv(table: Table, path: Path) -> None:
    names = ["log_time_ns", "sequence", *table.columns]
    cols = [table.log_time_ns, table.sequence, *table.columns.values()]
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(names)
        texts = []
        for c in cols:
            if c.dtype == object:
                texts.append(["" if v is None else str(v) for v in c])
            elif np.issubdtype(c.dtype, np.floating):
                texts.append([repr(v) for v in c.tolist()])
            else:
                texts.append([str(v) for v in c.tolist()])
        w.writerows(zip(*texts, strict=True))
