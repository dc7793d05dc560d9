"""The robustness map as a heatmap: one figure of every cell, the cells that fell marked."""

from __future__ import annotations

from pathlib import Path
from typing import Final

import numpy as np
from numpy.typing import NDArray

from sim_robot.sweep import SweepResult, describe_plan, figure_unit

#: Cells annotated with their value up to this many.
_ANNOTATE_MAX: Final = 225
#: Axes with a tick on every value up to this many.
_TICKS_MAX: Final = 16
#: Cells drawn one by one (a cross on each that fell) up to this many; a larger map is
#: two images, the figure and the cells that fell, a few bytes a cell.
_CELLS_DRAWN_MAX: Final = 10_000
_FELL_COLOUR: Final = "#d62728"
_NONE_COLOUR: Final = "#bdbdbd"


def _edges(values: tuple[float, ...]) -> NDArray[np.float64]:
    """Cell edges around evenly spaced ``values`` (one value: a cell of width 1)."""
    v = np.asarray(values, dtype=np.float64)
    step = (v[-1] - v[0]) / (v.size - 1) if v.size > 1 else 1.0
    return np.concatenate([v - 0.5 * step, [v[-1] + 0.5 * step]])


def sweep_figure(result: SweepResult, out: str | Path, *, figure: str) -> Path:
    """Write the map of ``figure`` (a name of :data:`sim_robot.sweep.FIGURES`) to ``out``.

    Axis 0 runs across, axis 1 up; a cell where a seed fell is red (with a cross while
    the cells are few enough to draw one by one), one whose figure does not exist (a
    signal that never settles) grey. Returns the path.
    """
    # A Figure of its own, drawn by the Agg canvas: no pyplot, no global backend switch.
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch, Rectangle

    plan = result.plan
    a0, a1 = plan.axes
    data = result.figures[figure].T  # rows: axis 1, columns: axis 0
    fell = result.fell.T
    shown = np.where(fell, np.nan, data)
    x_edges, y_edges = _edges(a0.values), _edges(a1.values)
    fig = Figure(figsize=(8.5, 6.8), layout="constrained")
    ax = fig.subplots()
    finite = shown[np.isfinite(shown)]
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    norm = Normalize(vmin=lo, vmax=hi if hi > lo else lo + 1e-9)
    unit = figure_unit(figure)
    if data.size > _CELLS_DRAWN_MAX:
        # Evenly spaced cells are an image's pixels: the map, then the fallen in red.
        from matplotlib.colors import ListedColormap

        extent = (x_edges[0], x_edges[-1], y_edges[0], y_edges[-1])
        image = ax.imshow(
            np.ma.masked_invalid(shown), cmap="viridis", norm=norm, origin="lower",
            extent=extent, aspect="auto", interpolation="nearest",
        )
        ax.imshow(
            np.ma.masked_equal(fell.astype(np.uint8), 0), cmap=ListedColormap([_FELL_COLOUR]),
            origin="lower", extent=extent, aspect="auto", interpolation="nearest",
        )
        ax.set_facecolor(_NONE_COLOUR)
        fig.colorbar(image, ax=ax, label=f"{figure} [{unit}]")
    else:
        mesh = ax.pcolormesh(
            x_edges, y_edges, np.ma.masked_invalid(shown), cmap="viridis", norm=norm
        )
        ax.set_facecolor(_NONE_COLOUR)
        fig.colorbar(mesh, ax=ax, label=f"{figure} [{unit}]")
        dx, dy = np.diff(x_edges)[0], np.diff(y_edges)[0]
        for j, i in zip(*np.nonzero(fell), strict=True):
            x0, y0 = x_edges[i], y_edges[j]
            ax.add_patch(Rectangle((x0, y0), dx, dy, facecolor=_FELL_COLOUR, edgecolor="white"))
            ax.plot([x0, x0 + dx], [y0, y0 + dy], color="white", lw=1.2)
            ax.plot([x0, x0 + dx], [y0 + dy, y0], color="white", lw=1.2)
    if data.size <= _ANNOTATE_MAX:
        for j, v1 in enumerate(a1.values):
            for i, v0 in enumerate(a0.values):
                value = shown[j, i]
                if not np.isfinite(value):
                    continue
                dark = norm(value) < 0.6
                ax.text(
                    v0, v1, f"{value:.3g}", ha="center", va="center", fontsize=7,
                    color="white" if dark else "black",
                )
    ax.set_xlim(x_edges[0], x_edges[-1])
    ax.set_ylim(y_edges[0], y_edges[-1])
    # A tick on every cell's value while they fit; matplotlib's own ticks beyond.
    if len(a0.values) <= _TICKS_MAX:
        ax.set_xticks(a0.values, [f"{v:.4g}" for v in a0.values])
    if len(a1.values) <= _TICKS_MAX:
        ax.set_yticks(a1.values, [f"{v:.4g}" for v in a1.values])
    ax.set_xlabel(a0.label)
    ax.set_ylabel(a1.label)
    n_fell = int(result.fell.sum())
    ax.legend(
        handles=[
            Patch(facecolor=_FELL_COLOUR, label=f"fell ({n_fell} of {result.fell.size})"),
            Patch(facecolor=_NONE_COLOUR, label="never settles / none"),
        ],
        loc="upper left",
        bbox_to_anchor=(0.0, -0.08),
        ncol=2,
        fontsize=8,
        frameon=False,
    )
    described = f"{plan.scenario.name} sweep: {describe_plan(plan)}"
    ax.set_title(described.replace("; ", "\n"), fontsize=9)
    path = Path(out)
    # The title also as the file's own metadata (PNG, PDF and SVG all keep a Title).
    fig.savefig(path, dpi=110, metadata={"Title": described})
    return path
