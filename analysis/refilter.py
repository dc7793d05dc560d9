"""Re-filtering a log: the robot's filter with other Q, R on the logged inputs.

:func:`refilter` replays the log with the logged parameters (the replay identity, see
:mod:`analysis.replay`), then with the new ones, and measures both against the plant's
truth where the log has BALANCE_TRUTH. :func:`write_refiltered` writes an MCAP with
every original channel, copied as stored, and the re-filtered estimate beside them on
``/refilter/estimate`` (each message at the log time of its BALANCE_STATE row, so any
viewer overlays the two).

KF_COMP on or off changes the measurement itself, which the robot computes from its raw
sensors: that re-filtering runs the robot's whole estimator (:mod:`analysis.estimator`)
over BALANCE_SENSORS, which the on-board log holds at the loop rate.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from analysis.blockwise import Squares, blocks
from analysis.errors import BadValueError
from analysis.load import Log
from analysis.load.streamed import load_streamed
from analysis.replay import FILTER_FIELDS, FilterLog, ReplayCheck, check_replay, filter_log, fold
from analysis.replay.missing import replay_basis, what_is_missing

TOPIC: Final = "/refilter/estimate"
SCHEMA_NAME: Final = "REFILTER_ESTIMATE"
FIELDS: Final = (
    ("pitch", "rad", "re-filtered pitch"),
    ("gyro_bias", "rad/s", "re-filtered gyro bias"),
    ("cov_angle", "rad^2", "P[0][0]"),
    ("cov_angle_bias", "rad^2/s", "P[0][1]"),
    ("cov_bias", "rad^2/s^2", "P[1][1]"),
    ("innovation", "rad", "z - H x- (null where the replay restarted from the log)"),
    ("innovation_var", "rad^2", "S"),
    ("accel_pitch", "rad", "the measurement used"),
)
_KEYS: Final = ("pitch", "bias", "P00", "P01", "P11", "innovation", "S")
#: What a replay reads of a log: the filter's fields of BALANCE_STATE and the true pitch.
LOG_MESSAGES: Final = {
    "BALANCE_STATE": FILTER_FIELDS,
    "BALANCE_FILTER_INPUTS": None,
    "BALANCE_TRUTH": ("time_usec", "theta"),
}
#: The tables whose MCAP sequence numbers a replay reads: a parameter change applies to
#: the rows after it in file order (BALANCE_STATE's, and the batches' ticks).
SEQUENCED: Final = ("BALANCE_STATE", "BALANCE_FILTER_INPUTS")
#: With KF_COMP switched the robot's estimator needs the raw sensors too.
SENSOR_MESSAGES: Final = {**LOG_MESSAGES, "BALANCE_SENSORS": None}


def check_noise(name: str, value: float | None) -> None:
    """Refuse a noise parameter that is not a finite positive number (KF_ units)."""
    if value is None:
        return
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0.0):
        raise BadValueError(f"{name} must be a finite number > 0, not {value!r}")


@dataclass(frozen=True)
class FilterParams:
    """Q and R in the KF_ parameters' units (deg^2/s, deg^2/s^3, deg^2); KF_COMP."""

    q_angle: float
    q_bias: float
    r: float
    kf_comp: int

    def as_dict(self) -> dict[str, float]:
        return {
            "KF_Q_ANGLE": self.q_angle,
            "KF_Q_BIAS": self.q_bias,
            "KF_R": self.r,
            "KF_COMP": float(self.kf_comp),
        }


@dataclass
class Refiltering:
    """A re-filtering of a log: SI arrays of shape (n,) over its BALANCE_STATE rows."""

    path: str
    logged: FilterParams
    """The parameters at the start of the log (they may change within it)."""
    new: FilterParams
    time_us: NDArray[np.int64]
    log_time_ns: NDArray[np.int64]
    sequence: NDArray[np.int64]
    z: NDArray[np.floating[Any]]
    estimate: dict[str, NDArray[np.floating[Any]]]
    """OUT_KEYS: ``pitch`` as float64, the rest as float32 (what the output log holds)."""
    logged_pitch: NDArray[np.floating[Any]]
    replay: ReplayCheck
    true_pitch: NDArray[np.floating[Any]] | None = None
    """The plant's pitch at each row (NaN where BALANCE_TRUTH has no sample)."""
    rmse_deg: dict[str, float] = field(default_factory=dict)
    """Pitch error against truth: ``logged`` and ``refiltered`` (deg), where known."""
    max_channel_id: int = 0
    max_schema_id: int = 0
    clock: str = "boot"
    segment_starts: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    error_rows: NDArray[np.bool_] | None = None
    """The rows the error against truth counts (:func:`error_rows`), where truth is known."""
    missing: str = ""
    """What the log lacks for a tick-by-tick replay, and how to get it ("" if nothing)."""
    basis: str = ""
    """What the replay ran on when not BALANCE_STATE alone (the batched inputs)."""

    def plot_time(self) -> tuple[NDArray[np.float64], str]:
        """A time axis that never goes back, and its label: robot time for an on-board
        log, receive time since the start for a recording (whose robot may restart)."""
        if self.clock == "unix" and self.log_time_ns.size:
            t = (self.log_time_ns - self.log_time_ns[0]) * 1e-9
            return np.asarray(t, dtype=np.float64), "time since the recording began [s]"
        return np.asarray(self.time_us * 1e-6, dtype=np.float64), "robot time [s]"

    def summary(self) -> dict[str, Any]:
        """What `log refilter --json` prints."""
        return {
            "log": self.path,
            "samples": int(self.time_us.shape[0]),
            "segments": len(self.replay.segments),
            "logged": self.logged.as_dict(),
            "refiltered": self.new.as_dict(),
            "replay_max_pitch_diff_rad": self.replay.max_pitch_diff_rad,
            "replay_exact": self.replay.exact and not self.missing,
            "replay_missing": self.missing or None,
            "replay_basis": self.basis or None,
            "unexplained_restarts": self.replay.unexplained_restarts,
            "pitch_rmse_deg": self.rmse_deg or None,
            "max_pitch_change_deg": float(
                np.degrees(np.nanmax(np.abs(self.estimate["pitch"] - self.logged_pitch)))
            )
            if self.time_us.size
            else 0.0,
        }


def truth_at(log: Log, time_us: NDArray[np.int64]) -> NDArray[np.floating[Any]] | None:
    """The plant's pitch (rad) at each robot time in ``time_us`` (NaN where BALANCE_TRUTH
    has no sample at that time); None when the log has no truth."""
    truth = log.tables.get("BALANCE_TRUTH")
    if truth is None or len(truth) == 0:
        return None
    from protocol.log.segments import match_rows, same_rows

    th = np.asarray(truth.columns["theta"])
    # In the column's own precision (float32 from a log read in compact columns).
    kind = th.dtype if th.dtype.kind == "f" else np.float64
    if same_rows(time_us, truth.columns["time_usec"]):
        return np.asarray(th, dtype=kind)  # each row's truth is its own row: the column
    rows = match_rows(time_us, truth.columns["time_usec"])
    out = np.full(rows.shape[0], np.nan, dtype=kind)
    found = rows >= 0
    out[found] = th[rows[found]]
    return out


def take_truth(
    log: Log, owned: bool, time_us: NDArray[np.int64] | None = None
) -> NDArray[np.floating[Any]] | None:
    """The plant's pitch at each of the replay's rows (robot times ``time_us``; the
    BALANCE_STATE rows if not given) (:func:`truth_at`); a log read here (``owned``)
    then lets its BALANCE_TRUTH go, so an hour's truth is not held beside the filter's
    rows."""
    if time_us is None:
        state = log.table("BALANCE_STATE")
        if "time_usec" not in state.columns:
            return None  # filter_log says what is missing
        time_us = np.asarray(state.columns["time_usec"], dtype=np.int64)
    truth = truth_at(log, time_us)
    if owned:
        log.tables.pop("BALANCE_TRUTH", None)
    return truth


def rmse_deg(
    estimate: NDArray[np.floating[Any]], truth: NDArray[np.floating[Any]], use: NDArray[np.bool_]
) -> float:
    """RMS of estimate - truth (rad in, deg out) over the rows ``use`` where both exist."""
    # In float64 whatever the columns' precision, a block of rows at a time: the squares
    # of the finite differences in one array, averaged once, as of the whole columns.
    squares = Squares(int(np.count_nonzero(use)))
    for part in blocks(use.shape[0]):
        u = use[part]
        d = np.asarray(estimate[part][u], dtype=np.float64)
        d -= np.asarray(truth[part][u], dtype=np.float64)
        squares.add(d[np.isfinite(d)])
    return float(np.degrees(np.sqrt(squares.mean()))) if squares.k else math.nan


def loose_rows(fl: FilterLog) -> NDArray[np.bool_]:
    """Rows where the robot is loose: FALLEN, or motors off after it balanced (a stop
    lets it fall over) until it is held again (a start-up hold, or the state set from
    outside as when it is lifted). The filter's model, an accelerometer angle that is
    the pitch plus white noise, does not hold for a body falling over or lying down; a
    robot held on its stand (IDLE from the start) is not loose."""
    from analysis.replay import A_RESET
    from protocol.messages import BalanceMode
    from protocol.robot.modes import MOTOR_MODE_VALUES

    n = len(fl.mode)
    # Row numbers in 32 bits where they fit: an hour's temporaries here are its largest.
    idx = np.arange(n, dtype=np.int32 if n < 2**31 else np.int64)
    motor = np.zeros(n, dtype=bool)
    for m in MOTOR_MODE_VALUES:  # np.isin would make int64 temporaries of the modes
        motor |= fl.mode == m
    off = (fl.mode == int(BalanceMode.IDLE)) | (fl.mode == int(BalanceMode.FALLEN))
    starts = off & np.concatenate([[False], motor[:-1]])
    held = motor | ((fl.action & A_RESET) != 0)
    held[fl.unexplained] = True
    last_start = np.where(starts, idx, -1)
    np.maximum.accumulate(last_start, out=last_start)
    held &= ~starts
    last_held = np.where(held, idx, -1)
    del idx, held
    np.maximum.accumulate(last_held, out=last_held)
    loose: NDArray[np.bool_] = (last_start > last_held) & ~motor
    loose |= fl.mode == int(BalanceMode.FALLEN)
    return loose


def error_rows(fl: FilterLog) -> NDArray[np.bool_]:
    """Rows where an estimate error means something: the robot not loose (see
    :func:`loose_rows`), and past the first second after every restart of the filter
    from KF_P0 (its transient; a replay that goes on from the logged state after a gap
    has none)."""
    ok: NDArray[np.bool_] = ~loose_rows(fl)
    for k in settling_starts(fl).tolist():
        ok[k : k + max(1, round(1.0 / fl.dt_s))] = False
    return ok


def settling_starts(fl: FilterLog) -> NDArray[np.int64]:
    """Rows after which the filter settles: its restarts from KF_P0 at STARTUP, the log's
    first row when the log begins in STARTUP (a robot that just booted), and the rows
    where its state was set from outside (a robot lifted by hand: the accelerometer
    compensation still carries the motion before it)."""
    from protocol.messages import BalanceMode

    rows = np.flatnonzero((fl.action & 2) != 0)
    if len(fl) and int(fl.mode[0]) == int(BalanceMode.STARTUP):
        rows = np.concatenate([[0], rows])
    d = fl.decimation
    if d is None or not d.decimated or fl.from_batches:
        # Rows of a decimated log without its batches are all "unexplained": their
        # estimates are the robot's own, settled, and count.
        rows = np.union1d(rows, fl.unexplained)
    return rows.astype(np.int64)


#: The re-filtered estimate as the output log holds it: float32 but for the pitch, which
#: the error against truth and the change from the logged pitch are computed from.
_FLOAT32_KEYS: Final = ("bias", "P00", "P01", "P11", "innovation", "S")


def refilter(
    log: Log | str | Path,
    *,
    q_angle: float | None = None,
    q_bias: float | None = None,
    r: float | None = None,
    kf_comp: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Refiltering:
    """Re-run the robot's filter over a log with new Q, R (KF_ units; None keeps the
    logged value) and KF_COMP (None keeps it).

    Raises BadValueError for a Q or R that is not finite and positive, MissingDataError
    for a log without the filter's inputs (or, for KF_COMP, without BALANCE_SENSORS).
    """
    for name, value in (("q_angle", q_angle), ("q_bias", q_bias), ("r", r)):
        check_noise(name, value)
    if kf_comp is not None and kf_comp not in (0, 1):
        raise BadValueError(f"kf_comp must be 0 or 1, not {kf_comp!r}")
    owned = not isinstance(log, Log)
    if not isinstance(log, Log):
        log = load_streamed(
            log,
            LOG_MESSAGES if kf_comp is None else SENSOR_MESSAGES,
            progress=progress,
            sequences=SEQUENCED,  # where the parameter changes apply
        )
    state = log.table("BALANCE_STATE")
    fl = filter_log(log, consume=owned)
    truth = take_truth(log, owned, fl.time_us)
    log_time_ns = state.log_time_ns if fl.log_time_ns is None else fl.log_time_ns
    sequence = state.sequence if fl.sequence is None else fl.sequence
    logged_comp = int(log.params.get("KF_COMP", 1.0))
    logged = FilterParams(float(fl.q_angle[0]), float(fl.q_bias[0]), float(fl.r[0]), logged_comp)
    new = FilterParams(
        logged.q_angle if q_angle is None else float(q_angle),
        logged.q_bias if q_bias is None else float(q_bias),
        logged.r if r is None else float(r),
        logged_comp if kf_comp is None else int(kf_comp),
    )
    comp_rows = (fl.flags & 4) != 0
    est: dict[str, NDArray[np.floating[Any]]] | None = None
    z: NDArray[np.floating[Any]]
    if kf_comp is not None and bool(np.any(comp_rows != bool(kf_comp))):
        from analysis.estimator import refilter_from_sensors

        full = refilter_from_sensors(
            log, fl, kf_comp=int(kf_comp), q_angle=q_angle, q_bias=q_bias, r=r
        )
        z = full.pop("z")
        est = {k: v.astype(np.float32) if k in _FLOAT32_KEYS else v for k, v in full.items()}
        del full
    path, max_channel_id, max_schema_id, clock = (
        log.path,
        log.max_channel_id,
        log.max_schema_id,
        log.clock,
    )
    # The replays need the filter's rows alone: a log given by its path is let go.
    del log, state
    replay = check_replay(fl)
    if est is None:
        est = fold(fl, q_angle=q_angle, q_bias=q_bias, r=r, float32=_FLOAT32_KEYS)
        z = fl.z
    out = Refiltering(
        path=path,
        logged=logged,
        new=new,
        time_us=fl.time_us,
        log_time_ns=log_time_ns,
        sequence=sequence,
        z=z,
        estimate=est,
        # A copy: the rest of the logged state is not kept (an hour's is 23 MB).
        logged_pitch=fl.seed[0].copy(),
        replay=replay,
        max_channel_id=max_channel_id,
        max_schema_id=max_schema_id,
        clock=clock,
        segment_starts=np.asarray([s.start for s in fl.segments[1:]], dtype=np.int64),
        missing=what_is_missing(fl),
        basis=replay_basis(fl),
    )
    if truth is not None:
        use = error_rows(fl)
        out.true_pitch = truth
        out.error_rows = use
        # Both on the same rows: where BALANCE_STATE was decimated, ticks only a batch of
        # the filter's inputs holds have a re-filtered pitch but no logged one.
        both = use & np.isfinite(fl.seed[0])
        out.rmse_deg = {
            "logged": rmse_deg(fl.seed[0], truth, both),
            "refiltered": rmse_deg(est["pitch"], truth, both),
        }
    return out


def _schema() -> bytes:
    props: dict[str, Any] = {"time_usec": {"type": "integer", "description": "us since boot"}}
    for name, unit, desc in FIELDS:
        # The description names the type first, as the dialect's schemas do (float32).
        props[name] = {"type": ["number", "null"], "description": f"float, unit {unit}: {desc}"}
    return json.dumps(
        {
            "title": SCHEMA_NAME,
            "description": "The robot's Kalman filter re-run on the logged inputs",
            "type": "object",
            "properties": props,
        }
    ).encode()


#: Re-filtered rows per chunk written: about 1 MB of records.
CHUNK_ROWS: Final = 4000


def encode_records(
    result: Refiltering, channel_id: int, rows: NDArray[np.int64]
) -> NDArray[np.uint8]:
    """MCAP message records of the re-filtered estimate at ``rows`` (indexes into the
    BALANCE_STATE rows), in the log's own number format: float32 values with 9
    significant digits (exact), NaN as null. Compiled: an hour's rows take a second."""
    from numba.typed import List

    from protocol.log import jsoncols as jc

    e = result.estimate
    cols = [e["pitch"], e["bias"], e["P00"], e["P01"], e["P11"], e["innovation"], e["S"], result.z]
    floats = np.vstack([c[rows] for c in cols]).astype(np.float32).astype(np.float64)
    ints = result.time_us[rows].reshape(1, -1).astype(np.int64)
    int_keys = List([np.frombuffer(b'"time_usec":', dtype=np.uint8)])
    float_keys = List([np.frombuffer(f'"{n}":'.encode(), dtype=np.uint8) for n, _u, _d in FIELDS])
    bound = rows.shape[0] * (31 + 2 + 40 + sum(len(n) + 4 + 16 for n, _u, _d in FIELDS))
    out = np.empty(bound, dtype=np.uint8)
    n = jc.encode_messages(
        channel_id,
        int_keys,
        np.ascontiguousarray(ints),
        float_keys,
        np.ascontiguousarray(floats),
        np.ascontiguousarray(result.log_time_ns[rows]),
        np.ascontiguousarray(result.sequence[rows] & 0xFFFFFFFF),
        out,
    )
    return out[:n]


def write_refiltered(
    result: Refiltering,
    out: str | Path,
    *,
    progress: Callable[[int, int], None] | None = None,
) -> Path:
    """Write the log of ``result`` again at ``out`` with the re-filtered estimate beside
    its channels (a re-filtering already in it is replaced). Written to a temporary file
    first, so nothing half-written is left behind."""
    from analysis.outputs import atomic_output
    from protocol.log.chunks import ChunkWriter
    from protocol.log.records import (
        ChannelRec,
        ChunkRec,
        MetadataRec,
        ScanState,
        SchemaRec,
        file_size,
        read_summary,
        scan,
    )

    source = Path(result.path)
    times = result.log_time_ns
    order = np.argsort(times, kind="stable")
    times_sorted = times[order]
    meta = {
        "source_log": str(source),
        **{k: repr(v) for k, v in result.new.as_dict().items()},
        "replay_max_pitch_diff_rad": repr(result.replay.max_pitch_diff_rad),
    }
    with atomic_output(out) as tmp, open(source, "rb") as src, open(tmp, "wb") as dst:
        size = file_size(src)
        summary = read_summary(src, size)
        src.seek(0)
        w = ChunkWriter(dst)
        old: set[int] = set()

        def declare(rec: SchemaRec | ChannelRec) -> None:
            if isinstance(rec, SchemaRec):
                if rec.name != SCHEMA_NAME:
                    w.add_schema(rec)
            elif rec.topic == TOPIC:
                old.add(rec.id)
            else:
                w.add_channel(rec)

        if summary is not None:
            for sc in summary.schemas.values():
                declare(sc)
            for ch in summary.channels.values():
                declare(ch)
        schema_id = max(result.max_schema_id, *w.schema_ids, 0) + 1
        channel_id = max(result.max_channel_id, *w.channel_ids, *old, 0) + 1
        w.add_schema(SchemaRec(schema_id, SCHEMA_NAME, "jsonschema", _schema()))
        w.add_channel(ChannelRec(channel_id, schema_id, TOPIC, "json", meta))
        done = 0

        def emit_until(t_end: int | None) -> None:
            # The new chunks follow the original ones they overlap, a few seconds at a
            # time, so that a streaming reader sees the log in about time order.
            nonlocal done
            stop = (
                len(order) if t_end is None else int(np.searchsorted(times_sorted, t_end, "right"))
            )
            if stop - done >= CHUNK_ROWS or (t_end is None and stop > done):
                w.add_records(encode_records(result, channel_id, order[done:stop]))
                done = stop

        metadata: list[MetadataRec] = []
        state = ScanState()
        tick = (lambda d: progress(d, size)) if progress is not None else None
        for rec in scan(src, state, where=str(source), progress=tick):
            if isinstance(rec, SchemaRec | ChannelRec):
                declare(rec)
            elif isinstance(rec, MetadataRec):
                metadata.append(rec)
            elif isinstance(rec, ChunkRec) and rec.records is not None:
                if old and _only_channels(rec, old):
                    continue
                w.copy_chunk(rec)
                emit_until(rec.end_ns)
        emit_until(None)
        for md in metadata:
            if md.name != "refilter":
                w.add_metadata(md.name, md.data)
        w.add_metadata("refilter", meta)
        w.finish()
    return Path(out)


def _only_channels(chunk: Any, channels: set[int]) -> bool:
    """Whether every message of a chunk is on one of ``channels``."""
    from protocol.log.chunks import chunk_channels

    present = chunk_channels(chunk.records)
    return bool(present) and present <= channels
