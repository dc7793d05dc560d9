"""Tuning the robot's Kalman filter from a log: ML, ALS, a grid, and the report card."""

from analysis.tune.tuner import METHODS, TuneResult, describe, tune

__all__ = ["METHODS", "TuneResult", "describe", "tune"]
