"""Several runs or re-filterings overlaid: pitch and position against robot time."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from analysis.compare import Run
from analysis.plots.save import save


def compare_figure(runs: Sequence[Run], out: str | Path, *, title: str = "") -> Path:
    """Pitch (deg) on top and position (m) below, one colour per run; the plant's truth
    solid where a run has it, the estimate dashed; re-filtered estimates dotted."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 6.5), layout="constrained")
    ax_p, ax_x = fig.subplots(2, 1, sharex=True)
    colors = [f"C{i}" for i in range(10)]
    for k, run in enumerate(runs):
        c = colors[k % len(colors)]
        # The controlled run only (a robot stopped at the end falls over loose), and the
        # truth through the rows that have it (it comes at 50 Hz against 200).
        shown = run.time_s <= run.t1_s
        t_all = run.time_s[shown] - run.t0_s
        has = np.isfinite(run.pitch[shown])
        t = t_all[has]
        ax_p.plot(
            t,
            np.degrees(run.pitch[shown][has]),
            color=c,
            lw=0.9,
            ls="-" if run.pitch_is_truth else "--",
            label=run.label,
        )
        if run.refiltered is not None:
            ax_p.plot(
                t_all,
                np.degrees(run.refiltered[shown]),
                color=c,
                lw=0.8,
                ls=":",
                label=f"{run.label} (re-filtered)",
            )
        x = run.x[shown]
        has_x = np.isfinite(x)
        ax_x.plot(
            t_all[has_x],
            x[has_x],
            color=c,
            lw=0.9,
            ls="-" if run.x_is_truth else "--",
            label=run.label,
        )
        ax_x.plot(t_all, run.x_ref[shown], color=c, lw=0.6, ls=(0, (1, 3)))
    ax_p.set_ylabel("pitch [deg]")
    ax_x.set_ylabel("position [m]  (dotted: reference)")
    ax_x.set_xlabel("time since motors on [s]")
    for ax in (ax_p, ax_x):
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    if title:
        ax_p.set_title(title, fontsize=10)
    return save(fig, out)
