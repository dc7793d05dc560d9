"""Scenario runs by the thousand on Dask: the cells of `sim sweep` and `sim
tune-controller` split into tasks.

A task is one list of cells (:class:`sim_robot.scenario_batch.Cell`) that
:func:`sim_robot.scenario_batch.run_cells` runs on a worker's batch runner; the answers
come back in order and are joined. Cells are plain frozen dataclasses, so they travel to
a cluster's workers as they are; every robot's figures are those it gives on this
machine (the same seeds, the same compiled tick).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, Final

import numpy as np

from analysis.many import dask_client
from sim_robot.scenario_batch import Cell as Cell
from sim_robot.scenario_batch import CellFigures, run_cells

#: Fewest cells in a task: a task costs a few milliseconds of scheduling.
MIN_TASK_CELLS: Final = 16


def join(parts: Sequence[CellFigures]) -> CellFigures:
    """The figures of several runs of cells, in order, as one."""
    fields = [f for f in CellFigures.__dataclass_fields__ if f != "robot_steps"]
    return CellFigures(
        **{f: np.concatenate([getattr(p, f) for p in parts]) for f in fields},
        robot_steps=sum(p.robot_steps for p in parts),
    )


def chunks(cells: Sequence[Cell], n_tasks: int) -> list[list[Cell]]:
    """``cells`` split into at most ``n_tasks`` runs of consecutive cells."""
    size = max(MIN_TASK_CELLS, math.ceil(len(cells) / max(1, n_tasks)))
    return [list(cells[i : i + size]) for i in range(0, len(cells), size)]


class CellRunner:
    """Runs lists of cells: in this process (``local``: the batch runner on every core)
    or as tasks on Dask (a LocalCluster of ``workers`` processes, or ``scheduler``),
    one client for every call until :meth:`close`."""

    def __init__(
        self, *, scheduler: str | None = None, workers: int | None = None, local: bool = False
    ) -> None:
        self.local = local and scheduler is None
        self.workers = workers
        self._client: Any = None
        self._cluster: Any = None
        if not self.local:
            self._client, self._cluster = dask_client(scheduler, workers)

    def __enter__(self) -> CellRunner:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self._client is not None:
            self._client.close()
        if self._cluster is not None:
            self._cluster.close()
        self._client = self._cluster = None

    def run(
        self, cells: Sequence[Cell], progress: Callable[[int, int], None] | None = None
    ) -> CellFigures:
        """The figures of ``cells``, in order."""
        if self.local:
            out = run_cells(list(cells))
            if progress is not None:
                progress(1, 1)
            return out
        from distributed import as_completed

        n = self.workers or len(self._client.scheduler_info().get("workers", {})) or 1
        parts = chunks(cells, 4 * n)
        futures = self._client.map(run_cells, parts, pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        got: list[CellFigures | None] = [None] * len(futures)
        for done, fut in enumerate(as_completed(futures), start=1):
            got[index[fut.key]] = fut.result()
            if progress is not None:
                progress(done, len(futures))
        return join([g for g in got if g is not None])
