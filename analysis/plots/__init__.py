"""Figures, each drawn on a Figure of its own by the Agg canvas (no pyplot state).

- :func:`pitch_position_figure`: the paper's two panels (pitch, position) of a run or log.
- :func:`refilter_figure`: logged, re-filtered and true pitch, and the error.
- :func:`tuning_figure`: the likelihood surface around a tuning's answer.
- :func:`compare_figure`: several runs or re-filterings overlaid.
"""

from analysis.plots.compare import compare_figure
from analysis.plots.paper import pitch_position_figure
from analysis.plots.refilter import refilter_figure
from analysis.plots.tuning import tuning_figure

__all__ = ["compare_figure", "pitch_position_figure", "refilter_figure", "tuning_figure"]
