"""The ground station's picture of the robot: a sans-I/O model of its telemetry.

:class:`TelemetryModel` is fed every decoded message with its receive time
(:meth:`~TelemetryModel.feed`, cheap enough for a 200 Hz stream: it keeps references and
counters, and computes nothing per message) and asked for a :class:`Snapshot` when a
display wants one. No socket, no thread, no clock of its own: ``status``, the live
dashboard and the tests drive the same object. Link counters (loss, signing rejects)
are the endpoint's; the caller passes them to :meth:`~TelemetryModel.snapshot`.

Conventions of the snapshot: angles in degrees, positive leaning forward (pitch) and
positive left (yaw), as the robot's BALANCE_STATE has them (not MAVLink's ATTITUDE);
positions in metres, torques in N m, times in seconds (``time`` and the receive times of
texts are Unix seconds), loop timing in microseconds.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import asdict, dataclass, field
from typing import Any, Final

from protocol import messages as m
from protocol.endpoint import PeerStats
from protocol.robot.modes import balance_mode_of
from protocol.services import StatustextAssembler

#: A robot is taken to be up while its HEARTBEAT is younger than this (s; QGC's 3.5 s).
HEARTBEAT_TIMEOUT_S: Final = 3.5
#: The link is lost once nothing at all has come from the robot for this long (s): a
#: heartbeat or two lost on a lossy link beside a 200 Hz stream is not a lost link.
LINK_LOST_S: Final = HEARTBEAT_TIMEOUT_S
#: Message rates are counted over this window (s).
RATE_WINDOW_S: Final = 2.0
#: A boot clock that goes back by more than this (s) is a robot restart (less is frames
#: out of order).
RESTART_JUMP_S: Final = 0.5
TEXTS_KEPT: Final = 20


def boot_time_s(msg: m.Message) -> float | None:
    """The robot's time since boot (s) that a message carries, if it carries one."""
    usec = getattr(msg, "time_usec", None)
    if usec is not None:
        return float(usec) * 1e-6
    ms = getattr(msg, "time_boot_ms", None)
    if ms is not None:
        return float(ms) * 1e-3
    return None


class BootClock:
    """Notices a robot restart: its boot clock going back by more than RESTART_JUMP_S."""

    def __init__(self) -> None:
        self.latest: float | None = None
        self.restarts = 0

    def observe(self, boot_s: float) -> bool:
        """Take one boot time (s); True if it shows a restart."""
        latest = self.latest
        self.latest = boot_s if latest is None else max(latest, boot_s)
        if latest is not None and boot_s < latest - RESTART_JUMP_S:
            self.latest = boot_s
            self.restarts += 1
            return True
        return False


@dataclass(frozen=True)
class Text:
    """A STATUSTEXT from the robot: receive time (Unix s), MAV_SEVERITY name, text."""

    time: float
    severity: str
    text: str


@dataclass(frozen=True)
class LoopTiming:
    """The robot's control loop (BALANCE_LOOP), over its last one-second report."""

    rate_hz: float
    period_mean_us: float
    period_err_p99_us: float
    period_err_max_us: float
    load_percent: float
    ticks: int
    overruns: int


@dataclass(frozen=True)
class LinkQuality:
    """How the link does: the robot's heartbeat, loss, message rates, rejects."""

    up: bool
    heartbeat_age_s: float | None
    """Seconds since the robot's last HEARTBEAT (None: never seen)."""
    loss_percent: float
    """Frames lost from the robot, from sequence gaps, since the link opened."""
    frames: int
    lost: int
    bad_crc: int
    signing_rejects: int
    unsigned_rejects: int
    bad_signatures: int
    replays: int
    rates_hz: dict[str, float]
    """Messages per second from the robot over the last RATE_WINDOW_S, by name."""
    robot_rx_loss_percent: float | None
    """What the robot reports losing of the ground stations' frames (SYS_STATUS)."""


@dataclass(frozen=True)
class StreamUse:
    """One telemetry stream on the robot's line: the rate asked for (TEL_ parameters,
    SET_MESSAGE_INTERVAL), the rate the robot grants on this line, and what arrives."""

    name: str
    asked_hz: float
    granted_hz: float
    received_hz: float


@dataclass(frozen=True)
class LineUse:
    """The robot's line as the robot reports it (BALANCE_LINK)."""

    rate_bps: float | None
    """Bytes a second the line carries each way (None: not known to the robot)."""
    source: str
    """Where the robot knows the rate from: BAUD, PARAM (TEL_LINE_RATE) or NONE."""
    budget_bps: float | None
    """What the telemetry streams are planned to (None: no budget kept)."""
    used_bps: float
    """What the robot sent over its last second, all messages."""
    telemetry_bps: float
    use_percent: float | None
    """used_bps as a share of the line."""
    slowdown_ms: int
    """Added to every stream's interval after RADIO_STATUS (ArduPilot's back-off)."""
    radio_txbuf: int | None
    """The radio's free buffer in its last RADIO_STATUS, % (None: no radio heard)."""
    held_back: int
    streams: list[StreamUse]
    log_data_bps: float = 0.0
    """LOG_DATA the robot sent over its last second: a log download runs while > 0 (the
    streams then reduced to ``budget_bps`` where the line's rate is known)."""


@dataclass(frozen=True)
class Snapshot:
    """Everything the ground station knows about the robot at ``time`` (Unix s)."""

    time: float
    link: LinkQuality
    mode: str | None
    armed: bool | None
    boot_s: float | None
    state_age_s: float | None
    pitch_deg: float | None
    """Filtered pitch theta (the Kalman filter's estimate)."""
    accel_pitch_deg: float | None
    """Raw pitch: the accelerometer's angle, the filter's measurement."""
    pitch_ref_deg: float | None
    pitch_rate_deg_s: float | None
    x_m: float | None
    x_ref_m: float | None
    velocity_m_s: float | None
    yaw_deg: float | None
    yaw_ref_deg: float | None
    torque_left_nm: float | None
    torque_right_nm: float | None
    flags: list[str]
    truth_pitch_deg: float | None
    """The simulator's true pitch (BALANCE_TRUTH), None from a real robot."""
    truth_x_m: float | None
    loop: LoopTiming | None
    battery_v: float | None
    restarts: int
    texts: list[Text] = field(default_factory=list)
    line: LineUse | None = None

    def to_json(self) -> dict[str, Any]:
        """The snapshot as JSON-ready data (NaN becomes None)."""
        data: dict[str, Any] = _finite(asdict(self))
        return data


def _finite(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite(v) for v in value]
    return value


def _severity_name(value: int) -> str:
    try:
        return m.Severity(value).name
    except ValueError:
        return str(value)


class TelemetryModel:
    """The latest of everything the robot (``robot_system``) sent, and its message rates.

    ``feed(t, msg)`` for every decoded message (``t`` its receive time, Unix s);
    ``snapshot(now, stats)`` whenever a view is wanted (``stats``: the endpoint's counters
    of the robot's peer). Not thread-safe: feed and snapshot from one thread, or guard
    both with one lock.
    """

    def __init__(self, robot_system: int = m.ROBOT_SYSID, texts_kept: int = TEXTS_KEPT):
        self.robot_system = robot_system
        self.heartbeat: m.Message | None = None
        self.heartbeat_time: float | None = None
        self.state: m.Message | None = None
        self.state_time: float | None = None
        self.truth: m.Message | None = None
        self.loop: m.Message | None = None
        self.sys_status: m.Message | None = None
        self.line: m.Message | None = None
        self.clock = BootClock()
        self.texts: deque[Text] = deque(maxlen=texts_kept)
        self._assembler = StatustextAssembler()
        self._times: dict[str, deque[float]] = {}
        self.messages = 0
        self.first_time: float | None = None
        self.heard_time: float | None = None  # receive time of the robot's latest message

    def feed(self, t: float, msg: m.Message) -> None:
        """Take one message from the link, received at ``t`` (Unix s)."""
        if msg.get_srcSystem() != self.robot_system:
            return
        self.messages += 1
        if self.first_time is None:
            self.first_time = t
        self.heard_time = t
        name = msg.get_type()
        times = self._times.get(name)
        if times is None:
            times = self._times[name] = deque()
        times.append(t)
        cutoff = t - RATE_WINDOW_S
        while times[0] < cutoff:
            times.popleft()
        if isinstance(msg, m.BalanceState):
            self.state, self.state_time = msg, t
            self.clock.observe(float(msg.time_usec) * 1e-6)
        elif isinstance(msg, m.Heartbeat):
            self.heartbeat, self.heartbeat_time = msg, t
        elif isinstance(msg, m.BalanceTruth):
            self.truth = msg
        elif isinstance(msg, m.BalanceLoop):
            self.loop = msg
            self.clock.observe(float(msg.time_usec) * 1e-6)
        elif isinstance(msg, m.SysStatus):
            self.sys_status = msg
        elif isinstance(msg, m.BalanceLink):
            self.line = msg
        elif isinstance(msg, m.Statustext):
            text = self._assembler.feed(msg)
            if text is not None:
                self.texts.append(Text(t, _severity_name(int(msg.severity)), text))

    def link_lost(self, now: float) -> float | None:
        """How long (s) nothing has come from the robot at ``now`` (Unix s), if that is
        LINK_LOST_S or more (the link is lost); else None."""
        if self.heard_time is None:
            return None
        silent = now - self.heard_time
        return silent if silent >= LINK_LOST_S else None

    def rates(self, now: float) -> dict[str, float]:
        """Messages per second by name over the last RATE_WINDOW_S before ``now``."""
        out: dict[str, float] = {}
        cutoff = now - RATE_WINDOW_S
        for name, times in self._times.items():
            while times and times[0] < cutoff:
                times.popleft()
            if len(times) >= 2 and times[-1] > times[0]:
                # Intervals between the messages in the window: right for a 1 Hz stream
                # seen twice as for a 200 Hz one, before the window has filled too.
                out[name] = (len(times) - 1) / (times[-1] - times[0])
            elif times and self.first_time is not None:
                out[name] = len(times) / min(RATE_WINDOW_S, max(now - self.first_time, 1e-3))
        return dict(sorted(out.items()))

    def snapshot(self, now: float, stats: PeerStats | None = None) -> Snapshot:
        """What is known at ``now`` (Unix s), with the link counters ``stats``."""
        hb_age = None if self.heartbeat_time is None else max(0.0, now - self.heartbeat_time)
        s = stats or PeerStats()
        robot_loss = None
        if self.sys_status is not None and int(self.sys_status.drop_rate_comm) >= 0:
            robot_loss = int(self.sys_status.drop_rate_comm) / 100.0
        link = LinkQuality(
            up=hb_age is not None and hb_age < HEARTBEAT_TIMEOUT_S,
            heartbeat_age_s=hb_age,
            loss_percent=s.loss_percent,
            frames=s.frames_ok,
            lost=s.seq_lost,
            bad_crc=s.bad_crc,
            signing_rejects=s.signing_rejects,
            unsigned_rejects=s.unsigned_rejects,
            bad_signatures=s.bad_signatures,
            replays=s.replays,
            rates_hz=self.rates(now),
            robot_rx_loss_percent=robot_loss,
        )
        st, hb, loop = self.state, self.heartbeat, self.loop
        mode: str | None = None
        if st is not None:
            mode = _mode_name(int(st.mode))
        elif hb is not None:
            mode = _mode_name(balance_mode_of(int(hb.custom_mode)))
        armed = None
        if hb is not None:
            armed = bool(int(hb.base_mode) & m.MAV_MODE_FLAG_SAFETY_ARMED)
        timing = None
        if loop is not None:
            timing = LoopTiming(
                rate_hz=float(loop.rate),
                period_mean_us=float(loop.period_mean),
                period_err_p99_us=float(loop.period_err_p99),
                period_err_max_us=float(loop.period_err_max),
                load_percent=float(loop.load),
                ticks=int(loop.ticks),
                overruns=int(loop.overruns),
            )
        battery = None
        if self.sys_status is not None and int(self.sys_status.voltage_battery) != 0xFFFF:
            battery = int(self.sys_status.voltage_battery) / 1000.0

        def of(name: str, scale: float = 1.0) -> float | None:
            return None if st is None else float(getattr(st, name)) * scale

        deg = 180.0 / math.pi
        return Snapshot(
            time=now,
            link=link,
            mode=mode,
            armed=armed,
            boot_s=self.clock.latest,
            state_age_s=None if self.state_time is None else max(0.0, now - self.state_time),
            pitch_deg=of("pitch", deg),
            accel_pitch_deg=of("accel_pitch", deg),
            pitch_ref_deg=of("pitch_ref", deg),
            pitch_rate_deg_s=of("pitch_rate", deg),
            x_m=of("x"),
            x_ref_m=of("x_ref"),
            velocity_m_s=of("velocity"),
            yaw_deg=of("yaw", deg),
            yaw_ref_deg=of("yaw_ref", deg),
            torque_left_nm=of("torque_left"),
            torque_right_nm=of("torque_right"),
            flags=[] if st is None else flag_names(int(st.flags)),
            truth_pitch_deg=None if self.truth is None else float(self.truth.theta) * deg,
            truth_x_m=None if self.truth is None else float(self.truth.x),
            loop=timing,
            battery_v=battery,
            restarts=self.clock.restarts,
            texts=list(self.texts),
            line=line_use(self.line, link.rates_hz) if self.line is not None else None,
        )


def line_use(msg: m.Message, received_hz: dict[str, float]) -> LineUse:
    """A BALANCE_LINK as a :class:`LineUse`, with what arrives of each stream."""
    streams = []
    for msg_id, asked, granted in zip(msg.stream_id, msg.asked, msg.granted, strict=True):
        cls = m.dialect.mavlink_map.get(int(msg_id)) if msg_id else None
        if cls is None or (asked <= 0 and granted <= 0):
            continue
        name = cls.msgname
        streams.append(StreamUse(name, float(asked), float(granted), received_hz.get(name, 0.0)))
    rate = float(msg.line_rate) if msg.line_rate > 0 else None
    try:
        source = m.LineSource(int(msg.source)).name
    except ValueError:
        source = str(int(msg.source))
    return LineUse(
        rate_bps=rate,
        source=source,
        budget_bps=float(msg.budget) if msg.budget > 0 else None,
        used_bps=float(msg.used),
        telemetry_bps=float(msg.telemetry),
        use_percent=100.0 * float(msg.used) / rate if rate else None,
        slowdown_ms=int(msg.slowdown),
        radio_txbuf=None if int(msg.txbuf) == 255 else int(msg.txbuf),
        held_back=int(msg.held_back),
        streams=streams,
        log_data_bps=float(msg.log_data),
    )


def _mode_name(value: int) -> str:
    try:
        return m.BalanceMode(value).name
    except ValueError:
        return f"MODE_{value}"


def flag_names(flags: int) -> list[str]:
    """The names of the BALANCE_STATE_FLAGS bits set in ``flags``."""
    return [f.name or str(f.value) for f in m.StateFlags if flags & f.value]
