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
    counted = result.error_rows if result.error_rows is not None else np.ones(t0.shape, bool)
    t, (logged, new_p, true_p, counted_f) = broken(
        t0,
        [
            np.asarray(result.logged_pitch, dtype=np.float64),
            np.asarray(result.estimate["pitch"], dtype=np.float64),
            np.asarray(truth, dtype=np.float64),
            counted.astype(np.float64),
        ],
        result.segment_starts,
    )
    if t.shape[0] > 200_000:  # an hour at 200 Hz: every 4th sample is still 4 a second
        step = t.shape[0] // 200_000 + 1
        t, logged, new_p, true_p = t[::step], logged[::step], new_p[::step], true_p[::step]
        counted_f = counted_f[::step]
    # The rows the error does not count (a robot falling over loose after a stop, the
    # filter settling after a restart): shaded, and left out of the error panel and of
    # the pitch axis' range, which they would otherwise set.
    skipped = counted_f == 0.0
    # BALANCE_TRUTH comes at its own rate (50 Hz against 200): draw the truth and the
    # errors through the rows that have it (and the NaN breaks at gaps and restarts).
    has = np.isnan(t) | np.isfinite(true_p)
    fig = Figure(figsize=(10, 6.5), layout="constrained")
    top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=[3, 2])
    new = result.new
    label_new = (
        f"re-filtered (Q {new.q_angle:.3g}, {new.q_bias:.3g}; R {new.r:.3g}; COMP {new.kf_comp})"
    )
    old = result.logged
    label_old = f"logged (Q {old.q_angle:.3g}, {old.q_bias:.3g}; R {old.r:.3g}; COMP {old.kf_comp})"
    if result.true_pitch is not None:
        top.plot(t[has], np.degrees(true_p[has]), color="k", lw=1.2, label="true pitch")
    top.plot(t, np.degrees(logged), color="tab:orange", lw=0.8, label=label_old)
    top.plot(t, np.degrees(new_p), color="tab:blue", lw=0.8, label=label_new)
    top.set_ylabel("pitch [deg]")
    shown = np.degrees(np.concatenate([logged[~skipped], new_p[~skipped], true_p[~skipped]]))
    shown = shown[np.isfinite(shown)]
    if skipped.any() and shown.size:
        lo, hi = float(shown.min()), float(shown.max())
        pad = 0.1 * max(hi - lo, 0.5)
        top.set_ylim(lo - pad, hi + pad)
    top.legend(loc="best", fontsize=8)
    top.set_title(f"{Path(result.path).name}: re-filtering", fontsize=10)
    if result.true_pitch is not None:
        for est, color, name, key in (
            (logged, "tab:orange", "logged", "logged"),
            (new_p, "tab:blue", "re-filtered", "refiltered"),
        ):
            rmse = result.rmse_deg.get(key)
            bottom.plot(
                t[has],
                np.where(skipped, np.nan, np.degrees(est - true_p))[has],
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
    if skipped.any() and result.true_pitch is not None:
        edges = np.flatnonzero(np.diff(np.concatenate([[0], skipped.astype(np.int8), [0]])))
        for k, (a, b) in enumerate(zip(edges[::2], edges[1::2], strict=True)):
            for ax in (top, bottom):
                ax.axvspan(
                    float(t[a]),
                    float(t[min(b, len(t) - 1)]),
                    color="0.85",
                    zorder=0,
                    label="not counted (robot loose, or the filter settling)"
                    if k == 0 and ax is bottom
                    else None,
                )
        bottom.legend(loc="best", fontsize=8)
    return save(fig, out)
