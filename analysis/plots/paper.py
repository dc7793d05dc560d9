"""Figures: the paper's two-panel pitch/position plot."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from analysis.errors import AnalysisError
from analysis.load import Log
from analysis.plots.save import save

Table = Mapping[str, np.ndarray]


def pitch_position_figure(
    telemetry: Mapping[str, Table], out: str | Path, *, title: str = ""
) -> Path:
    """Write the paper's figure: pitch (deg) on top, position (m) below, time (s) across.

    ``telemetry`` maps message names to columns (as the simulator returns and the log
    loader gives). The estimate is drawn from BALANCE_STATE and, when the log has it,
    the plant's truth from BALANCE_TRUTH. Returns the path written.
    """
    # A Figure of its own, drawn by the Agg canvas: no pyplot, no global backend switch.
    from matplotlib.figure import Figure

    state = telemetry.get("BALANCE_STATE", {})
    truth = telemetry.get("BALANCE_TRUTH", {})
    if "time_usec" not in state and "time_usec" not in truth:
        raise AnalysisError("no BALANCE_STATE or BALANCE_TRUTH samples to plot")
    fig = Figure(figsize=(8, 6), layout="constrained")
    ax_pitch, ax_x = fig.subplots(2, 1, sharex=True)
    if "time_usec" in truth:
        t = np.asarray(truth["time_usec"]) * 1e-6
        ax_pitch.plot(t, np.degrees(truth["theta"]), label="pitch (true)", color="tab:blue")
        ax_x.plot(t, truth["x"], label="position (true)", color="tab:blue")
    if "time_usec" in state:
        t = np.asarray(state["time_usec"]) * 1e-6
        ax_pitch.plot(
            t, np.degrees(state["pitch"]), label="pitch (estimate)", color="tab:orange", lw=0.8
        )
        ax_pitch.plot(
            t, np.degrees(state["pitch_ref"]), label="pitch ref", color="k", ls="--", lw=0.8
        )
        ax_x.plot(t, state["x"], label="position (encoders)", color="tab:orange", lw=0.8)
        ax_x.plot(t, state["x_ref"], label="position ref", color="k", ls="--", lw=0.8)
    ax_pitch.set_ylabel("pitch [deg]")
    ax_x.set_ylabel("position [m]")
    ax_x.set_xlabel("time [s]")
    for ax in (ax_pitch, ax_x):
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    if title:
        ax_pitch.set_title(title)
    return save(fig, out)


def log_figure(log: Log, out: str | Path) -> Path:
    """The paper's figure of a loaded log. A recording is drawn against its receive time
    (robot time restarts with the robot); an on-board log against robot time."""
    tel = {name: dict(cols) for name, cols in log.telemetry().items()}
    if log.clock == "unix":
        t0 = min(int(log.tables[n].log_time_ns[0]) for n in tel if "time_usec" in tel[n])
        for name in ("BALANCE_STATE", "BALANCE_TRUTH"):
            if name in tel:
                tel[name]["time_usec"] = (log.tables[name].log_time_ns - t0) // 1000
    title = Path(log.path).name + (f": {log.info['scenario']}" if log.info.get("scenario") else "")
    return pitch_position_figure(tel, out, title=title)
