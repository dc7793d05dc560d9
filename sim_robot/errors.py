"""The simulator's exceptions: one root, messages that say what was wrong."""

from __future__ import annotations


class SimError(Exception):
    """Root of every error the simulated robot raises."""


class UnknownScenarioError(SimError, KeyError):
    """A scenario name that is not in :data:`sim_robot.scenarios.SCENARIOS`."""

    def __str__(self) -> str:
        # KeyError quotes its argument; this message is meant to be read as is.
        return str(self.args[0]) if self.args else ""


class SettingError(SimError, ValueError):
    """A robot or scenario setting (start mode, duration, initial tilt ...) that cannot be used."""


class SweepTooLargeError(SettingError):
    """A sweep whose robots would not fit in the memory this machine has available."""
