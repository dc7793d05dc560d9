"""The robot commands, and how ``--wait`` knows a motion is done.

A :class:`Motion` is what one CLI command sends (a MAV_CMD and its parameters) and, for
``--wait``, a watcher: a sans-I/O object started with the last BALANCE_STATE before the
command went out and then fed every BALANCE_STATE after it, which says each time how
far the motion is (:class:`Progress`). It is done when the robot's own reference has
reached the target (the robot sets it exactly there) and the robot has stayed within
the band around it for ``dwell`` s of robot time; it has failed when the robot left the
motion without finishing it (fell, motors off, the ground station lost), or when a later
command (from this or another ground station) replaced it: the mode changed, or, in the
same mode, the robot's reference shows another target (it speeds away from ours, passes
it, or comes to rest short of it). A drive by a distance or a turn by an angle counts
from the reference the robot had when it ran the command (:class:`Goal`). Times are the
robot's (BALANCE_STATE.time_usec), so a loaded ground station does not change the verdict.

:func:`run` is the shell: it sends the command through a Session and feeds the watcher
from a subscription until done, failed, out of time, or the link goes silent.
"""

from __future__ import annotations

import math
import queue
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Final

from groundstation.errors import NoAnswer, Refused
from groundstation.session import Session
from groundstation.telemetry import LINK_LOST_S
from protocol import messages as m
from protocol.errors import LinkError
from protocol.robot.modes import MOTOR_MODES

#: Position band of goto and drive (m), and the speed below which the robot stands (m/s).
POSITION_BAND_M: Final = 0.02
STILL_M_S: Final = 0.05
#: Turn band (deg), pitch band (deg).
TURN_BAND_DEG: Final = 2.0
PITCH_BAND_DEG: Final = 0.5
#: How long the robot must stay within the band (s of robot time).
DWELL_S: Final = 0.5
#: The robot's reference lands exactly on its target; float32 telemetry rounds it.
_REF_EPS: Final = 1e-4
#: The position reference's speed is judged over spans of at least this much robot time
#: (s), and a speed that grows by less than this (m/s, beyond float32's rounding) is
#: taken for unchanged.
SPEED_SPAN_S: Final = 0.05
SPEED_TOL_M_S: Final = 1e-3
#: The yaw reference within this (rad) of its target is there; moving this much
#: further from it is moving away.
_YAW_EPS: Final = 1e-3
#: The pitch reference (rad) of PITCH mode is the commanded one, rounded to float32.
_PITCH_EPS: Final = 1e-5
_REPLACED: Final = "replaced by another command"


@dataclass(frozen=True)
class Progress:
    """Where a motion is: ``done``, or ``failed`` (why), and one line for the user."""

    done: bool
    failed: str | None
    text: str


class Watch:
    """Base of the watchers: dwell bookkeeping and the failures every motion shares."""

    dwell_s = DWELL_S

    def __init__(self) -> None:
        self._since: float | None = None  # robot time (s) the condition has held from
        #: How long the motion should take (s), known once started; the timeout adds
        #: SETTLE_S to it.
        self.expected_s = 0.0

    def start(self, state: m.Message) -> None:
        """The last BALANCE_STATE before the command was sent."""

    def feed(self, state: m.Message) -> Progress:
        raise NotImplementedError

    def _held(self, ok: bool, state: m.Message) -> bool:
        """Whether ``ok`` has held for ``dwell_s`` s of robot time up to ``state``."""
        t = float(state.time_usec) * 1e-6
        if not ok:
            self._since = None
            return False
        if self._since is None or t < self._since:
            self._since = t
        return t - self._since >= self.dwell_s - 1e-6  # times are whole microseconds

    @staticmethod
    def _broken(state: m.Message, motion_modes: frozenset[int]) -> str | None:
        """Why the robot cannot be carrying out the motion any more, or None."""
        mode = int(state.mode)
        if mode == m.BalanceMode.FALLEN:
            return "the robot fell"
        if mode not in MOTOR_MODES:
            return f"motors off (mode {m.BalanceMode(mode).name})"
        if int(state.flags) & m.StateFlags.GCS_LOST:
            return "the robot lost the ground station's heartbeat and holds balance"
        if mode not in motion_modes:
            return f"interrupted (mode {m.BalanceMode(mode).name})"
        return None


class BalanceWatch(Watch):
    """``balance``: done once the robot balances (after its start-up hold), its pitch
    within ``band_deg`` of upright for the dwell."""

    dwell_s = 0.3
    band_deg = 3.0

    def feed(self, state: m.Message) -> Progress:
        mode = int(state.mode)
        pitch = math.degrees(float(state.pitch))
        if mode == m.BalanceMode.FALLEN:
            return Progress(False, "the robot fell", f"fallen, pitch {pitch:.1f} deg")
        if mode == m.BalanceMode.STARTUP:
            self._held(False, state)
            return Progress(False, None, "starting up: held still while the filter converges")
        if mode == m.BalanceMode.IDLE:
            return Progress(False, "motors off (mode IDLE)", "idle")
        done = self._held(mode in MOTOR_MODES and abs(pitch) <= self.band_deg, state)
        return Progress(done, None, f"balancing, pitch {pitch:+.2f} deg, x {state.x:+.3f} m")


class StopWatch(Watch):
    """``stop``: done once the motors are off."""

    dwell_s = 0.0

    def feed(self, state: m.Message) -> Progress:
        off = not int(state.flags) & m.StateFlags.MOTORS_ON
        mode = m.BalanceMode(int(state.mode)).name
        return Progress(off, None, f"mode {mode}, motors {'off' if off else 'on'}")


class Goal:
    """Where a motion's reference is to end (m or rad): a point, or for a motion relative
    to the reference in force (a drive by a distance, a turn by an angle) a span, since
    the robot took that reference when it ran the command: somewhere between the last
    state before it and the first one after, give or take what the new motion can have
    moved since (its speed over the time between the two), plus the offset. A reference
    within ``eps`` of the span is there; once it rests there, that is the goal.
    """

    def __init__(self, at: float, eps: float):
        self.lo = self.hi = at
        self.eps = eps

    def widen(self, at: float, slack: float) -> None:
        """The first state after the command: the goal from its reference is ``at``,
        give or take ``slack``."""
        self.lo, self.hi = min(self.lo, at - slack), max(self.hi, at + slack)

    def offset(self, ref: float) -> float:
        """How far (signed) the goal is from ``ref``: 0 within ``eps`` of the span."""
        if ref < self.lo - self.eps:
            return self.lo - ref
        if ref > self.hi + self.eps:
            return self.hi - ref
        return 0.0

    def fix(self, ref: float) -> None:
        """The reference rests at ``ref``, inside the span: the goal is that point."""
        self.lo = self.hi = ref

    @property
    def point(self) -> float:
        return 0.5 * (self.lo + self.hi)


class PositionWatch(Watch):
    """``goto X`` (``target`` given) or a drive by ``distance`` (signed, m) from the
    position reference in force when the command was sent."""

    def __init__(
        self,
        *,
        target: float | None = None,
        distance: float | None = None,
        speed: float = 0.3,
        band: float = POSITION_BAND_M,
        modes: frozenset[int] = frozenset({m.BalanceMode.GOTO, m.BalanceMode.BALANCE}),
    ):
        super().__init__()
        if (target is None) == (distance is None):
            raise ValueError("give a target or a distance")
        self.target = target
        self.distance = distance
        self.speed = speed
        self.band = band
        self.modes = modes
        self._goal: Goal | None = None
        self._before: tuple[float, float] | None = None  # robot s, speed bound (m/s)
        self._last: float | None = None  # robot s of the last state
        self._side = 0.0  # the sign of the target's offset when last off it
        self._span: tuple[float, float] | None = None  # where the current speed span began
        self._away: float | None = None  # the lowest speed away from the target, m/s

    def start(self, state: m.Message) -> None:
        if self.distance is not None:
            self.target = float(state.x_ref) + self.distance
        assert self.target is not None
        self._goal = Goal(self.target, _REF_EPS * max(1.0, abs(self.target)))
        if self.distance is not None:
            top = max(abs(self.speed), abs(float(state.velocity)))
            self._before = (float(state.time_usec) * 1e-6, top)
        span = self.target - float(state.x_ref)
        self.expected_s = _shaped_time(span, self.speed, DEFAULT_ACCEL)

    def feed(self, state: m.Message) -> Progress:
        goal = self._goal
        assert goal is not None, "start() gives a drive its target"
        ref = float(state.x_ref)
        if self._before is not None and self.distance is not None:
            t0, top = self._before
            goal.widen(ref + self.distance, top * max(0.0, float(state.time_usec) * 1e-6 - t0))
            self._before = None
        target = self.target = goal.point
        x, v = float(state.x), float(state.velocity)
        text = f"x {x:+.3f} m, target {target:+.3f} m ({target - x:+.3f} to go), {v:+.2f} m/s"
        broken = self._broken(state, self.modes) or self._replaced(state, goal)
        if broken is not None:
            return Progress(False, broken, text)
        arrived = int(state.mode) == m.BalanceMode.BALANCE and goal.offset(ref) == 0.0
        if arrived:
            goal.fix(ref)
            target = self.target = ref
        settled = arrived and abs(x - target) <= self.band and abs(v) <= STILL_M_S
        return Progress(self._held(settled, state), None, text)

    def _replaced(self, state: m.Message, goal: Goal) -> str | None:
        """Why the robot's position reference shows another target than ``goal``, or
        None. The robot's shaped reference never passes its target (it lands on it, then
        BALANCE), and while it moves away from it (braking from a motion before) it only
        slows down; it comes to rest nowhere else. States come in the robot's order."""
        t, ref = float(state.time_usec) * 1e-6, float(state.x_ref)
        d = goal.offset(ref)
        last, self._last = self._last, t
        if last is not None and t <= last:  # a restarted robot: judged afresh
            self._span = self._away = None
            self._side = 0.0
        if d == 0.0:
            self._away = None
            return None
        side, self._side = self._side, math.copysign(1.0, d)
        if int(state.mode) == m.BalanceMode.BALANCE:
            return f"{_REPLACED}: the robot holds at x_ref {ref:+.3f} m, short of the target"
        if side * d < 0:
            return f"{_REPLACED}: the reference passed the target (x_ref {ref:+.3f} m)"
        if self._span is None:
            self._span = (t, ref)
            return None
        t0, ref0 = self._span
        if t - t0 < SPEED_SPAN_S - 1e-6:
            return None
        self._span = (t, ref)
        speed = (ref - ref0) / (t - t0)
        # Each end of the span rounded to float32 (a relative 2^-24, twice for safety).
        tol = SPEED_TOL_M_S + 4.0 * 2.0**-24 * (abs(ref) + abs(ref0)) / (t - t0)
        if speed * d >= 0 or abs(speed) <= tol:  # towards the target, or at rest
            self._away = None
            return None
        away = self._away
        if away is not None and abs(speed) > away + tol:
            self._away = abs(speed)
            return f"{_REPLACED}: the reference speeds away from the target ({speed:+.2f} m/s)"
        self._away = abs(speed) if away is None else min(away, abs(speed))
        return None


class TurnWatch(Watch):
    """``turn``: by ``angle_deg`` (positive left) from the yaw reference in force."""

    def __init__(self, angle_deg: float, rate_deg_s: float, band_deg: float = TURN_BAND_DEG):
        super().__init__()
        self.angle = math.radians(angle_deg)
        self.band = math.radians(band_deg)
        self.target: float | None = None
        self.modes = frozenset(MOTOR_MODES - {m.BalanceMode.MANUAL})
        self.expected_s = abs(angle_deg) / max(rate_deg_s, 1e-3)
        self.rate = math.radians(rate_deg_s)
        self._goal: Goal | None = None
        self._before: float | None = None  # robot s of the last state before the command
        self._closest: float | None = None  # the yaw reference's nearest to the target (rad)

    def start(self, state: m.Message) -> None:
        self.target = float(state.yaw_ref) + self.angle
        self._goal = Goal(self.target, _YAW_EPS)
        self._before = float(state.time_usec) * 1e-6

    def feed(self, state: m.Message) -> Progress:
        goal = self._goal
        assert goal is not None, "start() gives a turn its target"
        ref = float(state.yaw_ref)
        if self._before is not None:
            since = max(0.0, float(state.time_usec) * 1e-6 - self._before)
            goal.widen(ref + self.angle, self.rate * since)
            self._before = None
        target = self.target = goal.point
        yaw = float(state.yaw)
        text = (
            f"yaw {math.degrees(yaw):+.1f} deg, target {math.degrees(target):+.1f} deg"
            f" ({math.degrees(target - yaw):+.1f} to go)"
        )
        turning = bool(int(state.flags) & m.StateFlags.TURNING)
        broken = self._broken(state, self.modes) or self._replaced(state, goal, turning)
        if broken is not None:
            return Progress(False, broken, text)
        arrived = not turning and goal.offset(ref) == 0.0
        if arrived:
            goal.fix(ref)
            target = self.target = ref
        settled = arrived and abs(yaw - target) <= self.band
        return Progress(self._held(settled, state), None, text)

    def _replaced(self, state: m.Message, goal: Goal, turning: bool) -> str | None:
        """Why the yaw reference shows another turn than ours, or None. The robot's yaw
        reference moves straight at its target at a steady rate and stops on it."""
        ref = float(state.yaw_ref)
        d = abs(goal.offset(ref))
        if not turning and d > 0.0:
            return f"{_REPLACED}: the turn stopped at {math.degrees(ref):+.1f} deg, short of it"
        closest = self._closest
        if closest is not None and d > closest + _YAW_EPS:
            self._closest = d  # judged from here on: a state before the command is forgotten
            return f"{_REPLACED}: the yaw reference turns away from the target"
        self._closest = d if closest is None else min(d, closest)
        return None


class PitchWatch(Watch):
    """``pitch DEG``: done when the pitch stays within the band of the reference."""

    dwell_s = 0.2

    def __init__(self, pitch_deg: float, band_deg: float = PITCH_BAND_DEG):
        super().__init__()
        self.pitch = pitch_deg
        self.band = band_deg

    def feed(self, state: m.Message) -> Progress:
        pitch = math.degrees(float(state.pitch))
        text = f"pitch {pitch:+.2f} deg, reference {self.pitch:+.2f} deg, {state.velocity:+.2f} m/s"
        broken = self._broken(state, frozenset({m.BalanceMode.PITCH}))
        ref = math.degrees(float(state.pitch_ref))
        if broken is None and abs(math.radians(self.pitch - ref)) > _PITCH_EPS:
            broken = f"{_REPLACED}: the pitch reference is {ref:+.2f} deg"
        if broken is not None:
            return Progress(False, broken, text)
        return Progress(self._held(abs(pitch - self.pitch) <= self.band, state), None, text)


class SysidWatch(Watch):
    """``sysid``: the chirp runs for ``total_s`` s (fades included) of robot time, then the
    robot holds balance again; leaving SYSID sooner is an abort (a command, the tilt
    margin, the ground station lost: the robot's warning says which)."""

    dwell_s = 0.0
    #: The robot leaves SYSID on the tick its chirp ends: within a few ticks of the total.
    END_TOLERANCE_S = 0.05
    #: How long after the chirp's last state (s of robot time) the verdict waits, for the
    #: robot's STATUSTEXT saying how it ended, sent after the state of that tick.
    VERDICT_AFTER_S = 0.05

    def __init__(self, total_s: float):
        super().__init__()
        self.total_s = total_s
        self.expected_s = total_s
        self._t0: float | None = None  # robot s of the first state in SYSID
        self._last: float | None = None  # robot s of the latest state in SYSID

    def feed(self, state: m.Message) -> Progress:
        t = float(state.time_usec) * 1e-6
        mode = int(state.mode)
        where = f"pitch {math.degrees(float(state.pitch)):+.2f} deg, x {float(state.x):+.3f} m"
        if mode == m.BalanceMode.SYSID:
            if self._t0 is None or t < self._t0:
                self._t0 = t
            self._last = t
            return Progress(False, None, f"chirp {t - self._t0:.1f} of {self.total_s:g} s, {where}")
        if self._t0 is None or self._last is None:
            broken = self._broken(state, frozenset({m.BalanceMode.SYSID}))
            return Progress(False, broken or "not in SYSID", where)
        ran = self._last - self._t0
        if t < self._last + self.VERDICT_AFTER_S:
            # The robot's word on why (its STATUSTEXT) follows the state that shows it.
            return Progress(False, None, f"chirp over after {ran:.1f} s, {where}")
        if mode == m.BalanceMode.BALANCE and ran >= self.total_s - self.END_TOLERANCE_S:
            return Progress(True, None, f"chirp done after {ran:.1f} s, holding balance")
        broken = self._broken(state, frozenset({m.BalanceMode.BALANCE}))
        why = f"aborted after {ran:.1f} s" + (f": {broken}" if broken else "")
        return Progress(False, why, where)


#: How long (s of robot time) a motion's first states may show the robot outside it
#: before that is its verdict: states the robot sent before it ran the command can
#: arrive after the ACK on a jittery link.
ENGAGE_GRACE_S: Final = 0.5
#: A state this far (s) behind the newest one is a restarted robot, not a late frame.
_RESTART_S: Final = 1.0


class InOrder:
    """A watcher fed in the robot's own order, from the command on.

    A jittery link delivers telemetry late and out of order, and the ground station cannot
    tell from the clock alone which states the robot sent before it ran the command.
    The robot's time can: states older than the newest one fed are dropped (they would
    only replay what was seen); and until a state shows the robot in the motion, a state
    outside it is taken for one sent before the command, and becomes the verdict only if
    the robot is still outside it ``ENGAGE_GRACE_S`` s of its time later. Once the robot
    has been seen in the motion, leaving it is the verdict at once.
    """

    def __init__(self, watch: Watch, grace_s: float = ENGAGE_GRACE_S):
        self.watch = watch
        self.grace_s = grace_s
        self.engaged = False
        self._newest: int | None = None  # time_usec of the newest state fed
        self._outside_from: int | None = None  # first state outside, before engagement

    def feed(self, state: m.Message) -> Progress | None:
        """The watcher's progress on ``state``, or None when the state says nothing new."""
        t = int(state.time_usec)
        if self._newest is not None and t <= self._newest:
            if self._newest - t < _RESTART_S * 1e6:
                return None
            self._outside_from = None  # the robot restarted: judged afresh
        self._newest = t
        progress = self.watch.feed(state)
        if progress.failed is None:
            self.engaged = True
            return progress
        if self.engaged:
            return progress
        if self._outside_from is None:
            self._outside_from = t
        if t - self._outside_from >= self.grace_s * 1e6 - 1:
            return progress
        return Progress(False, None, progress.text)


@dataclass(frozen=True)
class Motion:
    """One robot command: its name, what is sent, and what ``--wait`` watches."""

    name: str
    command: int
    params: tuple[float, ...]
    watch: Watch | None


def _shaped_time(distance: float, speed: float, accel: float) -> float:
    """Time (s) of a trapezoidal move of ``distance`` m at ``speed`` m/s, ``accel`` m/s^2."""
    d, v = abs(distance), max(abs(speed), 1e-3)
    if d * accel >= v * v:
        return d / v + v / accel
    return 2.0 * math.sqrt(d / accel)


#: Time a motion is given beyond its own duration before ``--wait`` gives up (s).
SETTLE_S: Final = 15.0
#: The defaults of DRV_SPEED (m/s), DRV_ACCEL (m/s^2) and TRN_RATE (deg/s), which the
#: robot uses when a command leaves them 0; here only for the timeouts.
DEFAULT_SPEED: Final = 0.3
DEFAULT_ACCEL: Final = 0.5
DEFAULT_TURN_RATE: Final = 45.0


def balance() -> Motion:
    return Motion("balance", m.Cmd.BALANCE, (), BalanceWatch())


def stop() -> Motion:
    return Motion("stop", m.Cmd.STOP, (), StopWatch())


def drive(speed: float, distance: float) -> Motion:
    """Drive at ``speed`` (signed, m/s); ``distance`` > 0 stops after it, 0 drives on."""
    watch = None
    if distance > 0:
        watch = PositionWatch(
            distance=math.copysign(distance, speed),
            speed=speed,
            modes=frozenset({m.BalanceMode.DRIVE, m.BalanceMode.BALANCE}),
        )
    name = "forward" if speed >= 0 else "back"
    return Motion(name, m.Cmd.DRIVE, (speed, distance), watch)


def turn(angle_deg: float, rate_deg_s: float = 0.0) -> Motion:
    """Turn by ``angle_deg`` (positive left) at ``rate_deg_s`` (0: the robot's TRN_RATE)."""
    watch = TurnWatch(angle_deg, rate_deg_s or DEFAULT_TURN_RATE)
    return Motion("turn", m.Cmd.TURN, (angle_deg, rate_deg_s), watch)


def goto(x: float, speed: float = 0.0) -> Motion:
    """Go to ``x`` m at ``speed`` (0: the robot's DRV_SPEED)."""
    return Motion(
        "goto", m.Cmd.GOTO, (x, speed), PositionWatch(target=x, speed=speed or DEFAULT_SPEED)
    )


def pitch(deg: float) -> Motion:
    return Motion("pitch", m.Cmd.PITCH, (deg,), PitchWatch(deg))


def sysid(
    axis: int,
    magnitude: float,
    f_start_hz: float,
    f_stop_hz: float,
    rec_s: float,
    fade_in_s: float,
    fade_out_s: float,
) -> Motion:
    """The SYSID chirp on ``axis`` (1 pitch, 2 position, 3 yaw): ``magnitude`` deg (pitch,
    yaw) or m (position), swept from ``f_start_hz`` to ``f_stop_hz`` over ``rec_s`` s
    between fades of ``fade_in_s`` and ``fade_out_s`` s."""
    params = (float(axis), magnitude, f_start_hz, f_stop_hz, rec_s, fade_in_s, fade_out_s)
    return Motion("sysid", m.Cmd.SYSID, params, SysidWatch(fade_in_s + rec_s + fade_out_s))


def reset(tilt_deg: float = 0.0) -> Motion:
    """Simulator only: stand the robot up (held still, motors off)."""
    return Motion("sim reset", m.Cmd.RESET, (tilt_deg,), None)


def run(
    session: Session,
    motion: Motion,
    *,
    wait: bool,
    timeout: float | None = None,
    progress: Callable[[str], None] = lambda text: None,
    every: float = 0.5,
) -> str:
    """Send ``motion``'s command; with ``wait``, watch it until done. Returns the last
    progress line (empty without ``wait``).

    Raises Refused (the robot's reason, or why the motion ended unfinished, with the
    robot's last warning), NoAnswer (no ACK; nothing from the robot for LINK_LOST_S s,
    the link lost; or not done within ``timeout`` s, by default the motion's own duration
    and SETTLE_S). ``progress`` gets a line every ``every`` s.
    """
    watch = motion.watch if wait else None
    if watch is None:
        session.command(motion.command, *motion.params)
        return ""
    sub = session.subscribe(m.BalanceState, m.Statustext, m.Heartbeat, maxsize=4096)
    try:
        first = session.wait_robot(10.0, m.BalanceState)
        before = first.msg
        # Receive time minus the robot's time, at its least: the clock offset plus the
        # quickest transit seen.
        offset = first.time - first.msg.time_usec * 1e-6
        for item in sub.drain():  # the newest state before sending
            if isinstance(item.msg, m.BalanceState):
                before = item.msg
                offset = min(offset, item.time - item.msg.time_usec * 1e-6)
        watch.start(before)
        session.command(motion.command, *motion.params)
        # States sent before the robot ran the command may still be on their way: only
        # those received after its ACK can show the command's effect, and of those the
        # ones the robot sent well before the ACK are skipped here. The clock offset is
        # known only to within the link's jitter, so InOrder judges the rest in the
        # robot's own order.
        acked = heard = time.time()  # the ACK came from the robot
        limit = watch.expected_s + SETTLE_S if timeout is None else timeout
        deadline = time.monotonic() + limit
        next_report = time.monotonic() + every
        last = Progress(False, None, "waiting for telemetry")
        ordered = InOrder(watch)
        warning = ""
        while True:
            now = time.monotonic()
            if now >= deadline:
                raise NoAnswer(f"{motion.name}: not done within {limit:g} s: {last.text}")
            try:
                item = sub.get(min(0.2, deadline - now))
            except queue.Empty:
                # Only with the queue empty is ``heard`` the newest the link has.
                if time.time() - heard >= LINK_LOST_S:
                    raise NoAnswer(_link_lost(session, motion, last)) from None
                continue
            except LinkError as exc:
                raise NoAnswer(f"{motion.name}: the link is lost ({exc}): {last.text}") from None
            msg = item.msg
            if msg.get_srcSystem() != session.target:
                continue
            heard = item.time
            if isinstance(msg, m.Statustext):
                if int(msg.severity) <= m.Severity.WARNING:
                    warning = str(msg.text).rstrip("\x00")
                continue
            if not isinstance(msg, m.BalanceState):
                continue
            offset = min(offset, item.time - msg.time_usec * 1e-6)
            if item.time <= acked or msg.time_usec * 1e-6 <= acked - offset:
                continue
            fed = ordered.feed(msg)
            if fed is None:
                continue
            last = fed
            if last.failed is not None:
                said = f" (the robot said: {warning})" if warning else ""
                raise Refused(f"{motion.name}: {last.failed}{said}: {last.text}")
            if last.done:
                return last.text
            if now >= next_report:
                progress(last.text)
                next_report = now + every
    finally:
        session.unsubscribe(sub)


def _link_lost(session: Session, motion: Motion, last: Progress) -> str:
    """The line of a motion whose robot went silent while it was watched."""
    return (
        f"{motion.name}: the link is lost: nothing from the robot on {session.describe()}"
        f" for {LINK_LOST_S:g} s; last heard: {last.text}"
    )
