"""The simulated robot: plant, sensors, Kalman filter, controllers, modes, failsafes.

Layout (pure cores, thin shells):

- ``params``: the parameter table (:class:`~sim_robot.params.RobotParams`), declared once.
- ``model``, ``motors``, ``sensors``, ``estimator``, ``controller``, ``modes``: compiled
  pure functions of (state record, parameter record[, noise]), no clock, socket, thread
  or random generator inside; ``tick`` runs one control tick through all of them.
- ``layout``: the records those functions share (parameters in SI, state, telemetry).
- ``lockstep``: :class:`~sim_robot.lockstep.Robot` (one robot, driven by commands and
  ``run(n)``) and :func:`~sim_robot.lockstep.run_batch` (many robots on all cores).
- ``scenarios``: the paper's figures 11-18 as named lockstep runs.
- ``realtime``, ``onboard_log``: the MAVLink robot and its on-board log.

The compiled code is cached by numba next to the sources (``__pycache__``). A hash of
the core's sources is part of the compiled signatures, so an edit to any core module
recompiles instead of loading stale code; old cache entries are left behind and may be
deleted at any time.
"""
