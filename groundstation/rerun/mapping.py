"""Decoded messages to Rerun entities: the one mapping the live feed and the log viewer use.

An :class:`EntityMapper` is given the rows of one message type at a time (a
:class:`~protocol.log.Table`: a live batch of 50 ms, or a whole log's
column) and returns :class:`Batch` es ready for ``send_columns``. It keeps the little state
that spans batches (the last mode, the ground path, STATUSTEXT chunks still missing their
end), so a live stream cut into batches shows exactly what the same rows in one log show.

Per message (units in :mod:`~groundstation.rerun.entities`):

- BALANCE_STATE: pitch (accelerometer, filtered, reference), position and reference, yaw
  and reference, torques, the filter's innovation with its +-2 sigma bound, covariance and
  gyro bias; mode changes (a state lane and a text event); the 3D robot's poses.
- BALANCE_TRUTH (simulator): true pitch, position, yaw and gyro bias.
- BALANCE_LOOP: loop period error and load.
- STATUSTEXT (chunks joined), COMMAND_ACK, PARAM_VALUE: text events.
- MISSION_ITEM_INT, and BALANCE_STATE's pose in the plane: the mission's path, the fence
  and the robot's track, in 3D and from above (:mod:`~groundstation.rerun.plane`).

It computes nothing the analysis package could not: unit conversions, the ground path from
encoder distance and heading, and which rows change mode.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
import rerun as rr

from groundstation.rerun import entities as e
from groundstation.rerun import robot3d
from groundstation.rerun.plane import ITEM_FIELDS, PlaneMapper
from groundstation.rerun.robot3d import Odometry, RobotGeometry
from groundstation.rerun.timebase import RECEIVE_TIME, ROBOT_TIME
from protocol.log.table import Table
from protocol.messages import BalanceMode, Cmd, Result, Severity, dialect
from protocol.services import StatustextAssembler, decode_name, float32, same_float32

DEG: Final = e.RAD_TO_DEG


#: The fields of each mapped message that the mapping reads.
FIELDS: Final[dict[str, tuple[str, ...]]] = {
    "BALANCE_STATE": (
        "accel_pitch", "pitch", "pitch_ref", "x", "x_ref", "yaw", "yaw_ref", "torque_left",
        "torque_right", "innovation", "innovation_var", "cov_angle", "cov_angle_bias",
        "cov_bias", "gyro_bias", "mode",
    ),
    "BALANCE_TRUTH": ("theta", "x", "yaw", "gyro_bias"),
    "BALANCE_LOOP": ("period_err_p99", "period_err_max", "load"),
    "STATUSTEXT": ("text", "id", "chunk_seq", "severity"),
    "COMMAND_ACK": ("command", "result"),
    "PARAM_VALUE": ("param_id", "param_value"),
    "MISSION_ITEM_INT": ITEM_FIELDS,
}  # fmt: skip
#: Fields a message may have that the mapping shows when it has them (BALANCE_STATE's
#: pose in the plane, which logs older than it lack).
OPTIONAL_FIELDS: Final[dict[str, tuple[str, ...]]] = {"BALANCE_STATE": ("north", "east")}

#: The message types the mapping shows; any other is ignored.
MAPPED_TYPES: Final = tuple(FIELDS)

# MAV_SEVERITY to rerun's text log levels.
_LEVELS: Final[dict[int, str]] = {
    Severity.EMERGENCY: "CRITICAL",
    Severity.ALERT: "CRITICAL",
    Severity.CRITICAL: "CRITICAL",
    Severity.ERROR: "ERROR",
    Severity.WARNING: "WARN",
    Severity.NOTICE: "INFO",
    Severity.INFO: "INFO",
    Severity.DEBUG: "DEBUG",
}


@dataclass(frozen=True)
class Batch:
    """One ``send_columns`` call: ``rows`` rows of ``entity`` on the tables' timelines."""

    entity: str
    indexes: list[Any]  # rr.TimeColumn, one per timeline
    columns: Any  # rr.ComponentColumnList
    rows: int


def time_columns(table: Table) -> list[Any]:
    """The ``robot_time`` and ``receive_time`` index columns of a table (those it has)."""
    indexes = []
    if table.robot_ns is not None:
        indexes.append(rr.TimeColumn(ROBOT_TIME, duration=table.robot_ns.astype("timedelta64[ns]")))
    if table.receive_ns is not None:
        indexes.append(
            rr.TimeColumn(RECEIVE_TIME, timestamp=table.receive_ns.astype("datetime64[ns]"))
        )
    return indexes


def mode_name(mode: int) -> str:
    try:
        return BalanceMode(mode).name
    except ValueError:
        return f"MODE {mode}"


def command_name(command: int) -> str:
    """A command as the CLI names it (``GOTO``), else as the dialect does."""
    try:
        return Cmd(command).name
    except ValueError:
        entry = dialect.enums["MAV_CMD"].get(command)
        return entry.name.removeprefix("MAV_CMD_") if entry is not None else str(command)


def result_name(result: int) -> str:
    try:
        return Result(result).name
    except ValueError:
        return f"result {result}"


@dataclass(frozen=True)
class _Text:
    """A logged STATUSTEXT row in the shape the project's chunk assembler takes."""

    text: str
    id: int
    chunk_seq: int

    def get_srcSystem(self) -> int:
        return 0

    def get_srcComponent(self) -> int:
        return 0


class EntityMapper:
    """Turns timed tables of decoded messages into Rerun batches (see the module docstring)."""

    def __init__(
        self, geometry: RobotGeometry | None = None, params: Mapping[str, float] | None = None
    ):
        self.geometry = geometry or RobotGeometry()
        #: The parameter values known so far (a log's start values, then PARAM_VALUEs).
        self._params = {k: float32(v) for k, v in (params or {}).items()}
        self._odometry = Odometry()
        self._mode: int | None = None
        self._texts = StatustextAssembler()
        self._handlers: dict[str, Callable[[Table, list[Any]], list[Batch]]] = {
            "BALANCE_STATE": self._state,
            "BALANCE_TRUTH": self._truth,
            "BALANCE_LOOP": self._loop,
            "STATUSTEXT": self._statustext,
            "COMMAND_ACK": self._command_ack,
            "PARAM_VALUE": self._param_value,
            "MISSION_ITEM_INT": self._mission_items,
        }
        self._plane = PlaneMapper()

    def static(self) -> list[tuple[str, Any]]:
        """(entity, archetype) pairs to log once, statically: series styles, the robot."""
        out: list[tuple[str, Any]] = [
            (s.path, rr.SeriesLines(names=s.name, colors=[s.color], widths=[s.width]))
            for s in e.SERIES
        ]
        out.append(
            (
                e.INNOVATION_BOUND,
                rr.SeriesLines(
                    names=list(e.INNOVATION_BOUND_NAMES),
                    colors=[(150, 150, 160), (150, 150, 160)],
                    widths=[1.0, 1.0],
                ),
            )
        )
        names = list(e.MODE_COLORS)
        out.append(
            (e.MODE, rr.StateConfiguration(values=names, colors=[e.MODE_COLORS[n] for n in names]))
        )
        out.extend(robot3d.static_parts(self.geometry))
        out.extend(self._plane.static())
        return out

    def map(self, name: str, table: Table) -> list[Batch]:
        """The batches showing ``table`` (rows of message ``name``); [] for other types."""
        handler = self._handlers.get(name)
        if handler is None or len(table) == 0:
            return []
        return handler(table, time_columns(table))

    # -- per message ---------------------------------------------------------------------

    def _state(self, t: Table, idx: list[Any]) -> list[Batch]:
        f = t.columns
        n = len(t)
        sigma2 = 2.0 * np.sqrt(np.clip(f["innovation_var"], 0.0, None)) * DEG
        out = [
            _scalars(e.PITCH_ACCEL.path, idx, f["accel_pitch"] * DEG),
            _scalars(e.PITCH.path, idx, f["pitch"] * DEG),
            _scalars(e.PITCH_REF.path, idx, f["pitch_ref"] * DEG),
            _scalars(e.POSITION.path, idx, f["x"]),
            _scalars(e.POSITION_REF.path, idx, f["x_ref"]),
            _scalars(e.YAW.path, idx, f["yaw"] * DEG),
            _scalars(e.YAW_REF.path, idx, f["yaw_ref"] * DEG),
            _scalars(e.TORQUE_LEFT.path, idx, f["torque_left"]),
            _scalars(e.TORQUE_RIGHT.path, idx, f["torque_right"]),
            _scalars(e.INNOVATION.path, idx, f["innovation"] * DEG),
            _scalars(e.INNOVATION_BOUND, idx, np.stack([sigma2, -sigma2], axis=1)),
            _scalars(e.COV_ANGLE.path, idx, f["cov_angle"] * DEG**2),
            _scalars(e.COV_ANGLE_BIAS.path, idx, f["cov_angle_bias"] * DEG**2),
            _scalars(e.COV_BIAS.path, idx, f["cov_bias"] * DEG**2),
            _scalars(e.GYRO_BIAS.path, idx, f["gyro_bias"] * DEG),
        ]
        out.extend(self._mode_changes(t, np.asarray(f["mode"], dtype=np.int64)))
        p = robot3d.poses(
            self.geometry,
            self._odometry,
            pitch_rad=np.asarray(f["pitch"], dtype=np.float64),
            x_m=np.asarray(f["x"], dtype=np.float64),
            x_ref_m=np.asarray(f["x_ref"], dtype=np.float64),
            yaw_rad=np.asarray(f["yaw"], dtype=np.float64),
        )
        out.append(
            Batch(
                robot3d.ROBOT,
                idx,
                rr.Transform3D.columns(translation=p.robot_translation),
                n,
            )
        )
        out.append(Batch(robot3d.BASE, idx, rr.Transform3D.columns(quaternion=p.robot_rotation), n))
        out.append(Batch(robot3d.BODY, idx, rr.Transform3D.columns(quaternion=p.body_rotation), n))
        for side, path in robot3d.WHEELS.items():
            out.append(
                Batch(
                    f"{path}/spin",
                    idx,
                    rr.Transform3D.columns(quaternion=p.wheel_rotation[side]),
                    n,
                )
            )
        out.append(Batch(robot3d.TARGET, idx, rr.Transform3D.columns(translation=p.target), n))
        if "north" in f and "east" in f:
            out.extend(Batch(*b) for b in self._plane.poses(t, idx, time_columns))
        return out

    def _mission_items(self, t: Table, idx: list[Any]) -> list[Batch]:
        return [Batch(*b) for b in self._plane.items(t, self._params)]

    def _mode_changes(self, t: Table, mode: np.ndarray) -> list[Batch]:
        before = np.concatenate([[-1 if self._mode is None else self._mode], mode[:-1]])
        changed = np.flatnonzero(mode != before)
        self._mode = int(mode[-1])
        if len(changed) == 0:
            return []
        rows = t.take(changed)
        idx = time_columns(rows)
        names = [mode_name(int(m)) for m in mode[changed]]
        texts = [
            f"mode {new}" if int(old) < 0 else f"mode {new} (was {mode_name(int(old))})"
            for new, old in zip(names, before[changed], strict=True)
        ]
        return [
            Batch(e.MODE, idx, rr.StateChange.columns(state=names), len(names)),
            Batch(
                e.EVENTS_MODE,
                idx,
                rr.TextLog.columns(text=texts, level=["INFO"] * len(texts)),
                len(texts),
            ),
        ]

    def _truth(self, t: Table, idx: list[Any]) -> list[Batch]:
        f = t.columns
        return [
            _scalars(e.PITCH_TRUE.path, idx, f["theta"] * DEG),
            _scalars(e.POSITION_TRUE.path, idx, f["x"]),
            _scalars(e.YAW_TRUE.path, idx, f["yaw"] * DEG),
            _scalars(e.GYRO_BIAS_TRUE.path, idx, f["gyro_bias"] * DEG),
        ]

    def _loop(self, t: Table, idx: list[Any]) -> list[Batch]:
        f = t.columns
        return [
            _scalars(e.LOOP_P99.path, idx, f["period_err_p99"]),
            _scalars(e.LOOP_MAX.path, idx, f["period_err_max"]),
            _scalars(e.LOOP_LOAD.path, idx, f["load"]),
        ]

    def _statustext(self, t: Table, idx: list[Any]) -> list[Batch]:
        f = t.columns
        rows: list[int] = []
        texts: list[str] = []
        levels: list[str] = []
        for i, (text, text_id, seq, severity) in enumerate(
            zip(f["text"], f["id"], f["chunk_seq"], f["severity"], strict=True)
        ):
            whole = self._texts.feed(_Text(decode_name(text), int(text_id), int(seq)))
            if whole is not None:
                rows.append(i)
                texts.append(whole)
                levels.append(_LEVELS.get(int(severity), "INFO"))
        return _text_batch(e.EVENTS_STATUSTEXT, t, rows, texts, levels)

    def _command_ack(self, t: Table, idx: list[Any]) -> list[Batch]:
        f = t.columns
        texts, levels = [], []
        for command, result in zip(f["command"], f["result"], strict=True):
            texts.append(f"command {command_name(int(command))}: {result_name(int(result))}")
            ok = int(result) in (Result.ACCEPTED, Result.IN_PROGRESS)
            levels.append("INFO" if ok else "WARN")
        return [Batch(e.EVENTS_COMMANDS, idx, rr.TextLog.columns(text=texts, level=levels), len(t))]

    def _param_value(self, t: Table, idx: list[Any]) -> list[Batch]:
        """A text event for each parameter that changed (not the listing at connect)."""
        f = t.columns
        rows, texts = [], []
        for i, (raw, value) in enumerate(zip(f["param_id"], f["param_value"], strict=True)):
            name, new = decode_name(raw), float32(float(value))
            old = self._params.get(name)
            self._params[name] = new
            if old is not None and not same_float32(old, new):
                rows.append(i)
                texts.append(f"parameter {name}: {_number(old)} -> {_number(new)}")
        return _text_batch(e.EVENTS_PARAMS, t, rows, texts, ["INFO"] * len(rows))


def _scalars(path: str, idx: list[Any], values: np.ndarray) -> Batch:
    values = np.asarray(values, dtype=np.float64)
    return Batch(path, idx, rr.Scalars.columns(scalars=values), len(values))


def _text_batch(
    path: str, t: Table, rows: list[int], texts: list[str], levels: list[str]
) -> list[Batch]:
    if not rows:
        return []
    sub = t.take(np.asarray(rows, dtype=np.int64))
    return [Batch(path, time_columns(sub), rr.TextLog.columns(text=texts, level=levels), len(rows))]


def _number(value: float) -> str:
    """A parameter value as the float32 it travelled as, shortest form."""
    return str(np.float32(value)) if math.isfinite(value) else str(value)


def count_rows(batches: Iterable[Batch]) -> Mapping[str, int]:
    """Rows per entity of some batches (for reports and tests)."""
    rows: dict[str, int] = {}
    for b in batches:
        rows[b.entity] = rows.get(b.entity, 0) + b.rows
    return rows
