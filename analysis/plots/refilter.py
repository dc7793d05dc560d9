"""The re-filtering figure: logged, re-filtered and true pitch over time, and the errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from analysis.plots.save import save
from analysis.refilter import Refiltering


def _decimate(n: int, limit: int = 20000) -> slice:
    return slice(None, None, max(1, n // limit))


def refilter_figure(result: Refiltering, out: str | Path) -> Path:
    """Pitch (deg) on top: logged estimate, re-filtered estimate, truth where known;
    below, each estimate's error against truth (or their difference without truth)."""
    from matplotlib.figure import Figure

    t = result.time_us * 1e-6
    sl = _decimate(t.shape[0])
    fig = Figure(figsize=(10, 6.5), layout="constrained")
    top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=[3, 2])
    new = result.new
    label_new = (
        f"re-filtered (Q {new.q_angle:.3g}, {new.q_bias:.3g}; R {new.r:.3g}; COMP {new.kf_comp})"
    )
    old = result.logged
    label_old = f"logged (Q {old.q_angle:.3g}, {old.q_bias:.3g}; R {old.r:.3g}; COMP {old.kf_comp})"
    if result.true_pitch is not None:
        top.plot(t[sl], np.degrees(result.true_pitch[sl]), color="k", lw=1.2, label="true pitch")
    top.plot(
        t[sl], np.degrees(result.logged_pitch[sl]), color="tab:orange", lw=0.8, label=label_old
    )
    top.plot(
        t[sl], np.degrees(result.estimate["pitch"][sl]), color="tab:blue", lw=0.8, label=label_new
    )
    top.set_ylabel("pitch [deg]")
    top.legend(loc="best", fontsize=8)
    top.set_title(f"{Path(result.path).name}: re-filtering", fontsize=10)
    if result.true_pitch is not None:
        truth = result.true_pitch
        for est, color, name in (
            (result.logged_pitch, "tab:orange", "logged"),
            (result.estimate["pitch"], "tab:blue", "re-filtered"),
        ):
            rmse = result.rmse_deg.get("logged" if name == "logged" else "refiltered")
            bottom.plot(
                t[sl],
                np.degrees(est - truth)[sl],
                color=color,
                lw=0.7,
                label=f"{name} - true (RMSE {rmse:.4f} deg)" if rmse is not None else name,
            )
        bottom.set_ylabel("error [deg]")
    else:
        bottom.plot(
            t[sl],
            np.degrees(result.estimate["pitch"] - result.logged_pitch)[sl],
            color="tab:blue",
            lw=0.7,
            label="re-filtered - logged",
        )
        bottom.set_ylabel("difference [deg]")
    bottom.axhline(0.0, color="k", lw=0.5)
    bottom.set_xlabel("robot time [s]")
    bottom.legend(loc="best", fontsize=8)
    for ax in (top, bottom):
        ax.grid(True, alpha=0.3)
    return save(fig, out)
