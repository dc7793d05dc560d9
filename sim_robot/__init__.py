"""The simulated robot: plant, sensors, Kalman filter, controllers, modes, failsafes.

Layout (pure cores, thin shells):

- ``params``: the parameter table (:class:`~sim_robot.params.RobotParams`), declared once:
  the robot's contract (:mod:`protocol.robot.params`) and the simulator's own parameters.
- ``model``, ``motors``, ``sensors``, ``estimator``, ``controller``, ``modes``: compiled
  pure functions of (state record, parameter record[, noise]), no clock, socket, thread
  or random generator inside; ``tick`` runs one control tick through all of them.
- ``layout``: the records those functions share (parameters in SI, state, telemetry).
- ``position_design``: the speed-aware position loop's gains and limits, derived from
  the model, the motors and the balance gains.
- ``lockstep``: :class:`~sim_robot.lockstep.Robot` (one robot, driven by commands and
  ``run(n)``), :class:`~sim_robot.lockstep.Batch` and
  :func:`~sim_robot.lockstep.run_batch` (many robots on all cores, each with its own
  parameters).
- ``scenarios``: the paper's figures 11-18 as named lockstep runs; ``scenario_batch``:
  a scenario run by many robots at once, with each robot's figures.
- ``sweep``, ``sweep_figure``: a scenario over a grid of two parameters (``sim sweep``)
  and its heatmap.
- ``realtime``, ``onboard_log``: the MAVLink robot and its on-board log.

The compiled code is cached by numba next to the sources (``__pycache__``). A hash of
the core's sources is part of the compiled signatures, so an edit to any core module
recompiles instead of loading stale code; old cache entries are left behind and may be
deleted at any time.
"""
