"""The identification's validation: the held-out part, logged against replayed."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from analysis.identify import Identification
from analysis.plots.save import save

_LABELS = {"identified": "identified plant", "model": "controller's model (MDL_*) as plant"}


def identify_figure(result: Identification, out: str | Path) -> Path:
    """Pitch (deg) on top and position (m) below over the held-out part of the log: the
    logged estimate, and the same session replayed in closed loop through the identified
    plant and through the controller's model."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 6.5), layout="constrained")
    ax_p, ax_x = fig.subplots(2, 1, sharex=True)
    v = result.validation
    if v is None:
        ax_p.text(0.5, 0.5, "no validation: the log cannot be replayed", ha="center")
        return save(fig, out)
    t = v.time_s
    ax_p.plot(t, np.degrees(v.logged["pitch"]), color="k", lw=1.0, label="logged")
    ax_x.plot(t, v.logged["x"], color="k", lw=1.0, label="logged")
    for k, (name, run) in enumerate(v.predicted.items()):
        c = f"C{k}"
        label = (
            f"{_LABELS.get(name, name)} (RMS {v.rms_pitch_deg[name]:.3f} deg,"
            f" {v.rms_position_m[name] * 100:.2f} cm)"
        )
        ax_p.plot(t, np.degrees(run["pitch"]), color=c, lw=0.9, ls="--", label=label)
        ax_x.plot(t, run["x"], color=c, lw=0.9, ls="--", label=_LABELS.get(name, name))
    ax_p.set_ylabel("pitch [deg]")
    ax_x.set_ylabel("position [m]")
    ax_x.set_xlabel("time since boot [s]")
    ax_p.legend(loc="best", fontsize=8)
    ax_p.grid(alpha=0.3)
    ax_x.grid(alpha=0.3)
    fixed = ", ".join(f"{e.name} {e.value:.4g}" for e in result.estimates if e.pinned)
    fig.suptitle(f"log identify: held-out validation\n{fixed}", fontsize=10)
    return save(fig, out)
