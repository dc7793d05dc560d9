"""The lockstep simulator: a thin Python shell over the compiled tick.

:class:`Robot` is one simulated robot. Commands change its state between runs;
:meth:`Robot.run` advances it by whole control ticks, the loop compiled end to end, and
returns the telemetry of every tick. The real-time MAVLink robot calls ``run(1)`` once
per control period; lockstep scenarios call ``run(n)`` as fast as the machine allows.

:func:`run_batch` runs many independent robots at once (one per seed or initial tilt,
spread over all cores) for Monte-Carlo studies and reports their final states and
whether they fell. A *robot-step* is one control tick with its physics substeps.

Noise comes from one ``numpy.random.Generator`` per robot, seeded by the caller and
consumed in tick order, so a seeded run is reproducible bit for bit, however it is cut
into ``run`` calls, and a robot in a batch follows the same path as a lone robot with the
same seed.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Final, Literal

import numpy as np
from numba import prange
from numpy.typing import ArrayLike, NDArray

from protocol.log.table import Telemetry
from protocol.messages import BalanceMode, Severity
from protocol.params import to_values
from protocol.robot.mission import Fence
from sim_robot import modes
from sim_robot._jit import njit, njit_parallel
from sim_robot.errors import SettingError
from sim_robot.fence import store_fence
from sim_robot.layout import (
    DEG,
    M_FALLEN,
    STATE_DTYPE,
    TEL_DTYPE,
    YAW_RATE,
    new_state,
    pack_params,
    split_telemetry,
)
from sim_robot.params import RESTART_PARAMS, RobotParams
from sim_robot.sensors import N_NOISE
from sim_robot.tick import tick, tick_control, tick_plant

Start = Literal["idle", "balance"]

#: Event rows kept per run call; more are counted and reported as dropped.
EVENT_CAP: Final = 256
_NOISE_CHUNK_VALUES: Final = 4_000_000
#: The state record's fields of one value (the fence's arrays are not).
_SCALAR_FIELDS: Final = tuple(
    name for name in STATE_DTYPE.names or () if STATE_DTYPE[name].shape == ()
)


@njit
def _run_ticks(st: Any, prm: Any, noise: Any, ev: Any, tel: Any, n: int) -> None:
    s = st[0]
    p = prm[0]
    zero = np.zeros(N_NOISE)
    use_noise = noise.shape[0] >= n
    for k in range(n):
        if use_noise:
            tick(s, p, noise[k], ev, tel, k)
        else:
            tick(s, p, zero, ev, tel, k)


@njit
def _run_traced(s: Any, p: Any, noise: Any, ev: Any, n: int, trace: Any) -> None:
    # The lone robot's tick (tick_control, then tick_plant), with the truth pitch and
    # position and the position reference kept at column s.tick of ``trace`` (3, width).
    zero = np.zeros(N_NOISE)
    use_noise = noise.shape[0] >= n
    width = trace.shape[1]
    for k in range(n):
        if use_noise:
            tick_control(s, p, noise[k], ev)
        else:
            tick_control(s, p, zero, ev)
        j = s.tick
        if j < width:
            trace[0, j] = s.th
            trace[1, j] = s.x
            trace[2, j] = s.x_ref
        tick_plant(s, p)


@njit_parallel
def _run_many(st: Any, prm: Any, noise: Any, ev: Any, n_ticks: Any, trace: Any) -> None:
    shared = prm.shape[0] == 1
    for i in prange(st.shape[0]):
        p = prm[0] if shared else prm[i]
        _run_traced(st[i], p, noise[i], ev, n_ticks[i], trace[i])


def _check_start(theta0_rad: float, x0: float, start: str) -> None:
    if start not in ("idle", "balance"):
        raise SettingError(f"start must be 'idle' or 'balance', not {start!r}")
    if not (math.isfinite(theta0_rad) and abs(theta0_rad) < math.radians(89.0)):
        raise SettingError(f"initial tilt {theta0_rad!r} rad must be finite and within +-89 deg")
    if not math.isfinite(x0):
        raise SettingError(f"initial position {x0!r} m is not a finite number")


class Robot:
    """One simulated robot in lockstep: the plant, its sensors and its firmware.

    Args:
        params: the parameter table in force.
        seed: seed of the robot's own noise generator.
        theta0_rad: initial pitch (positive leaning forward) at which the robot is held.
        x0: initial position, m.
        start: ``"idle"`` (on its stand, motors off) or ``"balance"`` (the balance command
            is given at boot: KF_HOLD s of start-up hold, then balancing).

    Time starts at 0 (boot). Every command returns ``(accepted, reason)``; the reason
    says why a refused command was refused and is empty otherwise.
    """

    def __init__(
        self,
        params: RobotParams,
        seed: int,
        *,
        theta0_rad: float = 0.0,
        x0: float = 0.0,
        start: Start = "idle",
    ) -> None:
        _check_start(theta0_rad, x0, start)
        self._params = params
        self._active = params
        self._prm = pack_params(params)
        self._st = new_state(params, theta0_rad, x0, held=True)
        self._rng = np.random.default_rng(seed)
        self._events: list[tuple[int, int, str]] = []
        if start == "balance":
            self.balance()

    # ------------------------------------------------------------ running
    def run(self, n_ticks: int) -> Telemetry:
        """Advance ``n_ticks`` control ticks; telemetry of each (message -> field -> column)."""
        tel = np.zeros(max(0, int(n_ticks)), TEL_DTYPE)
        self._advance(int(n_ticks), tel)
        return split_telemetry(tel)

    def advance(self, n_ticks: int) -> None:
        """Advance ``n_ticks`` control ticks without recording telemetry (fastest)."""
        self._advance(int(n_ticks), np.zeros(0, TEL_DTYPE))

    def _advance(self, n: int, tel: NDArray[np.void]) -> None:
        if n <= 0:
            return
        if self._active.sim_noise:
            noise = self._rng.standard_normal((n, N_NOISE))
        else:
            noise = np.zeros((0, N_NOISE))
        ev = np.zeros((EVENT_CAP, 4))
        _run_ticks(self._st, self._prm, noise, ev, tel, n)
        self._collect_events(ev)

    def _collect_events(self, ev: NDArray[np.float64]) -> None:
        s = self._st[0]
        count = int(s["n_ev"])
        rate = self._active.loop_rate_hz
        for row in ev[: min(count, EVENT_CAP)]:
            severity, text = modes.event_text(int(row[1]), float(row[2]), float(row[3]))
            self._events.append((int(row[0]) * 1_000_000 // rate, severity, text))
        if count > EVENT_CAP:
            self._events.append(
                (self.time_usec, int(Severity.WARNING), f"{count - EVENT_CAP} events dropped")
            )
        s["n_ev"] = 0

    # ------------------------------------------------------------ commands
    def abort_sysid(self, by: str) -> None:
        """End a running SYSID chirp at once, because of ``by`` (a command's name): every
        command but a push does so before it runs."""
        ran = modes.leave_sysid(self._st[0])
        if ran >= 0.0:
            # Within one STATUSTEXT (50 characters), as a ground station's --wait reads it.
            text = f"sysid: aborted by {by} after {ran:.1f} s"
            self._events.append((self.time_usec, int(Severity.WARNING), text))

    def balance(self) -> tuple[bool, str]:
        """Stand up and balance (start-up hold first when on the stand), or brake and hold."""
        self.abort_sysid("balance")
        return modes.cmd_balance(self._st[0], self._active)

    def stop(self) -> tuple[bool, str]:
        """Motors off (the robot falls over unless it is on its stand)."""
        self.abort_sysid("stop")
        return modes.cmd_stop(self._st[0])

    def sysid(
        self,
        axis: float | None = None,
        magnitude: float | None = None,
        f_start_hz: float | None = None,
        f_stop_hz: float | None = None,
        rec_s: float | None = None,
        fade_in_s: float | None = None,
        fade_out_s: float | None = None,
    ) -> tuple[bool, str]:
        """Add the SYSID chirp to a reference while holding (None: the SID_ parameter):
        ``axis`` 1 pitch, 2 position, 3 yaw; ``magnitude`` deg (pitch, yaw) or m
        (position); frequencies Hz; the sweep and the fades s. A chirp already running
        is aborted first, like any command's."""
        given = {
            "axis": axis,
            "magnitude": magnitude,
            "f_start_hz": f_start_hz,
            "f_stop_hz": f_stop_hz,
            "rec_s": rec_s,
            "fade_in_s": fade_in_s,
            "fade_out_s": fade_out_s,
        }
        self.abort_sysid("sysid")
        ok, why = modes.cmd_sysid(self._st[0], self._active, given)
        if ok:
            text = modes.describe_sysid(modes.sysid_settings(self._active, given))
            self._events.append((self.time_usec, int(Severity.INFO), text))
        return ok, why

    def drive(self, speed_m_s: float, distance_m: float = 0.0) -> tuple[bool, str]:
        """Drive at ``speed_m_s`` (signed, |speed| <= DRV_SPEED_MAX); stop after
        ``distance_m`` if > 0, else drive until the next command."""
        self.abort_sysid("drive")
        return modes.cmd_drive(self._st[0], self._active, float(speed_m_s), float(distance_m))

    def turn(self, angle_deg: float, rate_deg_s: float = 0.0) -> tuple[bool, str]:
        """Turn by ``angle_deg`` (positive left) at ``rate_deg_s`` (0: TRN_RATE)."""
        self.abort_sysid("turn")
        return modes.cmd_turn(self._st[0], self._active, float(angle_deg), float(rate_deg_s))

    def steer(self, rate_rad_s: float) -> tuple[bool, str]:
        """Move the yaw reference at ``rate_rad_s`` (left positive, 0 holds it) while a
        drive runs: the mission follower's line tracker."""
        return modes.cmd_steer(self._st[0], self._active, float(rate_rad_s))

    def goto(self, x_m: float, speed_m_s: float = 0.0, *, step: bool = False) -> tuple[bool, str]:
        """Go to position ``x_m`` along a speed- and acceleration-limited reference
        (``speed_m_s`` 0: DRV_SPEED); ``step`` jumps the reference (the paper's Figure 14)."""
        self.abort_sysid("goto")
        return modes.cmd_goto(self._st[0], self._active, float(x_m), float(speed_m_s), step)

    def pitch(self, deg: float) -> tuple[bool, str]:
        """Track a pitch reference of ``deg`` with the position loop off."""
        self.abort_sysid("pitch")
        return modes.cmd_pitch(self._st[0], self._active, float(deg))

    def manual(self, x: float, r: float) -> tuple[bool, str]:
        """RF remote sticks, each -1 .. 1: ``x`` forward speed, ``r`` yaw rate (left +).
        Centred sticks (within MANUAL_DEADBAND) leave any other mode alone."""
        if max(abs(x), abs(r)) >= modes.MANUAL_DEADBAND:
            self.abort_sysid("the sticks")
        return modes.cmd_manual(self._st[0], self._active, float(x), float(r))

    def push(self, force_n: float, duration_s: float) -> tuple[bool, str]:
        """Simulator only: a horizontal push (N, positive forward) on the body for a while."""
        return modes.cmd_push(self._st[0], float(force_n), float(duration_s))

    def set_fence(self, fence: Fence) -> None:
        """Keep ``fence`` from now on (an empty one: none), as the mission protocol stored
        it. Raises SettingError for more zones than the robot holds."""
        store_fence(self._st[0], fence)

    def fence_events(self) -> tuple[int, int]:
        """The fence events since boot, and how many of them asked for a return to the
        start (FENCE_ACTION 2): counters the mission follower watches."""
        s = self._st[0]
        return int(s["fn_events"]), int(s["fn_returns"])

    def outside_fence(self) -> bool:
        """Whether the robot (its estimate) stands outside its fence."""
        return float(self._st[0]["fn_out"]) > 0.5

    def set_gcs_alive(self, alive: bool) -> tuple[bool, str]:
        """The ground station's presence, for callers that track it themselves.

        ``True``: a heartbeat now and continuously (arms the watchdog); ``False``: the
        heartbeats stop now, and after FS_GCS_TIMEOUT the robot stops moving and refuses
        motion commands until the next heartbeat."""
        s = self._st[0]
        s["gcs_armed"] = 1.0
        s["gcs_cont"] = 1.0 if alive else 0.0
        s["gcs_age"] = 0.0
        return True, ""

    def gcs_heartbeat(self) -> None:
        """One ground-station heartbeat (arms the watchdog and restarts its timer)."""
        s = self._st[0]
        s["gcs_armed"] = 1.0
        s["gcs_cont"] = 0.0
        s["gcs_age"] = 0.0

    def lift(self, theta_deg: float = 0.0) -> tuple[bool, str]:
        """Simulator only: pick the robot up and hold it still at ``theta_deg`` (on its
        stand), as after a fall. The motors are not touched: send balance afterwards."""
        if not (math.isfinite(theta_deg) and abs(theta_deg) < 89.0):
            return False, f"tilt {theta_deg:g} deg outside -89 .. 89"
        if int(self._st[0]["mode"]) not in (int(BalanceMode.IDLE), M_FALLEN):
            return False, f"motors on (mode {self.mode.name}): stop first"
        s = self._st[0]
        th = theta_deg * DEG
        s["th"] = th
        for name in ("thd", "xd", "yawd", "push_t", "push_f"):
            s[name] = 0.0
        s["held"] = 1.0
        # The gyro would have seen the lift: the estimate follows it.
        s["kf_th"] = th
        return True, ""

    def set_params(self, params: RobotParams) -> tuple[bool, str]:
        """Change parameters live. Those in RESTART_PARAMS (LOOP_RATE, SIM_PHYS_HZ,
        SIM_GYR_BIAS0, KF_P0 and the encoder and odometry scales SIM_ENC_CPR, SIM_R,
        SIM_D, MDL_R, MDL_D) are stored but take effect only in a new Robot (the reason
        lists them). A lower DRV_SPEED_MAX also slows a motion already under way."""
        old = to_values(self._active)
        new = to_values(params)
        deferred = sorted(n for n in RESTART_PARAMS if new[n] != old[n])
        keep = {
            f.name: getattr(self._active, f.name)
            for f in dataclasses.fields(RobotParams)
            if f.metadata["param"].name in RESTART_PARAMS
        }
        self._params = params
        self._active = dataclasses.replace(params, **keep)
        self._prm = pack_params(self._active)
        # A motion commanded under a higher limit would otherwise go on beyond the new
        # one; the shaper slows the reference to it at DRV_ACCEL.
        s = self._st[0]
        vmax = self._active.drv_speed_max_m_s
        s["ref_vmax"] = min(float(s["ref_vmax"]), vmax)
        s["ref_v_tgt"] = min(max(float(s["ref_v_tgt"]), -vmax), vmax)
        if deferred:
            return True, f"{', '.join(deferred)}: takes effect at restart"
        return True, ""

    # ------------------------------------------------------------ reading
    def pop_events(self) -> list[tuple[int, str]]:
        """Events since the last call, as (MAV_SEVERITY, STATUSTEXT text)."""
        return [(sev, text) for _, sev, text in self.pop_timed_events()]

    def pop_timed_events(self) -> list[tuple[int, int, str]]:
        """Events since the last call, as (time_usec, MAV_SEVERITY, text)."""
        out, self._events = self._events, []
        return out

    @property
    def mode(self) -> BalanceMode:
        """The current operating mode."""
        return BalanceMode(int(self._st[0]["mode"]))

    @property
    def time_usec(self) -> int:
        """Time since boot, microseconds (of the next tick)."""
        return int(self._st[0]["tick"]) * 1_000_000 // self._active.loop_rate_hz

    @property
    def ticks(self) -> int:
        """Control ticks run since boot."""
        return int(self._st[0]["tick"])

    @property
    def params(self) -> RobotParams:
        """The parameters as last set (restart-only ones may not be in force yet)."""
        return self._params

    @property
    def active_params(self) -> RobotParams:
        """The parameters in force."""
        return self._active

    @property
    def release_time_s(self) -> float | None:
        """When the motors engaged after the start-up hold (s since boot), if they have."""
        tick_ = int(self._st[0]["release_tick"])
        return None if tick_ < 0 else tick_ / self._active.loop_rate_hz

    def yaw_reference(self) -> float:
        """The yaw reference now (rad, left positive, whole turns counted)."""
        return float(self._st[0]["yaw_ref"])

    def yaw_rate_reference(self) -> float:
        """The rate the yaw reference moves at now (rad/s; 0 while it holds)."""
        s = self._st[0]
        return float(s["yaw_rmax"]) if int(s["yaw_kind"]) == YAW_RATE else 0.0

    def state(self) -> dict[str, float]:
        """A snapshot of the whole state record (plant truth, estimate, references ...)."""
        s = self._st[0]
        return {name: float(s[name]) for name in _SCALAR_FIELDS}


class Batch:
    """Many independent robots stepped together on all cores.

    Args:
        params: one parameter table for every robot, or one per robot.
        seeds: each robot's noise seed.
        theta0_rad: initial pitch of each robot (or one for all).
        x0_m: initial position of each robot (or one for all).
        start: as for :class:`Robot`.
        trace_ticks: keep the plant's true pitch (rad) and position (m) and the position
            reference (m) of every robot's first ``trace_ticks`` ticks in :attr:`trace`.

    Robot ``i`` follows exactly the path of ``Robot(params[i], seeds[i],
    theta0_rad=theta0_rad[i], x0=x0_m[i], start=start)`` given the same commands and
    tick counts: the same compiled tick, the same noise stream. Commands go to a robot's
    state record, :meth:`state` ``(i)``, through the functions of :mod:`sim_robot.modes`.
    """

    def __init__(
        self,
        params: RobotParams | Sequence[RobotParams],
        seeds: Sequence[int],
        *,
        theta0_rad: ArrayLike = 0.0,
        x0_m: ArrayLike = 0.0,
        start: Start = "balance",
        trace_ticks: int = 0,
    ) -> None:
        n = len(seeds)
        table = [params] * n if isinstance(params, RobotParams) else list(params)
        if len(table) != n:
            raise SettingError(f"{len(table)} parameter tables for {n} robots")
        th0 = np.broadcast_to(np.asarray(theta0_rad, dtype=np.float64), (n,)).copy()
        xs = np.broadcast_to(np.asarray(x0_m, dtype=np.float64), (n,)).copy()
        for t, x in zip(th0, xs, strict=True):
            _check_start(float(t), float(x), start)
        self.params: list[RobotParams] = table
        self.seeds = [int(v) for v in seeds]
        # One record per robot, or one shared: the compiled loop reads either.
        if isinstance(params, RobotParams) or n == 0:
            self._prm = pack_params(table[0] if table else RobotParams())
        else:
            self._prm = np.concatenate([pack_params(p) for p in table])
        self.st = np.zeros(n, STATE_DTYPE)
        for i, p in enumerate(table):
            self.st[i] = new_state(p, float(th0[i]), float(xs[i]), held=True)[0]
        self._noisy = [bool(p.sim_noise) for p in table]
        self._rngs = [np.random.default_rng(sd) for sd in self.seeds]
        self.trace = np.zeros((n, 3, max(0, int(trace_ticks))))
        """(robot, [true pitch rad, true position m, position reference m], tick)."""
        if start == "balance":
            for i, p in enumerate(table):
                modes.cmd_balance(self.st[i], p)

    def __len__(self) -> int:
        return self.st.shape[0]

    def state(self, i: int) -> Any:
        """Robot ``i``'s state record (a numpy record: commands write to it)."""
        return self.st[i]

    def advance(self, n_ticks: ArrayLike) -> None:
        """Advance robot ``i`` by ``n_ticks[i]`` control ticks (or all by one count)."""
        n = len(self)
        todo = np.broadcast_to(np.asarray(n_ticks, dtype=np.int64), (n,)).copy()
        if n == 0 or np.any(todo < 0):
            if np.any(todo < 0):
                raise SettingError("tick counts must be >= 0")
            return
        chunk = max(1, _NOISE_CHUNK_VALUES // max(1, n * N_NOISE))
        ev = np.zeros((0, 4))
        any_noise = any(self._noisy)
        while np.any(todo > 0):
            step = np.minimum(todo, chunk)
            m = int(step.max())
            noise = np.zeros((n, m if any_noise else 0, N_NOISE))
            for i, rng in enumerate(self._rngs):
                if self._noisy[i] and step[i] > 0:
                    rng.standard_normal(out=noise[i, : step[i]])
            _run_many(self.st, self._prm, noise, ev, step, self.trace)
            todo -= step


@dataclass(frozen=True)
class BatchResult:
    """Outcome of :func:`run_batch`, one entry per robot (arrays of shape (n,))."""

    theta_rad: NDArray[np.float64]
    theta_dot_rad_s: NDArray[np.float64]
    x_m: NDArray[np.float64]
    x_dot_m_s: NDArray[np.float64]
    max_abs_theta_rad: NDArray[np.float64]
    """Largest true |pitch| after the motors engaged."""
    fell: NDArray[np.bool_]
    """The tilt failsafe tripped (or the true tilt went beyond FS_TILT)."""
    fell_time_s: NDArray[np.float64]
    """When the failsafe tripped (s since boot); NaN if it did not."""
    mode: NDArray[np.int64]
    robot_steps: int
    """Robots x control ticks simulated."""


def run_batch(
    params: RobotParams | Sequence[RobotParams],
    *,
    duration_s: float,
    seeds: Sequence[int] | NDArray[np.integer[Any]] | None = None,
    theta0_rad: ArrayLike | None = None,
    x0_m: ArrayLike = 0.0,
    start: Start = "balance",
) -> BatchResult:
    """Run many independent robots for ``duration_s`` s (from boot), on all cores.

    ``params`` is one table for all or one per robot. The number of robots is the length
    of ``seeds``, of ``theta0_rad`` or of ``params`` (the others are broadcast; seeds
    default to 0, 1, ...). Robot ``i`` follows exactly the path of
    ``Robot(params[i], seeds[i], theta0_rad=theta0_rad[i], x0=x0_m[i], start=start)``.
    """
    th0 = np.atleast_1d(np.asarray(0.0 if theta0_rad is None else theta0_rad, dtype=np.float64))
    table = None if isinstance(params, RobotParams) else list(params)
    if seeds is not None:
        n = len(seeds)
    elif table is not None:
        n = len(table)
    else:
        n = th0.shape[0]
    seed_list = list(range(n)) if seeds is None else [int(v) for v in seeds]
    if not (math.isfinite(duration_s) and duration_s >= 0.0):
        raise SettingError(f"duration {duration_s!r} s must be a finite number >= 0")
    batch = Batch(
        params if table is None else table,
        seed_list,
        theta0_rad=np.broadcast_to(th0, (n,)),
        x0_m=x0_m,
        start=start,
    )
    rates = np.array([p.loop_rate_hz for p in batch.params], dtype=np.int64)
    n_ticks = np.array([round(duration_s * r) for r in rates], dtype=np.int64)
    batch.advance(n_ticks)
    st = batch.st
    fs_tilt = np.radians([p.fs_tilt_deg for p in batch.params])
    fell_tick = st["fell_tick"].astype(np.int64)
    fell = (fell_tick >= 0) | (st["max_abs_th"] > fs_tilt)
    fell_time = np.where(fell_tick >= 0, fell_tick / rates, np.nan)
    return BatchResult(
        theta_rad=st["th"].copy(),
        theta_dot_rad_s=st["thd"].copy(),
        x_m=st["x"].copy(),
        x_dot_m_s=st["xd"].copy(),
        max_abs_theta_rad=st["max_abs_th"].copy(),
        fell=np.asarray(fell, dtype=np.bool_),
        fell_time_s=fell_time.astype(np.float64),
        mode=st["mode"].astype(np.int64),
        robot_steps=int(n_ticks.sum()),
    )
