"""The robot's on-board log: telemetry at the full loop rate, in the project's MCAP layout."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import IO

from protocol.log import LogWriter
from protocol.params import to_values
from protocol.services import StatustextIds, statustext_messages
from sim_robot.params import RobotParams
from sim_robot.scenarios import ScenarioRun


def open_onboard_log(
    out: str | Path | IO[bytes], params: RobotParams, metadata: Mapping[str, str]
) -> LogWriter:
    """A LogWriter for the on-board log: boot clock, the parameters in force as metadata."""
    return LogWriter(
        out, source="sim_robot", clock="boot", params=to_values(params), metadata=metadata
    )


def write_events(log: LogWriter, events: Iterable[tuple[int, int, str]]) -> None:
    """Write (time_usec, severity, text) events as STATUSTEXT messages."""
    ids = StatustextIds()
    for time_usec, severity, text in events:
        for msg in statustext_messages(text, severity, ids=ids):
            log.write(msg, int(time_usec) * 1000)


def write_scenario_log(out: str | Path, run: ScenarioRun) -> None:
    """Write a lockstep run's telemetry, events and mission messages (a path's items,
    current item and reached items) as the on-board log at ``out``.

    The ``log`` metadata names the scenario, the seed and every setting in force (the
    scenario's own with the caller's overrides), so the log says what was run.
    """
    meta = {"scenario": run.scenario.name, "seed": str(run.seed), "mode": "lockstep"}
    for f in dataclasses.fields(run.settings):
        if f.name != "overrides":  # those are in the params metadata already
            meta[f"setting.{f.name}"] = repr(getattr(run.settings, f.name))
    with open_onboard_log(out, run.params, meta) as log:
        log.write_columns(run.telemetry)
        write_events(log, run.events)
        for time_usec, msg in run.mission:
            log.write(msg, int(time_usec) * 1000)
