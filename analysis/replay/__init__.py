"""The robot's Kalman filter replayed over a log: exactly, re-filtered, and its likelihood.

One replay, built on the robot's own filter step (:func:`sim_robot.estimator.kf_step`):

- :mod:`analysis.replay.filterlog`: what a log holds of the filter (inputs, logged
  state, the parameters in force per row), :func:`filter_log`;
- :mod:`analysis.replay.restarts`: how a replay follows the robot's restarts of its
  filter (segment starts, STARTUP, the release of the start-up hold, state set from
  outside), shared by every fold over a log;
- :mod:`analysis.replay.folding`: the replay itself, :func:`fold` (a block of rows at
  a time, its state carried across blocks: :func:`fold_blocks`), and the replay
  identity, :func:`check_replay`;
- :mod:`analysis.replay.likelihood`: the innovation likelihood that tuning maximises,
  from the step's own innovation and variance.
"""

from analysis.replay.filterlog import (
    FILTER_FIELDS,
    FilterLog,
    filter_inputs,
    filter_log,
    param_series,
)
from analysis.replay.folding import (
    OUT_KEYS,
    REPLAY_TOLERANCE_RAD,
    ReplayCheck,
    SegmentCheck,
    check_replay,
    fold,
    fold_blocks,
)
from analysis.replay.likelihood import negative_log_likelihood
from analysis.replay.restarts import A_RESEED, A_RESET, A_SETBIAS, A_STEP

__all__ = [
    "A_RESEED",
    "A_RESET",
    "A_SETBIAS",
    "A_STEP",
    "FILTER_FIELDS",
    "OUT_KEYS",
    "REPLAY_TOLERANCE_RAD",
    "FilterLog",
    "ReplayCheck",
    "SegmentCheck",
    "check_replay",
    "filter_inputs",
    "filter_log",
    "fold",
    "fold_blocks",
    "negative_log_likelihood",
    "param_series",
]
