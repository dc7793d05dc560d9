"""What an .rrd file holds, read with rerun's own reader (``rerun.chunk.RrdReader``).

For checks (tests, benchmarks, ``make look``) and for a user who wants the numbers
behind a recording: rows per entity, each entity's timelines, and the blueprint's views.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from rerun.chunk import RrdReader


@dataclass
class RrdSummary:
    """``rows``: temporal rows per entity; ``static``: entities with static data;
    ``timelines``: the timelines each entity's rows are on; ``views``: (class, name) of
    each view of the file's blueprint (empty without one)."""

    rows: dict[str, int] = field(default_factory=dict)
    static: set[str] = field(default_factory=set)
    timelines: dict[str, set[str]] = field(default_factory=dict)
    views: list[tuple[str, str]] = field(default_factory=list)


def summarize(path: str | Path) -> RrdSummary:
    """Rows, timelines and blueprint views of the first recording in ``path``."""
    reader = RrdReader(path)
    out = RrdSummary()
    for chunk in reader.stream().to_chunks():
        entity = chunk.entity_path
        if chunk.is_static:
            out.static.add(entity)
            continue
        out.rows[entity] = out.rows.get(entity, 0) + chunk.num_rows
        out.timelines.setdefault(entity, set()).update(chunk.timeline_names)
    for store in reader.blueprints():
        for chunk in reader.stream(store=store).to_chunks():
            if not chunk.entity_path.startswith("/view/") or chunk.entity_path.count("/") != 2:
                continue
            batch = chunk.to_record_batch()
            names = batch.schema.names
            if "ViewBlueprint:display_name" not in names:
                continue
            for cls, name in zip(
                batch.column("ViewBlueprint:class_identifier").to_pylist(),
                batch.column("ViewBlueprint:display_name").to_pylist(),
                strict=True,
            ):
                out.views.append((cls[0] if cls else "", name[0] if name else ""))
    return out


def visual_bounds_2d(path: str | Path) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """The (x range, y range) of each 2D view's visual bounds in ``path``'s blueprint."""
    reader = RrdReader(path)
    out = []
    for store in reader.blueprints():
        for chunk in reader.stream(store=store).to_chunks():
            if not chunk.entity_path.endswith("/VisualBounds2D"):
                continue
            batch = chunk.to_record_batch()
            for cell in batch.column("VisualBounds2D:range").to_pylist():
                for r in cell or []:
                    out.append((tuple(r["x_range"]), tuple(r["y_range"])))
    return out


def scalar_column(path: str | Path, entity: str, timeline: str) -> tuple[np.ndarray, np.ndarray]:
    """An entity's first scalar per row and the row times (int64 ns), in time order."""
    reader = RrdReader(path)
    times: list[np.ndarray] = []
    values: list[np.ndarray] = []
    for chunk in reader.stream().to_chunks():
        if chunk.entity_path != entity or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        times.append(batch.column(timeline).cast("int64").to_numpy())
        values.append(
            np.asarray([v[0] for v in batch.column("Scalars:scalars").to_pylist()], dtype=float)
        )
    if not times:
        return np.zeros(0, dtype=np.int64), np.zeros(0)
    t, v = np.concatenate(times), np.concatenate(values)
    order = np.argsort(t, kind="stable")
    return t[order], v[order]
