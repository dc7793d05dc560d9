"""Control metrics: pure functions of telemetry arrays.

The small functions take 1-D arrays of equal length (shape (n,)) and return floats, or
None where a quantity does not exist (a signal that never settles). :func:`control_metrics`
combines them over a run's telemetry (message -> field -> column, as the simulator returns
and the log loader gives) into a :class:`ControlMetrics`; ``sim scenario --json`` and
``log summary`` print it (:meth:`ControlMetrics.as_dict`).

Times are measured from when the motors engage (the first BALANCE_STATE sample with the
MOTORS_ON flag, i.e. the end of the start-up hold), because nothing is controlled before.
The plant's truth (BALANCE_TRUTH) is used when the telemetry has it, the estimate
(BALANCE_STATE) otherwise; ``source`` says which.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from analysis.blockwise import BLOCK, LastRow, Maximum, Squares, blocks, first_true, last_true
from protocol.log.segments import never_back
from protocol.messages import BalanceMode, StateFlags

PITCH_BAND_DEG = 0.5
POSITION_BAND_M = 0.02

Columns = Mapping[str, NDArray[Any]]


def _int(a: ArrayLike) -> NDArray[np.integer[Any]]:
    """An integer column as it is stored (any integer type), else as int64."""
    out = np.asarray(a)
    return out if out.dtype.kind in "iu" else out.astype(np.int64)


def _arr(a: ArrayLike) -> NDArray[np.float64]:
    return np.asarray(a, dtype=np.float64)


def float_column(a: ArrayLike) -> NDArray[np.floating[Any]]:
    """A float column as it is stored (float32 in a compact log), else as float64: for
    the code that converts only the rows it computes with."""
    out = np.asarray(a)
    return out if out.dtype.kind == "f" else out.astype(np.float64)


def settling_time(t: ArrayLike, y: ArrayLike, target: float, band: float) -> float | None:
    """Time (same unit as ``t``, from ``t[0]``) after which ``|y - target| <= band`` holds
    to the end; 0.0 if it always holds, None if the last sample is outside the band."""
    tt, yy = _arr(t), float_column(y)
    if tt.size == 0:
        return None
    # The last row outside, from the end a block at a time: no whole-length temporaries.
    last: int | None = None
    for part in reversed(list(blocks(yy.size))):
        k = last_true(np.abs(_arr(yy[part]) - target) > band)
        if k is not None:
            last = part.start + k
            break
    if last is None:
        return 0.0
    if last == tt.size - 1:
        return None
    return float(tt[last + 1] - tt[0])


def overshoot(y: ArrayLike, start: float, target: float, band: float = 0.0) -> float:
    """Largest excursion of ``y`` beyond ``target``, away from ``start`` (>= 0, y's unit).

    0.0 when ``|target - start| <= band``: a hold has no direction to overshoot in (its
    excursions are errors, not overshoot), and noise in ``start`` must not pick one."""
    yy = _arr(y)
    if yy.size == 0 or abs(target - start) <= band:
        return 0.0
    direction = 1.0 if target > start else -1.0
    return float(max(0.0, np.max(direction * (yy - target))))


def rms(y: ArrayLike) -> float:
    """Root mean square of ``y`` (0.0 when empty)."""
    yy = _arr(y)
    return float(np.sqrt(np.mean(yy * yy))) if yy.size else 0.0


def max_abs(y: ArrayLike) -> float:
    """Largest |y| (0.0 when empty)."""
    yy = _arr(y)
    return float(np.max(np.abs(yy))) if yy.size else 0.0


def rms_max_of_difference(
    a: ArrayLike, b: ArrayLike, rows: NDArray[np.bool_], block: int = BLOCK
) -> tuple[float, float]:
    """:func:`rms` and :func:`max_abs` of ``(a - b)[rows]`` in float64, a block of rows
    at a time (:mod:`analysis.blockwise`): the same values, without whole-length
    float64 temporaries of ``a``, ``b`` and their difference."""
    aa, bb = np.asarray(a), np.asarray(b)
    largest, squares = Maximum(), Squares(int(np.count_nonzero(rows)))
    for part in blocks(aa.size, block):
        s = rows[part]
        d = np.subtract(aa[part][s], bb[part][s], dtype=np.float64)
        squares.add(d)
        largest.add(np.abs(d))
    if squares.k == 0:
        return 0.0, 0.0
    return float(np.sqrt(squares.mean())), largest.value or 0.0


@dataclass(frozen=True)
class Torques:
    """:func:`torque_use`: total and per-wheel torque over the rows asked for (N m)."""

    peak_total: float
    rms_total: float
    peak_wheel: float
    saturated_fraction: float


def torque_use(
    torque_left: ArrayLike,
    torque_right: ArrayLike,
    rows: NDArray[np.bool_],
    flags: ArrayLike,
    block: int = BLOCK,
) -> Torques:
    """Peak and RMS of the total torque, the peak wheel torque and the share of rows
    with the SATURATED flag, over ``rows`` (a mask), a block of rows at a time."""
    tl_col, tr_col, fl = np.asarray(torque_left), np.asarray(torque_right), _int(flags)
    total, left, right = Maximum(), Maximum(), Maximum()
    squares = Squares(int(np.count_nonzero(rows)))
    saturated = 0
    for part in blocks(tl_col.size, block):
        s = rows[part]
        tl, tr = _arr(tl_col[part])[s], _arr(tr_col[part])[s]
        both = tl + tr
        squares.add(both)
        total.add(np.abs(both))
        left.add(np.abs(tl))
        right.add(np.abs(tr))
        saturated += int(np.count_nonzero(fl[part][s] & int(StateFlags.SATURATED)))
    if squares.k == 0:
        return Torques(0.0, 0.0, 0.0, 0.0)
    return Torques(
        peak_total=total.value or 0.0,
        rms_total=float(np.sqrt(squares.mean())),
        peak_wheel=max(left.value or 0.0, right.value or 0.0),
        saturated_fraction=saturated / squares.k,
    )


def peak_torque(torque_left: ArrayLike, torque_right: ArrayLike) -> float:
    """Largest |C_L + C_R| (N m), the total the balance law asks of both wheels."""
    return max_abs(_arr(torque_left) + _arr(torque_right))


def fell(theta_rad: ArrayLike, mode: ArrayLike | None, fs_tilt_deg: float) -> bool:
    """True if |theta| went beyond FS_TILT or the robot reported FALLEN."""
    if max_abs(theta_rad) > math.radians(fs_tilt_deg):
        return True
    return mode is not None and bool(np.any(np.asarray(mode) == int(BalanceMode.FALLEN)))


def _fs_tilt_deg(params: Any) -> float:
    if isinstance(params, Mapping):
        return float(params.get("FS_TILT", 45.0))
    if dataclasses.is_dataclass(params):
        from protocol.params import to_values

        return float(to_values(params).get("FS_TILT", 45.0))
    return 45.0


def _hold_rows(t_src: NDArray[Any], t_dst: NDArray[Any]) -> NDArray[np.intp]:
    """The row of ``t_src`` whose value a zero-order hold of values sampled at ``t_src``
    gives at each of ``t_dst``."""
    idx = np.searchsorted(t_src, t_dst, side="right")
    idx -= 1
    np.clip(idx, 0, max(0, t_src.size - 1), out=idx)
    return idx


def _opt(v: float | None) -> float | None:
    """A time in seconds, to the microsecond of the telemetry clock (None stays None)."""
    return None if v is None or not math.isfinite(v) else round(float(v), 6)


NO_SAMPLES: Final = "no BALANCE_STATE samples"
NEVER_ENGAGED: Final = "the motors never engaged"


@dataclass(frozen=True)
class ControlMetrics:
    """Settling times, errors, torque use and fall of a run (:func:`control_metrics`).

    Times in seconds; ``t0_s`` and ``t1_s`` on the robot's clock (since boot), the others
    from ``t0_s``. ``t0_s`` is None when the run has no BALANCE_STATE sample or the motors
    never engaged (``note`` says which); ``t1_s`` is None after a fall (the run measured
    goes to the end). The measures from ``fell_after_s`` on are all None when no sample
    lies inside the run measured; ``fell_after_s``, ``pitch_settling_s`` and
    ``position_settling_s`` may be None on their own (no fall, never settled, PITCH mode).
    """

    source: str
    """"truth" (BALANCE_TRUTH, the plant's) or "estimate" (BALANCE_STATE, the robot's)."""
    fell: bool
    t0_s: float | None
    duration_s: float | None
    t1_s: float | None = None
    note: str | None = None
    fell_after_s: float | None = None
    pitch_settling_s: float | None = None
    position_settling_s: float | None = None
    pitch_band_deg: float | None = None
    position_band_m: float | None = None
    max_abs_pitch_deg: float | None = None
    rms_pitch_deg: float | None = None
    max_abs_pitch_error_deg: float | None = None
    max_abs_position_error_m: float | None = None
    rms_position_error_m: float | None = None
    final_position_error_m: float | None = None
    position_overshoot_m: float | None = None
    peak_torque_nm: float | None = None
    peak_wheel_torque_nm: float | None = None
    saturated_fraction: float | None = None

    def as_dict(self) -> dict[str, Any]:
        """The metrics as JSON-ready values, keys as ``sim scenario --json`` prints them:
        only those a run of this kind has, in the order they were found."""
        out: dict[str, Any] = {"source": self.source}
        if self.t0_s is None:
            if self.duration_s is None:  # no samples at all
                out.update(t0_s=None, fell=self.fell)
            else:  # the motors never engaged
                out.update(fell=self.fell, t0_s=None, duration_s=self.duration_s)
            out["note"] = self.note
            return out
        if self.t1_s is not None:
            out["t1_s"] = self.t1_s
        out.update(fell=self.fell, t0_s=self.t0_s, duration_s=self.duration_s)
        if self.max_abs_pitch_deg is not None:
            out.update((name, getattr(self, name)) for name in _MEASURES)
        return out


# The measures of a run with samples inside it, in the order `as_dict` gives them.
_MEASURES: Final = tuple(
    f.name
    for f in dataclasses.fields(ControlMetrics)
    if f.name not in ("source", "fell", "t0_s", "duration_s", "t1_s", "note")
)


def control_metrics(
    telemetry: Mapping[str, Columns], params: Any, *, block: int = BLOCK
) -> ControlMetrics:
    """Settling times, errors, torque use and fall of a run.

    Args:
        telemetry: message -> field -> column; needs BALANCE_STATE (time_usec, pitch,
            pitch_ref, x, x_ref, torque_left, torque_right, mode, flags); BALANCE_TRUTH
            (time_usec, theta, x) is used when present.
        params: the RobotParams in force, or a MAVLink name -> value mapping (FS_TILT).

    Returns the :class:`ControlMetrics`: ``source`` ("truth" or "estimate"),
    ``t0_s`` (motors on, s since boot), ``duration_s``, ``pitch_settling_s`` (0.5 deg
    band around the final pitch target: the pitch reference in PITCH mode, else 0),
    ``position_settling_s`` (2 cm band around the final x_ref; None in PITCH mode),
    ``max_abs_pitch_deg``, ``rms_pitch_deg``, ``max_abs_position_error_m``,
    ``rms_position_error_m``, ``final_position_error_m``, ``position_overshoot_m`` (0.0
    when the final x_ref is within the 2 cm band of the start: a hold),
    ``peak_torque_nm``, ``peak_wheel_torque_nm``, ``saturated_fraction``, ``fell``,
    ``fell_after_s``. Times are from ``t0_s``. The run measured ends at ``t1_s``, the last
    sample with the motors on, when a command switched them off (a robot stopped falls
    over loose: no fall of the controller's); after a fall (FALLEN) it runs to the end
    and ``t1_s`` is None.
    """
    state = telemetry.get("BALANCE_STATE", {})
    truth = telemetry.get("BALANCE_TRUTH", {})
    fs_tilt = _fs_tilt_deg(params)
    n_state = len(state.get("time_usec", ()))
    use_truth = len(truth.get("time_usec", ())) > 0
    source = "truth" if use_truth else "estimate"
    if n_state == 0:
        return ControlMetrics(source, fell=False, t0_s=None, duration_s=None, note=NO_SAMPLES)

    # The state's clock as integers: the times of its rows (in s) are made where needed,
    # a block at a time; a search finds the same rows in either.
    us_state = np.asarray(state["time_usec"], dtype=np.int64)

    def state_times(rows: slice) -> NDArray[np.float64]:
        return np.asarray(us_state[rows], dtype=np.float64) * 1e-6

    def state_run(t0: float, t1: float) -> NDArray[np.bool_]:
        """The state's rows with t0 <= t <= t1."""
        out = np.empty(us_state.size, dtype=bool)
        for rows in blocks(us_state.size, block):
            t = state_times(rows)
            np.greater_equal(t, t0, out=out[rows])
            out[rows] &= t <= t1
        return out

    # Compared and masked only: the columns as stored (a compact log's are one byte).
    flags = _int(state["flags"])
    mode = _int(state["mode"])
    on = (flags & int(StateFlags.MOTORS_ON)) != 0
    first_on, last_on = first_true(on), last_true(on)
    del on
    t_col = (truth if use_truth else state)["time_usec"]
    theta_col, x_col = (truth["theta"], truth["x"]) if use_truth else (state["pitch"], state["x"])
    n_sig = len(t_col)
    tilt = math.radians(fs_tilt)

    def signal(rows: slice) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The signals' times and pitch of a block, as whole-column code makes them."""
        t = np.asarray(t_col[rows], dtype=np.float64) * 1e-6
        return t, _arr(theta_col[rows])

    if first_on is None or last_on is None:
        largest = Maximum()
        for rows in blocks(n_sig, block):
            largest.add(np.abs(signal(rows)[1]))
        return ControlMetrics(
            source,
            fell=(largest.value or 0.0) > tilt or bool(np.any(mode == int(BalanceMode.FALLEN))),
            t0_s=None,
            duration_s=0.0,
            note=NEVER_ENGAGED,
        )
    t0 = float(state_times(slice(first_on, first_on + 1))[0])
    # The controlled run ends with the last tick the motors were on, unless the tilt
    # failsafe ended it: after a commanded stop the robot falls over loose, which is no
    # fall of the controller's and no part of its settling.
    t1_s: float | None = None
    if np.any((mode == int(BalanceMode.FALLEN)) & state_run(t0, math.inf)):
        t1 = math.inf
    else:
        t1 = float(state_times(slice(last_on, last_on + 1))[0])
        t1_s = _opt(t1)
    st_sel = state_run(t0, t1)
    fallen_in_run = bool(np.any(mode[st_sel] == int(BalanceMode.FALLEN)))

    # The state's row held at each signal row, searched for all at once: the search of an
    # unsorted clock (a restart) depends on the keys searched together.
    us_sig = np.asarray(t_col, dtype=np.int64)
    whole: NDArray[np.integer[Any]] | None = None
    if not never_back(us_state):
        whole = _hold_rows(us_state, us_sig)
        if us_state.size < 2**31:  # half the memory held through the run's folds
            whole = whole.astype(np.int32)

    def held(rows: slice) -> NDArray[np.integer[Any]]:
        """The state's rows held at the signal rows ``rows``: searched a block at a time
        on a clock that never goes back, where the keys searched together do not matter."""
        return _hold_rows(us_state, us_sig[rows]) if whole is None else whole[rows]

    # The run's rows of the signals, and where it first fell.
    sel = np.empty(n_sig, dtype=bool)
    beyond_in_run = False
    fallen_row: int | None = None
    for rows in blocks(n_sig, block):
        t, theta = signal(rows)
        s = sel[rows]
        np.greater_equal(t, t0, out=s)
        s &= t <= t1
        beyond = np.abs(theta) > tilt
        beyond_in_run = beyond_in_run or bool(np.any(beyond[s]))
        if fallen_row is None:
            k = first_true((beyond | (mode[held(rows)] == int(BalanceMode.FALLEN))) & s)
            fallen_row = None if k is None else rows.start + k
    first, last = first_true(sel), last_true(sel)
    run = ControlMetrics(
        source,
        fell=beyond_in_run or fallen_in_run,
        t0_s=_opt(t0),
        duration_s=_opt(float(signal(slice(last, last + 1))[0][0] - t0))
        if last is not None
        else 0.0,
        t1_s=t1_s,
    )
    if first is None or last is None:
        return run

    def at_row(k: int) -> tuple[float, float, float, float, int]:
        """Time, position, x_ref, pitch_ref and mode held at signal row ``k``."""
        t = signal(slice(k, k + 1))[0]
        a = int(held(slice(k, k + 1))[0])
        return (
            float(t[0]),
            float(_arr(x_col[k : k + 1])[0]),
            float(_arr(state["x_ref"][a : a + 1])[0]),
            float(_arr(state["pitch_ref"][a : a + 1])[0]),
            int(mode[a]),
        )

    t_first, x_first = at_row(first)[:2]
    _, x_last, xr_last, pr_last, md_last = at_row(last)
    in_pitch_mode = md_last == int(BalanceMode.PITCH)
    pitch_target = pr_last if in_pitch_mode else 0.0
    x_target = xr_last
    pitch_band, n_run = math.radians(PITCH_BAND_DEG), int(np.count_nonzero(sel))
    direction = 1.0 if x_target > x_first else -1.0
    has_overshoot = abs(x_target - x_first) > POSITION_BAND_M
    max_th, max_th_err, max_err_x, over = Maximum(), Maximum(), Maximum(), Maximum()
    pitch_out, x_out = LastRow(), LastRow()
    squares = Squares(n_run)

    def run_block(rows: slice) -> tuple[NDArray[np.intp], Any, Any, Any, Any]:
        """A block's run rows: their numbers, pitch, position, x_ref and pitch_ref."""
        s = sel[rows]
        theta = _arr(theta_col[rows])
        at = held(rows)[s]
        return (
            np.flatnonzero(s) + rows.start,
            theta[s],
            _arr(x_col[rows])[s],
            _arr(state["x_ref"][at]),
            _arr(state["pitch_ref"][at]),
        )

    for rows in blocks(n_sig, block):
        if not sel[rows].any():
            continue
        numbers, th, xs, xr, pr = run_block(rows)
        max_th.add(np.abs(th))
        max_th_err.add(np.abs(th - pr))
        pitch_out.add(numbers, np.abs(th - pitch_target) > pitch_band)
        x_out.add(numbers, np.abs(xs - x_target) > POSITION_BAND_M)
        max_err_x.add(np.abs(xs - xr))
        if has_overshoot:
            over.add(direction * (xs - x_target))
        squares.add(th)
    rms_th = float(np.sqrt(squares.mean()))
    squares.k = 0
    for rows in blocks(n_sig, block):
        if sel[rows].any():
            _, _, xs, xr, _ = run_block(rows)
            squares.add(xs - xr)
    rms_x = float(np.sqrt(squares.mean()))
    del squares

    def settled(out: LastRow) -> float | None:
        """settling_time over the run's rows: from its first row to the row after the last
        one outside the band."""
        if out.row is None:
            return 0.0
        if out.row == last:
            return None
        k = first_true(sel[out.row + 1 :])
        assert k is not None
        return float(signal(slice(out.row + 1 + k, out.row + 2 + k))[0][0] - t_first)

    peak_total, peak_left, peak_right = Maximum(), Maximum(), Maximum()
    tl_col, tr_col = state["torque_left"], state["torque_right"]
    saturated = 0
    for rows in blocks(us_state.size, block):
        s = st_sel[rows]
        tl, tr = _arr(tl_col[rows])[s], _arr(tr_col[rows])[s]
        peak_total.add(np.abs(tl + tr))
        peak_left.add(np.abs(tl))
        peak_right.add(np.abs(tr))
        saturated += int(np.count_nonzero(flags[rows][s] & int(StateFlags.SATURATED)))
    n_st = int(np.count_nonzero(st_sel))
    return dataclasses.replace(
        run,
        fell_after_s=_opt(float(signal(slice(fallen_row, fallen_row + 1))[0][0] - t0))
        if fallen_row is not None
        else None,
        pitch_settling_s=_opt(settled(pitch_out)),
        position_settling_s=None if in_pitch_mode else _opt(settled(x_out)),
        pitch_band_deg=PITCH_BAND_DEG,
        position_band_m=POSITION_BAND_M,
        max_abs_pitch_deg=math.degrees(max_th.value or 0.0),
        rms_pitch_deg=math.degrees(rms_th),
        max_abs_pitch_error_deg=math.degrees(max_th_err.value or 0.0),
        max_abs_position_error_m=max_err_x.value or 0.0,
        rms_position_error_m=rms_x,
        final_position_error_m=float(abs(x_last - xr_last)),
        position_overshoot_m=max(0.0, over.value) if over.value is not None else 0.0,
        peak_torque_nm=peak_total.value or 0.0,
        peak_wheel_torque_nm=max(peak_left.value or 0.0, peak_right.value or 0.0),
        saturated_fraction=saturated / n_st if n_st else 0.0,
    )


# ---------------------------------------------------------------- steps, holds, modes
def steady_state_error(
    t: ArrayLike, y: ArrayLike, target: float, window: float = 1.0
) -> float | None:
    """Mean |y - target| over the last ``window`` (t's unit) of the signal; None if empty."""
    tt, yy = _arr(t), _arr(y)
    if tt.size == 0:
        return None
    sel = tt >= tt[-1] - window
    return float(np.mean(np.abs(yy[sel] - target)))


@dataclass(frozen=True)
class StepResponse:
    """How a signal answered a step of its reference; ``overshoot`` and
    ``steady_state_error`` in the signal's unit."""

    settling_s: float | None
    """From the start of the response; None if it never settled."""
    overshoot: float
    steady_state_error: float | None


def step_response(
    t: ArrayLike, y: ArrayLike, start: float, target: float, band: float
) -> StepResponse:
    """Settling time (from t[0]), overshoot beyond ``target`` away from ``start``, and the
    steady-state error (last second) of a response ``y`` to a step ``start -> target``."""
    return StepResponse(
        settling_s=_opt(settling_time(t, y, target, band)),
        overshoot=overshoot(y, start, target, band),
        steady_state_error=steady_state_error(t, y, target),
    )


@dataclass(frozen=True)
class Step:
    """One step of a reference and the response to it. ``start``, ``target``,
    ``overshoot`` and ``steady_state_error`` are in the reference's unit (m for a
    position; rad from :func:`reference_steps`, deg in a summary's pitch steps)."""

    t_s: float | None
    start: float
    target: float
    reference_moves_for_s: float | None
    settling_s: float | None
    overshoot: float
    steady_state_error: float | None

    def as_dict(self) -> dict[str, Any]:
        """As JSON-ready values (``from`` and ``to`` for ``start`` and ``target``)."""
        return {
            "t_s": self.t_s,
            "from": self.start,
            "to": self.target,
            "reference_moves_for_s": self.reference_moves_for_s,
            "settling_s": self.settling_s,
            "overshoot": self.overshoot,
            "steady_state_error": self.steady_state_error,
        }


def runs_of(values: ArrayLike) -> list[tuple[int, int]]:
    """(start, stop) row ranges over which ``values`` stays the same."""
    v = np.asarray(values)
    if v.size == 0:
        return []
    return _runs_between(np.flatnonzero(v[1:] != v[:-1]) + 1, v.size)


def _runs_between(cut: NDArray[np.intp], n: int) -> list[tuple[int, int]]:
    """The (start, stop) ranges of rows ``0 .. n`` that the rows ``cut`` (ascending, each
    the first row of a new run) divide."""
    starts = np.concatenate([[0], cut])
    stops = np.concatenate([cut, [n]])
    return list(zip(starts.tolist(), stops.tolist(), strict=True))


@dataclass(frozen=True)
class ModeStretch:
    """A stretch of one mode: its name and when it began and ended (s)."""

    mode: str
    start_s: float | None
    end_s: float | None

    def as_dict(self) -> dict[str, Any]:
        """As JSON-ready values."""
        return dataclasses.asdict(self)


def mode_timeline(t: ArrayLike, mode: ArrayLike) -> list[ModeStretch]:
    """The modes in order: name, start and end time (t's unit), one entry per stretch."""
    tt, md = _arr(t), _int(mode)
    out = []
    for a, b in runs_of(md):
        try:
            name = BalanceMode(int(md[a])).name
        except ValueError:
            name = str(int(md[a]))
        end = float(tt[b]) if b < tt.size else float(tt[-1])
        out.append(ModeStretch(name, _opt(float(tt[a])), _opt(end)))
    return out


_POSITION_MODES = (
    int(BalanceMode.BALANCE),
    int(BalanceMode.DRIVE),
    int(BalanceMode.GOTO),
    int(BalanceMode.MANUAL),
    int(BalanceMode.MISSION),
    int(BalanceMode.RTL),
)


def reference_steps(
    t: ArrayLike,
    ref: ArrayLike,
    active: ArrayLike,
    y: ArrayLike,
    band: float,
    tol: float = 1e-6,
) -> list[Step]:
    """The steps of a reference while ``active`` (bool per row): each change of ``ref``
    (a jump or a ramp) to a new constant value farther than ``band`` from where it
    started, with :func:`step_response` of ``y`` from the change until the next one."""
    tt, rr, yy = _arr(t), float_column(ref), float_column(y)
    act = np.asarray(active, dtype=bool)
    if tt.size < 2:
        return []
    moving = np.zeros(tt.size, dtype=bool)
    step = np.subtract(rr[1:], rr[:-1], dtype=np.float64)
    np.abs(step, out=step)
    moving[1:] = step > tol
    del step
    moving[1:] &= act[1:]
    moving[1:] &= act[:-1]
    steps: list[Step] = []
    k = 1
    n = tt.size
    while k < n:
        if not moving[k]:
            k += 1
            continue
        a = k
        while k < n and moving[k]:
            k += 1
        start, target = float(rr[a - 1]), float(rr[k - 1])
        nxt = k
        while nxt < n and not moving[nxt] and act[nxt]:
            nxt += 1
        if abs(target - start) > band:
            resp = step_response(tt[a:nxt], yy[a:nxt], start, target, band)
            steps.append(
                Step(
                    t_s=_opt(float(tt[a])),
                    start=start,
                    target=target,
                    reference_moves_for_s=_opt(float(tt[k - 1] - tt[a])),
                    settling_s=resp.settling_s,
                    overshoot=resp.overshoot,
                    steady_state_error=resp.steady_state_error,
                )
            )
        k = max(k, nxt)
    return steps


def _held_reference_runs(
    ref: NDArray[np.floating[Any]], mode: NDArray[np.integer[Any]], tol: float, block: int = BLOCK
) -> list[tuple[int, int]]:
    """:func:`runs_of` the reference in steps of ``tol`` where in BALANCE, all other
    rows one value apart: made a block of rows at a time (an hour's float64 key and
    its temporaries would be several times the columns)."""
    n = ref.size
    if n == 0:
        return []
    cuts = []
    for part in blocks(n, block):
        lo = max(part.start - 1, 0)  # each block's first pair is with the row before it
        key = np.divide(ref[lo : part.stop], max(tol, 1e-12), dtype=np.float64)
        np.round(key, out=key)
        key[mode[lo : part.stop] != int(BalanceMode.BALANCE)] = np.nan
        np.nan_to_num(key, copy=False, nan=-1e300)
        cuts.append(np.flatnonzero(key[1:] != key[:-1]) + lo + 1)
    return _runs_between(np.concatenate(cuts), n)


def hold_rows(
    t: ArrayLike, ref: ArrayLike, mode: ArrayLike, y: ArrayLike, band: float, tol: float = 1e-6
) -> tuple[NDArray[np.bool_], int]:
    """Rows where the robot holds a position: BALANCE mode with a constant reference,
    from the time ``y`` has settled within ``band`` of it to the end of that stretch.
    Returns the mask and the number of stretches that never settled."""
    tt, rr, yy = _arr(t), float_column(ref), float_column(y)
    md = _int(mode)
    mask = np.zeros(tt.size, dtype=bool)
    unsettled = 0
    for a, b in _held_reference_runs(rr, md, tol):
        if md[a] != int(BalanceMode.BALANCE) or b - a < 2:
            continue
        st = settling_time(tt[a:b], yy[a:b], float(rr[a]), band)
        if st is None:
            unsettled += 1
            continue
        mask[a:b] = tt[a:b] >= tt[a] + st
    return mask, unsettled
