"""One call each for what the demo shows of a recording: its summary, a re-filtering.

Each returns the lines to print and the files it wrote, so the demo (or any script)
prints them as it likes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path


@dataclass(frozen=True)
class Shown:
    """Lines to print and the files written."""

    lines: list[str]
    written: list[Path] = field(default_factory=list)


def summary_of_recording(path: str | Path) -> Shown:
    """The `log summary` of a recording, as text lines."""
    from analysis.summary import describe, summarise

    return Shown(describe(summarise(path)))


def refiltering_of_recording(
    path: str | Path,
    out_dir: str | Path,
    *,
    q_angle: float | None = None,
    q_bias: float | None = None,
    r: float | None = None,
) -> Shown:
    """Re-filter a recording (tuned Q and R when none are given: `log tune`'s answer),
    writing ``<stem>.refiltered.mcap`` and ``<stem>.refilter.png`` into ``out_dir``."""
    from analysis.info import counted
    from analysis.load import load_log
    from analysis.plots import refilter_figure
    from analysis.refilter import LOG_MESSAGES, refilter, write_refiltered

    src = Path(path)
    folder = Path(out_dir)
    log = load_log(src, LOG_MESSAGES)
    lines = []
    tuned = q_angle is None and q_bias is None and r is None
    if tuned:
        from analysis.tune import tune

        t = tune(log, "ml", with_surface=False)
        q_angle, q_bias, r = t.params
        lines.append(
            f"tuned on {t.samples} samples: KF_Q_ANGLE {q_angle:.3g}, KF_Q_BIAS {q_bias:.3g},"
            f" KF_R {r:.3g} (mean NIS {t.nis.mean:.3f})"
        )
    result = refilter(log, q_angle=q_angle, q_bias=q_bias, r=r)
    mcap = write_refiltered(result, folder / f"{src.stem}.refiltered.mcap")
    png = refilter_figure(result, folder / f"{src.stem}.refilter.png")
    s = result.summary()
    lines.append(
        f"replay of the logged filter: max pitch difference {s['replay_max_pitch_diff_rad']:.2g} "
        "rad"
        f" over {counted(s['segments'], 'segment')}"
    )
    if result.rmse_deg:
        lines.append(
            f"pitch RMSE against truth: logged {result.rmse_deg['logged']:.4f} deg,"
            f" re-filtered {result.rmse_deg['refiltered']:.4f} deg"
        )
        if tuned and result.rmse_deg["refiltered"] > result.rmse_deg["logged"]:
            lines.append(
                "(the tuned values explain the innovations best; where those are not white,"
                " as on a balancing robot, that need not be the smallest error against"
                " truth: see the report card of `log tune`)"
            )
    else:
        lines.append(f"largest change of the pitch estimate: {s['max_pitch_change_deg']:.3f} deg")
    return Shown(lines, [mcap, png])
