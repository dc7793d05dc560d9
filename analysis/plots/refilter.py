"""The re-filtering figure: logged, re-filtered and true pitch over time, and the errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from analysis.plots.save import save
from analysis.refilter import Refiltering


def broken(
    t: NDArray[np.float64], ys: list[NDArray[np.float64]], cuts: NDArray[np.int64]
) -> tuple[NDArray[np.float64], list[NDArray[np.float64]]]:
    """``t`` and each of ``ys`` with a NaN before every row in ``cuts``, so that lines
    stop at gaps and restarts instead of joining across them."""
    if cuts.size == 0:
        return t, ys
    return np.insert(t, cuts, np.nan), [np.insert(y, cuts, np.nan) for y in ys]


def refilter_figure(result: Refiltering, out: str | Path) -> Path:
    """Pitch (deg) on top: logged estimate, re-filtered estimate, truth where known;
    below, each estimate's error against truth (or their difference without truth)."""
    from matplotlib.figure import Figure

    t0, xlabel = result.plot_time()
    truth = result.true_pitch if result.true_pitch is not None else np.full(t0.shape, np.nan)
    t, (logged, new_p, true_p) = broken(
        t0, [result.logged_pitch, result.estimate["pitch"], truth], result.segment_starts
    )
    if t.shape[0] > 200_000:  # an hour at 200 Hz: every 4th sample is still 4 a second
        step = t.shape[0] // 200_000 + 1
        t, logged, new_p, true_p = t[::step], logged[::step], new_p[::step], true_p[::step]
    fig = Figure(figsize=(10, 6.5), layout="constrained")
    top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=[3, 2])
    new = result.new
    label_new = (
        f"re-filtered (Q {new.q_angle:.3g}, {new.q_bias:.3g}; R {new.r:.3g}; COMP {new.kf_comp})"
    )
    old = result.logged
    label_old = f"logged (Q {old.q_angle:.3g}, {old.q_bias:.3g}; R {old.r:.3g}; COMP {old.kf_comp})"
    if result.true_pitch is not None:
        top.plot(t, np.degrees(true_p), color="k", lw=1.2, label="true pitch")
    top.plot(t, np.degrees(logged), color="tab:orange", lw=0.8, label=label_old)
    top.plot(t, np.degrees(new_p), color="tab:blue", lw=0.8, label=label_new)
    top.set_ylabel("pitch [deg]")
    top.legend(loc="best", fontsize=8)
    top.set_title(f"{Path(result.path).name}: re-filtering", fontsize=10)
    if result.true_pitch is not None:
        for est, color, name, key in (
            (logged, "tab:orange", "logged", "logged"),
            (new_p, "tab:blue", "re-filtered", "refiltered"),
        ):
            rmse = result.rmse_deg.get(key)
            bottom.plot(
                t,
                np.degrees(est - true_p),
                color=color,
                lw=0.7,
                label=f"{name} - true (RMSE {rmse:.4f} deg)" if rmse is not None else name,
            )
        bottom.set_ylabel("error [deg]")
    else:
        bottom.plot(
            t, np.degrees(new_p - logged), color="tab:blue", lw=0.7, label="re-filtered - logged"
        )
        bottom.set_ylabel("difference [deg]")
    bottom.axhline(0.0, color="k", lw=0.5)
    bottom.set_xlabel(xlabel)
    bottom.legend(loc="best", fontsize=8)
    for ax in (top, bottom):
        ax.grid(True, alpha=0.3)
    return save(fig, out)
