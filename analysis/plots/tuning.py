"""The tuning figure: the likelihood surface around the answer, and along q_angle."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from analysis.errors import AnalysisError
from analysis.plots.save import save
from analysis.tune.tuner import PAPER, TuneResult

LEVELS = (1.0, 3.0, 10.0, 30.0, 100.0, 300.0, 1000.0, 3000.0, 10000.0)


def tuning_figure(result: TuneResult, out: str | Path) -> Path:
    """Left: -log L above its minimum over (q_bias, R) at the answer's q_angle, with the
    answer, the ALS start, the logged values and the paper's; right: the same along
    q_angle (a flat curve is a parameter the log cannot identify)."""
    from matplotlib.colors import LogNorm
    from matplotlib.figure import Figure

    s = result.surface
    if s is None:
        raise AnalysisError("the tuning was run without its likelihood surface")
    fig = Figure(figsize=(11, 4.8), layout="constrained")
    ax, ax2 = fig.subplots(1, 2, width_ratios=[3, 2])
    z = np.clip(s.dnll.T, 1e-2, None)
    mesh = ax.pcolormesh(
        s.q_bias,
        s.r,
        z,
        norm=LogNorm(vmin=0.1, vmax=max(10.0, float(z.max()))),
        cmap="viridis_r",
        shading="auto",
    )
    cs = ax.contour(
        s.q_bias,
        s.r,
        s.dnll.T,
        levels=[v for v in LEVELS if v < z.max()],
        colors="w",
        linewidths=0.6,
    )
    ax.clabel(cs, fmt="%g", fontsize=7)
    fig.colorbar(mesh, ax=ax, label="-log L above its minimum")
    qa, qb, r = result.params
    ax.plot(qb, r, "r*", ms=14, label=f"{result.method}: q_bias {qb:.3g}, R {r:.3g}")
    ax.plot(
        result.als.params[1] or np.nan,
        result.als.params[2] or np.nan,
        "wo",
        mfc="none",
        ms=9,
        label="ALS start",
    )
    ax.plot(result.logged[1], result.logged[2], "ks", mfc="none", ms=8, label="logged")
    if (PAPER[1], PAPER[2]) != (result.logged[1], result.logged[2]):
        ax.plot(PAPER[1], PAPER[2], "k^", mfc="none", ms=8, label="paper")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlim(s.q_bias[0], s.q_bias[-1])
    ax.set_ylim(s.r[0], s.r[-1])
    ax.set_xlabel("KF_Q_BIAS [deg^2/s^3]")
    ax.set_ylabel("KF_R [deg^2]")
    ax.set_title(f"likelihood at KF_Q_ANGLE = {qa:.3g} ({result.samples} samples)", fontsize=10)
    ax.legend(loc="best", fontsize=7, framealpha=0.8)
    ax2.semilogx(s.q_angle, s.dnll_q_angle, color="tab:blue")
    ax2.axvline(qa, color="r", lw=0.8, ls="--", label="answer")
    ax2.axhline(1.92, color="gray", lw=0.8, ls=":", label="95 % (1.92)")
    iv = result.intervals[0]
    verdict = "identifiable" if iv.identifiable else "not identifiable: flat"
    ax2.set_title(f"along KF_Q_ANGLE ({verdict})", fontsize=10)
    ax2.set_xlabel("KF_Q_ANGLE [deg^2/s]")
    ax2.set_ylabel("-log L above its minimum")
    ax2.set_ylim(bottom=-0.05 * max(1.0, float(np.nanmax(s.dnll_q_angle))))
    ax2.legend(loc="best", fontsize=7)
    for a in (ax, ax2):
        a.grid(True, alpha=0.3, which="both")
    return save(fig, out)
