"""The real-time robot: the lockstep robot on a timer, behind a MAVLink endpoint.

The control loop runs at LOOP_RATE against the monotonic clock; the physics runs inside
each tick at SIM_PHYS_HZ. While waiting for the next tick the loop polls the endpoint,
so commands are answered within a tick. This module only turns frames into robot inputs
and robot state into frames: the behaviour is the tick function's.

Telemetry, to every connected ground station: HEARTBEAT (1 Hz), BALANCE_STATE (every
tick unless TEL_STATE_HZ says otherwise), BALANCE_TRUTH (TEL_TRUTH_HZ), BALANCE_SENSORS
(TEL_SENS_HZ), ATTITUDE, LOCAL_POSITION_NED and SYS_STATUS (TEL_ATT_HZ; the battery is the
supply, MOT_VSUP), BALANCE_SYSID with each BALANCE_STATE while the SYSID mode runs,
BALANCE_LOOP and BALANCE_LINK (1 Hz), STATUSTEXT for every event; EXTENDED_SYS_STATE and
HOME_POSITION when asked, BALANCE_FILTER_INPUTS while BALANCE_STATE is slower than the
loop (:mod:`sim_robot.filter_batch`). SET_MESSAGE_INTERVAL overrides a rate for the session.
Everything fits the line where its rate is known (a serial baud, TEL_LINE_RATE) and backs
off on RADIO_STATUS: :mod:`protocol.services.line_share`; every message sent has its place
in the line's plan (:meth:`RobotServer.line_plan`), and a stream whose grant moves is
said so unasked, in MESSAGE_INTERVAL.

The mission protocol stores a mission and a fence (:mod:`sim_robot.missions`; MISSION_CURRENT
at 1 Hz); HOME_POSITION and GPS_GLOBAL_ORIGIN carry the start point's latitude and
longitude (MIS_ORIGIN_LAT/LON), sent when asked and to everyone when they change.

The on-board logs of a log folder (``--log-dir``, :mod:`sim_robot.log_folder`: one per
arming) are served with MAVLink's log protocol (:mod:`protocol.services.log_server`),
LOG_DATA paced to the line within the tick's work budget, the streams reduced meanwhile.

What a real robot does too is the contract (:mod:`protocol.robot`); BALANCE_TRUTH and
the commands MAV_CMD_BALANCE_PUSH and MAV_CMD_BALANCE_RESET are the simulator's own.

Standard clients (MAVSDK, QGroundControl) get what they ask a vehicle for at connect:
AUTOPILOT_VERSION, HOME_POSITION and EXTENDED_SYS_STATE on MAV_CMD_REQUEST_MESSAGE,
AUTOPILOT_VERSION on MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, HOME_POSITION on
MAV_CMD_GET_HOME_POSITION (MAVProxy), PING replies, and the mode
in HEARTBEAT in a form they read (:mod:`protocol.robot.modes`; :mod:`sim_robot.vehicle_info`).
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np

from protocol import messages as m
from protocol.endpoint import Endpoint, allow_heartbeats_and_radios
from protocol.links import (
    ROBOT_DEFAULT_URL,
    Link,
    Peer,
    open_link,
    open_pty_pair,
    parse_url,
    reaching_url,
)
from protocol.log import LogWriter
from protocol.params import ParamTable, from_values, to_values
from protocol.robot import modes
from protocol.services import (
    CommandServer,
    HeartbeatService,
    LogServer,
    NoLogs,
    OwnStatus,
    ParamServer,
    StatustextIds,
    param_value_message,
    statustext_messages,
)
from protocol.services.line_share import (
    LinePlan,
    StreamGrant,
    TelemetryLine,
    changed_grants,
    frame_bytes,
)
from protocol.services.mission_items import (
    MAV_MISSION_TYPE_FENCE,
    MAV_MISSION_TYPE_MISSION,
    item_int_message,
)
from protocol.shutdown import Stop, stop_on_signals
from protocol.signing import load_key
from sim_robot.filter_batch import FilterBatcher
from sim_robot.lockstep import Robot, Start
from sim_robot.log_folder import DEFAULT_MAX_BYTES, LogFolder
from sim_robot.mission_runner import MissionRunner, pose_of
from sim_robot.missions import RobotMissions
from sim_robot.onboard_log import open_onboard_log
from sim_robot.params import PARAM_SPECS, RobotParams
from sim_robot.vehicle_info import (
    autopilot_version,
    extended_sys_state,
    gps_global_origin,
    home_position,
    ping_reply,
)

Clock = Callable[[], float]

FINE_WAIT_S: Final = 0.0015
# The telemetry streams the robot schedules (what SET_MESSAGE_INTERVAL can change).
STREAMS: Final = (
    m.BalanceState.id,
    m.BalanceFilterInputs.id,
    m.BalanceTruth.id,
    m.BalanceSensors.id,
    m.Attitude.id,
    m.LocalPositionNed.id,
    m.SysStatus.id,
    m.ExtendedSysState.id,
    m.HomePosition.id,
)
# What rides with a stream's every message: BALANCE_SYSID with BALANCE_STATE while SYSID
# injects (the two are of one tick).
SYSID_RIDERS: Final = {m.BalanceState.id: (m.BalanceSysid.id,)}
# What the robot sends once a second whatever the streams (HEARTBEAT; BALANCE_LOOP and
# BALANCE_LINK from tick(); MISSION_CURRENT from the mission server).
REPORTS: Final = (m.Heartbeat.id, m.BalanceLoop.id, m.BalanceLink.id, m.MissionCurrent.id)
# What the robot sends in answer to a request, or on an event: these share what the
# streams, the reports and the paced transfers leave of the line.
ANSWERS: Final = (
    m.CommandAck.id,
    m.MessageInterval.id,
    m.Statustext.id,
    m.AutopilotVersion.id,
    m.HomePosition.id,
    m.GpsGlobalOrigin.id,
    m.ExtendedSysState.id,
    m.Ping.id,
    m.BalanceLoop.id,
    m.MissionCount.id,
    m.MissionItemInt.id,
    m.MissionItemFloat.id,
    m.MissionRequestInt.id,
    m.MissionAck.id,
    m.MissionItemReached.id,
    m.MissionCurrent.id,
    m.LogEntry.id,
    # A BALANCE_STATE at a change of mode, a batch cut short by a parameter change.
    m.BalanceState.id,
    m.BalanceFilterInputs.id,
)
# The mission protocol's messages a ground station sends (sim_robot.missions serves them).
MISSION_MESSAGES: Final = (
    m.MissionCount,
    m.MissionItemInt,
    m.MissionItemFloat,
    m.MissionRequestList,
    m.MissionRequestInt,
    m.MissionRequest,
    m.MissionClearAll,
    m.MissionSetCurrent,
    m.MissionAck,
)
# Parameters that move the start point on the earth: HOME_POSITION goes out again.
ORIGIN_PARAMS: Final = frozenset({"MIS_ORIGIN_LAT", "MIS_ORIGIN_LON", "MIS_ORIGIN_ALT"})
# Streams that are off unless a client asks for them with SET_MESSAGE_INTERVAL.
ON_REQUEST: Final = (m.ExtendedSysState.id, m.HomePosition.id)
SPIN_S: Final = 0.0001
STATS_PERIOD_S: Final = 1.0
# A log download on a link with no line rate (UDP, a plain pty): this many bytes a second
# at most, sent in bunches while the tick has worked less than LOG_WORK_S of its period;
# a late tick sends what its lateness allows, up to LOG_BURST_S of it.
LOG_UDP_BYTES_S: Final = 2_000_000
LOG_WORK_S: Final = 0.002
LOG_BURST_S: Final = 0.02
LOG_BUNCH: Final = 12  # LOG_DATA frames: one UDP datagram (protocol.endpoint's JOIN_MAX)
# A log download on a serial line (its baud known) keeps the link's transmit buffer
# holding LOG_FILL_S of the line's bytes, as ArduPilot sends LOG_DATA while its UART has
# room: the line carries what the streams and what goes first leave of it, and a command's
# reply waits at most that long behind LOG_DATA. Where the line's rate is TEL_LINE_RATE
# (a radio bridge the robot cannot see), a download gets BRIDGE_LOG_SHARE of it. The
# streams are reduced to DOWNLOAD_TELEMETRY_SHARE of the line meanwhile.
LOG_FILL_S: Final = 0.05
BRIDGE_LOG_SHARE: Final = 0.92
DOWNLOAD_TELEMETRY_SHARE: Final = 0.05
# BALANCE_FILTER_INPUTS goes before the other streams on a line while it takes at most
# this share of the streams' budget (at 200 Hz: 51 % of a 57,600 line's, 25 % of 115,200's).
BATCH_SHARE: Final = 0.6
# Batches that wait for room on the line at most (10 ticks each: 0.2 s at 200 Hz).
BATCH_WAIT: Final = 4
_INT_TYPES: Final = ("uint", "int")


@dataclass(frozen=True)
class ServeConfig:
    """What ``sim serve`` was asked for. ``listen`` None means a new pty, carrying what a
    serial line of ``baud`` would when that is given."""

    listen: str | None = ROBOT_DEFAULT_URL
    baud: int | None = None
    overrides: Mapping[str, float] = field(default_factory=dict)
    log: Path | None = None
    log_dir: Path | None = None
    log_dir_max_bytes: int = DEFAULT_MAX_BYTES
    key: Path | None = None
    duration: float | None = None
    seed: int = 0


class LoopStats:
    """Period statistics of the control loop over a report window.

    ``record(period_s, work_s)`` once per tick; ``report()`` returns the window's mean
    period, p99 and max of |period - nominal| (all in microseconds), the load (%), and
    starts a new window. Overruns (a tick started more than a period late) count since boot.
    """

    def __init__(self, nominal_s: float, capacity: int = 4096):
        self.nominal_s = nominal_s
        self._periods = np.zeros(capacity)
        self._work = 0.0
        self._n = 0
        self.ticks = 0
        self.overruns = 0

    def record(self, period_s: float, work_s: float) -> None:
        if self._n < len(self._periods):
            self._periods[self._n] = period_s
            self._n += 1
        self._work += work_s
        self.ticks += 1
        if period_s > 2.0 * self.nominal_s:
            self.overruns += 1

    def report(self) -> dict[str, float]:
        periods = self._periods[: self._n]
        if self._n == 0:
            return {"period_mean": 0.0, "period_err_p99": 0.0, "period_err_max": 0.0, "load": 0.0}
        err = np.abs(periods - self.nominal_s)
        total = float(periods.sum())
        out = {
            "period_mean": float(periods.mean()) * 1e6,
            "period_err_p99": float(np.percentile(err, 99)) * 1e6,
            "period_err_max": float(err.max()) * 1e6,
            "load": 100.0 * self._work / total if total > 0 else 0.0,
        }
        self._n = 0
        self._work = 0.0
        return out


def message_from_columns(
    cls: type[m.Message], columns: Mapping[str, np.ndarray], row: int
) -> m.Message:
    """The MAVLink message of one telemetry row (columns named as the dialect's fields)."""
    args: list[Any] = []
    for name, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        value = columns[name][row]
        args.append(int(value) if ftype.startswith(_INT_TYPES) else float(value))
    return cls(*args)


def battery_mv(supply_v: float) -> int:
    """SYS_STATUS.voltage_battery (mV) of a supply of ``supply_v`` V (MOT_VSUP): the robot
    runs from its battery. The field is a uint16 whose top value means unknown, so a
    supply above 65.534 V is reported as that much."""
    return min(round(supply_v * 1000.0), 0xFFFE)


class RobotServer:
    """The MAVLink shell around a :class:`Robot`: services in, telemetry out.

    Single-threaded: :meth:`handle` for each received message, with the time it came,
    :meth:`tick` once per control period. ``baud`` (serial links) gives the line's rate
    (:class:`~protocol.services.line_share.TelemetryLine`), as TEL_LINE_RATE does.
    ``clock`` gives the seconds of the first reports' schedule.
    """

    def __init__(
        self,
        robot: Robot,
        endpoint: Endpoint,
        *,
        log: LogWriter | None = None,
        clock: Clock = time.monotonic,
        baud: int | None = None,
        log_folder: LogFolder | None = None,
        utc: Clock = time.time,
    ):
        self.robot = robot
        self.endpoint = endpoint
        self.log = log
        #: The line: its rate, the streams' grants, the budget on the robot's clock.
        self.line = TelemetryLine(baud=baud, signed=endpoint.signed, now=robot.time_usec * 1e-6)
        self.line.set_param_rate(robot.active_params.tel_line_rate_bps)
        self.log_folder = log_folder
        self._utc = utc
        send = self._send
        own = (m.ROBOT_SYSID, m.ROBOT_COMPID)
        self._text_ids = StatustextIds()
        self.heartbeat = HeartbeatService(
            send,
            mav_type=m.MAV_TYPE_GROUND_ROVER,
            autopilot=m.MAV_AUTOPILOT_GENERIC,
            system_id=own[0],
            component_id=own[1],
            status=self._own_status,
        )
        self.commands = CommandServer(
            send, system_id=own[0], component_id=own[1], text_ids=self._text_ids
        )
        self.table = ParamTable(PARAM_SPECS, to_values(robot.params))
        self.params = ParamServer(
            self.table,
            send,
            on_change=self._param_changed,
            validate=self._param_valid,
            system_id=own[0],
            component_id=own[1],
            text_ids=self._text_ids,
            # A line with a rate gets one PARAM_VALUE at a time, paced in tick().
            max_per_tick=self._params_per_tick(),
        )
        self.missions = RobotMissions(
            self._send_mission,
            lambda: self.robot.params,
            self.position,
            text_ids=self._text_ids,
            on_change=self._mission_changed,
            on_current=lambda seq: self.runner.set_current(seq),
            status=lambda: self.runner.status(),
            keep_fence=robot.set_fence,
        )
        self.runner = MissionRunner(robot, self.missions, say=self._statustext)
        self.logs = LogServer(
            log_folder if log_folder is not None else NoLogs(),
            send,
            system_id=own[0],
            component_id=own[1],
            send_blocks=self._send_blocks,
        )
        self._log_credit = 0.0
        self._log_at: float | None = None
        # LOG_DATA bytes sent since the robot time (s) of the last BALANCE_LINK.
        self._log_bytes = 0
        self._log_since = robot.time_usec * 1e-6
        self._clock = clock
        self._downloading = False
        self._batcher = FilterBatcher()
        # Batches due and not yet sent, oldest first (the oldest give way when full).
        self._batches_waiting: deque[m.Message] = deque(maxlen=BATCH_WAIT)
        self._prev_mode = -1
        self._in_mission = False
        self._register_commands()
        # Message id -> s (0 = off), from SET_MESSAGE_INTERVAL.
        self._intervals: dict[int, float] = {}
        self._plan: dict[int, float] | None = None
        self._asked: dict[int, float] = {}
        # The grants a client last heard of (MESSAGE_INTERVAL, unasked, when they change).
        self._announced: dict[int, float] | None = None
        self._sysid_on = False
        # MESSAGE_INTERVAL replies, sent after the COMMAND_ACK they follow.
        self._after_ack: list[tuple[m.Message, Peer]] = []
        self._due: dict[int, float] = {}
        self._notes: list[str] = []
        self._checked: tuple[str, float, RobotParams] | None = None
        self._param_due = clock()
        self._north = 0.0
        self._east = 0.0
        self.stats = LoopStats(1.0 / robot.active_params.loop_rate_hz)
        self._next_stats = clock() + STATS_PERIOD_S
        self._loop_report = self.stats.report()

    # -- receiving -------------------------------------------------------------------------

    def _params_per_tick(self) -> int:
        return 1 if self.line.rate is not None else 8

    def _send(self, msg: m.Message, peer: Peer | None) -> None:
        """Send what goes first (module docstring of protocol.services.line_share)."""
        self.line.spend(frame_bytes(msg.get_msgId(), self.line.signed), self.robot.time_usec * 1e-6)
        self.endpoint.send(msg, peer)

    def _send_mission(self, msg: m.Message, peer: Peer | None) -> None:
        """The mission service's messages; its progress to every peer (MISSION_CURRENT,
        MISSION_ITEM_REACHED) goes to the logs too, on the robot's clock, so that a log
        says which item was current when, and when each was reached."""
        self._send(msg, peer)
        if peer is None and isinstance(msg, m.MissionCurrent | m.MissionItemReached):
            for log in self._writers():
                log.write(msg, self.robot.time_usec * 1000)

    def _log_mission_items(self, *kinds: int) -> None:
        """The stored lists' items into the logs (the mission and the fence, or those of
        ``kinds``): written when a run of the mission starts and when a list changes, so
        that every log that holds a run holds the items it ran and the fence it kept."""
        stamp = self.robot.time_usec * 1000
        server = self.missions.server
        for kind in kinds or (MAV_MISSION_TYPE_MISSION, MAV_MISSION_TYPE_FENCE):
            items = server.lists.get(kind, [])
            for log in self._writers():
                for seq, item in enumerate(items):
                    log.write(item_int_message(item, seq, kind, 0, 0), stamp)

    def _fills_link(self) -> bool:
        """Whether a log download fills the link's transmit buffer (a serial line whose
        baud gives the line's rate), rather than a share of the line's budget."""
        return self.line.source == m.LineSource.BAUD

    def _send_blocks(self, msgs: Sequence[m.Message], peer: Peer) -> None:
        """A tick's LOG_DATA, joined into as few writes as the link takes (on UDP several
        a datagram). On a serial line the link paces them: their bytes count in the
        line's use, not against the budget the streams and what goes first keep."""
        n = len(msgs) * frame_bytes(m.LogData.id, self.line.signed)
        t = self.robot.time_usec * 1e-6
        self._log_bytes += n
        if self._fills_link():
            self.line.carried(n, t)
        else:
            self.line.spend(n, t)
        self.endpoint.send_joined(msgs, peer)

    def handle(self, peer: Peer, msg: m.Message, now: float) -> None:
        """Take in ``msg`` from ``peer``, received at clock time ``now`` (s)."""
        self.heartbeat.on_message(peer, msg, now)
        if isinstance(msg, m.Heartbeat):
            # With signing on, an unsigned heartbeat passes (the spec lets other systems'
            # heartbeats through) but must not keep the link-loss failsafe quiet.
            if msg.type == m.MAV_TYPE_GCS and (not self.endpoint.signed or msg._signed):
                self.robot.gcs_heartbeat()
        elif isinstance(msg, m.CommandLong):
            if msg.target_system in (0, m.ROBOT_SYSID):
                # A command is as good a sign of life as a heartbeat (ArduPilot counts
                # its ground station's traffic too): on a lossy link three heartbeats in
                # a row may go missing while the commands get through.
                self.robot.gcs_heartbeat()
            self.commands.on_message(peer, msg, now)
        elif isinstance(msg, m.ManualControl):
            if msg.target in (0, m.ROBOT_SYSID):
                self.robot.gcs_heartbeat()
                self.robot.manual(_stick(msg.x), _stick(msg.r))
        elif isinstance(msg, m.RadioStatus):
            # A radio's report of its buffer: streams back off as ArduPilot's do.
            before = self.line.slowdown_ms
            self.line.on_message(msg)
            if self.line.slowdown_ms != before:
                self._plan = None
        elif isinstance(msg, m.Ping):
            reply = ping_reply(msg)
            if reply is not None:
                self._send(reply, peer)
        elif isinstance(msg, MISSION_MESSAGES):
            self.missions.server.on_message(peer, msg, now)
        elif isinstance(msg, m.LogRequestList | m.LogRequestData | m.LogRequestEnd | m.LogErase):
            self.logs.on_message(peer, msg, now)
        else:
            self.params.on_message(peer, msg, now)

    def _own_status(self) -> OwnStatus:
        mode = self.runner.reported_mode() or m.BalanceMode(self.robot.mode)
        return OwnStatus(
            base_mode=modes.base_mode(mode),
            custom_mode=modes.custom_mode(mode),
            system_status=modes.system_status(mode),
        )

    # -- commands --------------------------------------------------------------------------

    def _register_commands(self) -> None:
        r = self.robot
        reg = self.commands.register
        taking = self._taking_over
        reg(m.Cmd.BALANCE, lambda _p, c: taking(r.balance()))
        reg(m.Cmd.STOP, lambda _p, c: taking(r.stop()))
        reg(m.Cmd.DRIVE, lambda _p, c: taking(r.drive(c.param1, c.param2)))
        reg(m.Cmd.TURN, lambda _p, c: taking(r.turn(c.param1, c.param2)))
        reg(m.Cmd.GOTO, lambda _p, c: taking(r.goto(c.param1, c.param2)))
        reg(m.Cmd.PITCH, lambda _p, c: taking(r.pitch(c.param1)))
        reg(m.Cmd.SYSID, self._sysid)
        # The mission, as standard ground stations start, pause and end it.
        reg(m.Cmd.MISSION_START, self._mission_start)
        reg(m.Cmd.DO_PAUSE_CONTINUE, self._pause_continue)
        reg(m.Cmd.NAV_RETURN_TO_LAUNCH, lambda _p, c: _result(self.runner.rtl()))
        # The simulator's extensions of the contract (protocol.robot): a real robot has none.
        reg(m.Cmd.PUSH, lambda _p, c: _result(r.push(c.param1, c.param2)))
        reg(m.Cmd.RESET, self._reset)
        reg(m.Cmd.COMPONENT_ARM_DISARM, self._arm)
        reg(m.Cmd.DO_SET_MODE, self._set_mode)
        reg(m.Cmd.SET_MESSAGE_INTERVAL, self._set_interval)
        reg(m.Cmd.GET_MESSAGE_INTERVAL, self._get_interval)
        reg(m.Cmd.REQUEST_MESSAGE, self._request_message)
        reg(m.Cmd.REQUEST_AUTOPILOT_CAPABILITIES, self._request_capabilities)
        # The older form of REQUEST_MESSAGE(HOME_POSITION), which MAVProxy asks every few s.
        reg(m.Cmd.GET_HOME_POSITION, self._get_home)

    def _sysid(self, peer: Peer, c: m.CommandLong) -> tuple[m.Result, str]:
        # A NaN parameter takes its SID_ parameter (MAVLink's "unused").
        args = [
            v if math.isfinite(v) else None
            for v in (c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7)
        ]
        return self._taking_over(self.robot.sysid(*args))

    def _taking_over(self, reply: tuple[bool, str]) -> tuple[m.Result, str]:
        """A motion command accepted from a ground station ends a mission's run."""
        if reply[0]:
            self.runner.taken_over()
        return _result(reply)

    def _mission_start(self, peer: Peer, c: m.CommandLong) -> tuple[m.Result, str]:
        # param1 first item: 0 resumes at the current item, as ArduPilot takes it.
        first = int(c.param1) if math.isfinite(c.param1) and c.param1 >= 1 else None
        return _result(self.runner.start(first))

    def _pause_continue(self, peer: Peer, c: m.CommandLong) -> tuple[m.Result, str]:
        # param1: 0 pause, 1 continue (MAV_CMD_DO_PAUSE_CONTINUE).
        if math.isfinite(c.param1) and int(c.param1) == 1:
            return _result(self.runner.start(None))
        return _result(self.runner.pause())

    def _mission_changed(self, mission_type: int) -> None:
        if mission_type == 0:
            self.runner.forget()
        self._log_mission_items(mission_type)

    def _arm(self, peer: Peer, c: m.CommandLong) -> tuple[m.Result, str]:
        return _result(self.robot.balance() if c.param1 >= 0.5 else self.robot.stop())

    def _reset(self, peer: Peer, c: m.CommandLong) -> tuple[m.Result, str]:
        # Simulator only: a person's hands stand the robot up (an unused param is NaN).
        tilt = c.param1 if math.isfinite(c.param1) else 0.0
        return _result(self.robot.lift(tilt))

    def _set_mode(self, peer: Peer, c: m.CommandLong) -> tuple[m.Result, str]:
        # param2/param3: the PX4 main and sub mode that HEARTBEAT.custom_mode carries.
        if not math.isfinite(c.param2):
            return m.Result.DENIED, f"custom mode {c.param2} is not a number"
        mode = modes.mode_request(c.param2, c.param3)
        if mode == m.BalanceMode.IDLE:
            return self._taking_over(self.robot.stop())
        if mode == m.BalanceMode.BALANCE:
            # HOLD: a running mission pauses where it is (a start resumes it).
            if self.runner.running:
                return _result(self.runner.pause())
            return _result(self.robot.balance())
        if mode == m.BalanceMode.MISSION:
            return _result(self.runner.start(None))
        if mode == m.BalanceMode.RTL:
            return _result(self.runner.rtl())
        if mode == m.BalanceMode.MANUAL:
            # MANUAL_CONTROL drives a balancing robot whenever its sticks leave centre.
            if self.robot.mode in (m.BalanceMode.IDLE, m.BalanceMode.STARTUP, m.BalanceMode.FALLEN):
                return m.Result.DENIED, "POSCTL: balance first (arm), then drive with the sticks"
            return m.Result.ACCEPTED, ""
        return (
            m.Result.DENIED,
            f"mode {c.param2:g}/{c.param3:g}: settable are HOLD 4/3 (balance), READY 4/1"
            " (motors off), POSCTL 3/0 (sticks), MISSION 4/4, RTL 4/5; motions have their"
            " own commands",
        )

    def _set_interval(self, peer: Peer, c: m.CommandLong) -> tuple[m.Result, str]:
        if not math.isfinite(c.param1):
            return m.Result.DENIED, f"message id {c.param1} is not a number"
        msg_id = int(c.param1)
        if msg_id not in STREAMS:
            names = ", ".join(m.dialect.mavlink_map[i].msgname for i in STREAMS)
            return m.Result.DENIED, f"message {msg_id} is not a stream; streams: {names}"
        us = c.param2
        if us == -1:
            self._intervals[msg_id] = 0.0
        elif us == 0:
            self._intervals.pop(msg_id, None)
        elif us > 0 and math.isfinite(us):
            self._intervals[msg_id] = us * 1e-6
        else:
            return m.Result.DENIED, f"interval {us:g} us: want -1, 0 or > 0"
        self._plan = None
        # The line's budget wins: the rate granted is reported after the ACK.
        self._after_ack.append((self._interval_message(msg_id), peer))
        return m.Result.ACCEPTED, ""

    def _get_interval(self, peer: Peer, c: m.CommandLong) -> tuple[m.Result, str]:
        msg_id = int(c.param1) if math.isfinite(c.param1) else -1
        if msg_id not in STREAMS:
            return m.Result.DENIED, f"message {c.param1:g} is not a stream"
        self._after_ack.append((self._interval_message(msg_id), peer))
        return m.Result.ACCEPTED, ""

    def _interval_message(self, msg_id: int) -> m.Message:
        """MESSAGE_INTERVAL of a stream as granted on this line (-1 us: off)."""
        interval = self.plan()[msg_id]
        us = round(interval * 1e6) if interval > 0 else -1
        return m.MessageInterval(msg_id, min(us, 2**31 - 1))

    def _request_message(self, peer: Peer, c: m.CommandLong) -> tuple[m.Result, str]:
        msg_id = int(c.param1) if math.isfinite(c.param1) else -1
        makers: dict[int, Callable[[], m.Message]] = {
            m.BalanceLoop.id: self._loop_message,
            m.AutopilotVersion.id: autopilot_version,
            m.HomePosition.id: lambda: home_position(self.robot.time_usec, self.missions.origin),
            m.GpsGlobalOrigin.id: lambda: gps_global_origin(
                self.robot.time_usec, self.missions.origin
            ),
            m.ExtendedSysState.id: extended_sys_state,
        }
        make = makers.get(msg_id)
        if make is None:
            return m.Result.UNSUPPORTED, f"message {c.param1:g} cannot be requested"
        self._send(make(), peer)  # to the requester only, like the ACK that follows
        return m.Result.ACCEPTED, ""

    def _get_home(self, peer: Peer, c: m.CommandLong) -> tuple[m.Result, str]:
        self._send(home_position(self.robot.time_usec, self.missions.origin), peer)
        return m.Result.ACCEPTED, ""

    def _request_capabilities(self, peer: Peer, c: m.CommandLong) -> tuple[m.Result, str]:
        # The older form of REQUEST_MESSAGE(AUTOPILOT_VERSION): param1 1 asks for it.
        if not (math.isfinite(c.param1) and int(c.param1) == 1):
            return m.Result.DENIED, f"param1 {c.param1:g}: 1 asks for AUTOPILOT_VERSION"
        self._send(autopilot_version(), peer)
        return m.Result.ACCEPTED, ""

    # -- parameters ------------------------------------------------------------------------

    def _param_valid(self, name: str, value: float) -> None:
        # The table checked the range; building the dataclass checks the rest. Kept for
        # _param_changed, which the server calls next when this does not raise.
        params = from_values(RobotParams, {name: value}, base=self.robot.params)
        self._checked = (name, value, params)

    def _param_changed(self, name: str, value: float) -> None:
        checked, self._checked = self._checked, None
        if checked is not None and checked[:2] == (name, value):
            params = checked[2]
        else:
            params = from_values(RobotParams, {name: value}, base=self.robot.params)
        # The ticks gathered so far ran with the old value: their batch goes before the
        # PARAM_VALUE echo that the server sends next.
        while self._batches_waiting:
            self._send(self._batches_waiting.popleft(), None)
        for batch in self._batcher.flush():
            self._send(batch, None)
        _ok, note = self.robot.set_params(params)
        self._plan = None
        self.line.set_param_rate(self.robot.active_params.tel_line_rate_bps)
        self.params.max_per_tick = self._params_per_tick()
        if note:
            # Sent from tick(), after the PARAM_VALUE echo that confirms the set.
            self._notes.append(note)
        if name in ORIGIN_PARAMS:
            # Missions planned in latitude and longitude are placed about the new origin.
            self.missions.reload()
            for msg in (
                home_position(self.robot.time_usec, self.missions.origin),
                gps_global_origin(self.robot.time_usec, self.missions.origin),
            ):
                self._send(msg, None)
        for log in self._writers():
            log.write(param_value_message(self.table, name), self.robot.time_usec * 1000)

    # -- ticking ---------------------------------------------------------------------------

    def _statustext(self, severity: int, text: str, time_usec: int | None = None) -> None:
        stamp = (self.robot.time_usec if time_usec is None else time_usec) * 1000
        for msg in statustext_messages(text, severity, ids=self._text_ids):
            self._send(msg, None)
            for log in self._writers():
                log.write(msg, stamp)

    def _writers(self) -> list[LogWriter]:
        """The logs written now: ``--log``'s, and the folder's while armed."""
        folder = self.log_folder.writing if self.log_folder is not None else None
        return [w for w in (self.log, folder) if w is not None]

    def _arming(self, mode: int) -> None:
        """One log per arming in the log folder: started when the robot arms, finished
        when it disarms (IDLE, FALLEN)."""
        if self.log_folder is None:
            return
        armed = modes.armed(m.BalanceMode(mode))
        if armed and self.log_folder.writing is None:
            meta = {"mode": "realtime", "armed_utc": str(int(self._utc()))}
            self.log_folder.start(self.robot.params, meta)
        elif not armed and self.log_folder.writing is not None:
            self.log_folder.finish()

    def _serve_logs(self, now: float) -> None:
        """LOG_DATA for a download, in bunches while the tick has spent less than
        :data:`LOG_WORK_S` of its period, so the loop keeps its rate: on a serial line as
        much as the link's transmit buffer has room for (up to :data:`LOG_FILL_S` of the
        line); otherwise the rate's share of the bytes since the last tick (wall clock: a
        late tick sends what the line carried meanwhile, up to :data:`LOG_BURST_S` of it)."""
        if not self.logs.transferring(now):
            self.logs.tick(now, 0)
            self._log_at = now
            self._log_credit = 0.0
            return
        frame = frame_bytes(m.LogData.id, self.line.signed)
        line = self.line.rate
        if line is not None and self._fills_link():
            # As much as the link's transmit buffer has room for, up to LOG_FILL_S of it.
            fill = LOG_FILL_S * line + frame
            link = self.endpoint.link
            while self._clock() - now < LOG_WORK_S:
                bunch = min(LOG_BUNCH, int((fill - link.pending_bytes()) // frame))
                if bunch <= 0 or self.logs.tick(now, bunch) < bunch:
                    break
            return
        rate = BRIDGE_LOG_SHARE * line if line is not None else LOG_UDP_BYTES_S
        last = self._log_at if self._log_at is not None else now
        since = min(max(now - last, 0.0), LOG_BURST_S)
        self._log_at = now
        self._log_credit = min(self._log_credit + rate * since, rate * LOG_BURST_S + frame)
        while self._log_credit >= frame and self._clock() - now < LOG_WORK_S:
            bunch = min(LOG_BUNCH, int(self._log_credit // frame))
            sent = self.logs.tick(now, bunch)
            self._log_credit -= sent * frame
            if sent < bunch:
                break

    def plan(self) -> dict[int, float]:
        """Each telemetry stream's interval (s; 0 = off): the TEL_ parameters, then
        SET_MESSAGE_INTERVAL, then fitted to the line (all slowed alike to fit its share,
        and RADIO_STATUS's back-off)."""
        if self._plan is None:
            self._asked, self._plan = self._planned()
        return self._plan

    def _planned(self) -> tuple[dict[int, float], dict[int, float]]:
        """The intervals asked and those planned (:meth:`plan`), computed afresh."""
        p = self.robot.active_params

        def every(hz: float) -> float:
            return 1.0 / hz if hz > 0 else 0.0

        state_dt = every(p.tel_state_hz) or 1.0 / p.loop_rate_hz
        plan = {
            m.BalanceState.id: state_dt,
            # The filter's inputs tick by tick, when BALANCE_STATE does not carry them all.
            m.BalanceFilterInputs.id: (
                m.FILTER_BATCH / p.loop_rate_hz if state_dt > 1.01 / p.loop_rate_hz else 0.0
            ),
            m.BalanceTruth.id: every(p.tel_truth_hz),
            m.BalanceSensors.id: every(p.tel_sens_hz),
            m.Attitude.id: every(p.tel_att_hz),
            m.LocalPositionNed.id: every(p.tel_att_hz),
            m.SysStatus.id: every(p.tel_att_hz),
        }
        plan.update(dict.fromkeys(ON_REQUEST, 0.0))
        plan.update(self._intervals)
        asked = plan
        budget = self.line.stream_budget
        rate = self.line.rate
        if budget is not None and rate is not None:
            if self._downloading:
                budget = DOWNLOAD_TELEMETRY_SHARE * rate
            plan = self._fit(plan, budget, 1.0 / p.loop_rate_hz)
        # Fitted already; the line adds RADIO_STATUS's back-off.
        return asked, self.line.plan(plan, self._riders())

    def _riders(self) -> dict[int, tuple[int, ...]]:
        return dict(SYSID_RIDERS) if self._sysid_on else {}

    def line_plan(self) -> LinePlan:
        """Everything the robot sends, as its share of the line now (bytes/s):
        :class:`~protocol.services.line_share.LinePlan`. It reads the loop's plan and
        never sets it, so another thread may ask (a test, a benchmark)."""
        plan = self._plan
        if plan is None:
            plan = self._planned()[1]
        line = self.line
        param_s = line.param_interval()
        rate = line.rate

        def planned(log_rate: float) -> LinePlan:
            return line.line_plan(
                plan,
                riders=self._riders(),
                reports=dict.fromkeys(REPORTS, STATS_PERIOD_S),
                paced={
                    m.ParamValue.id: (
                        frame_bytes(m.ParamValue.id, line.signed) / param_s
                        if param_s > 0
                        else math.inf
                    ),
                    m.LogData.id: log_rate,
                },
                answers=ANSWERS,
            )

        if not self._downloading:
            return planned(0.0)
        if rate is None:
            return planned(LOG_UDP_BYTES_S)
        if self._fills_link():
            # A serial line's download takes all the rest; the answers go before it (each
            # one delays LOG_DATA), so they have no share of their own meanwhile.
            return planned(planned(0.0).answers_bps or 0.0)
        return planned(BRIDGE_LOG_SHARE * rate)

    def _announce_grants(self, plan: Mapping[int, float], answered: set[int]) -> None:
        """MESSAGE_INTERVAL to everyone for each stream whose grant changed since the
        last plan (the back-off, the line's budget, a rate set), but for those
        ``answered`` to their asker this tick (after its ACK, before these)."""
        before, self._announced = self._announced, dict(plan)
        if before is None:
            return
        for msg_id in changed_grants(before, plan):
            if msg_id not in answered:
                self._send(self._interval_message(msg_id), None)

    def grants(self) -> list[StreamGrant]:
        """Each stream: the interval asked and the interval granted on this line."""
        plan = self.plan()
        return self.line.grants(self._asked, plan)

    def _fit(self, plan: dict[int, float], budget: float, dt: float) -> dict[int, float]:
        """The streams within ``budget`` (bytes/s). When BALANCE_STATE must be slowed,
        BALANCE_FILTER_INPUTS comes on (unless a client switched it off) and goes first
        while it takes at most :data:`BATCH_SHARE` of the budget, so the analyser can
        still replay every tick; the other streams are slowed alike into the rest."""
        signed = self.line.signed
        riders = self._riders()

        def load(items: dict[int, float]) -> float:
            return sum(self.line.stream_bytes(k, riders) / v for k, v in items.items() if v > 0)

        if load(plan) <= budget:
            return plan
        batch = m.BalanceFilterInputs.id
        if plan.get(batch, 0.0) == 0.0 and batch not in self._intervals:
            plan = {**plan, batch: m.FILTER_BATCH * dt}
        fixed: dict[int, float] = {}
        if plan[batch] > 0 and frame_bytes(batch, signed) / plan[batch] <= BATCH_SHARE * budget:
            fixed = {batch: plan[batch]}
        rest = {k: v for k, v in plan.items() if k not in fixed}
        room = budget - load(fixed)
        need = load(rest)
        if need > room:
            rest = {k: v * need / room for k, v in rest.items()}
        return {**rest, **fixed}

    def _is_due(self, msg_id: int, interval: float, t: float) -> bool:
        """Whether stream ``msg_id`` is due at robot time ``t`` (s), every ``interval`` s."""
        return interval > 0 and t + 1e-9 >= self._due.get(msg_id, t)

    def _sent(self, msg_id: int, interval: float, t: float) -> None:
        # Keep the phase; after a change of rate, or a message that waited for room on
        # the line, do not send a burst.
        due = self._due.get(msg_id, t)
        self._due[msg_id] = max(due + interval, t + 0.5 * interval)

    def tick(self, now: float) -> None:
        """One control period: run the robot, send what is due, log, report."""
        tel = self.robot.run(1)
        state = tel["BALANCE_STATE"]
        pose = pose_of(state, 0)
        v, yaw = pose.speed_m_s, pose.yaw_rad
        # The plane position the estimator dead reckons (yaw left-positive; NED east right).
        self._north, self._east = pose.north_m, pose.east_m
        self.runner.tick(pose, int(state["time_usec"][0]) * 1e-6)
        self.runner.stamp(state)
        in_mission = self.runner.reported_mode() == m.BalanceMode.MISSION
        if in_mission and not self._in_mission:
            self._log_mission_items()
        self._in_mission = in_mission
        sysid = tel["BALANCE_SYSID"]
        sysid_on = len(sysid["time_usec"]) > 0
        if sysid_on != self._sysid_on:
            # BALANCE_SYSID rides with BALANCE_STATE: planned with it while it runs.
            self._sysid_on = sysid_on
            self._plan = None
        plan = self.plan()
        # Streams are scheduled on the robot's own clock, which advances exactly one
        # period a tick: a loop-rate stream then carries every tick, however late or
        # bunched the ticks run against the wall clock on a loaded machine.
        t = int(state["time_usec"][0]) * 1e-6
        time_usec = int(state["time_usec"][0])
        mode = int(state["mode"][0])
        self._arming(mode)
        signed = self.line.signed
        batch_dt = plan[m.BalanceFilterInputs.id]
        batches = batch_dt > 0
        if batches:
            # Gathered every tick; sent first, as the line has room. A batch that finds
            # no room waits for the next ticks (what goes first, the reports once a
            # second, may have just taken the budget's burst); one the line cannot carry
            # within BATCH_WAIT batches is a gap in the replay, as a lost one.
            every_batch = batch_dt <= 1.01 * m.FILTER_BATCH / self.robot.active_params.loop_rate_hz
            for batch in self._batcher.add(
                time_usec, float(state["gyro_rate"][0]), float(state["accel_pitch"][0]), mode
            ):
                if every_batch or self._is_due(m.BalanceFilterInputs.id, batch_dt, t):
                    if not every_batch:
                        self._sent(m.BalanceFilterInputs.id, batch_dt, t)
                    self._batches_waiting.append(batch)
        size = frame_bytes(m.BalanceFilterInputs.id, signed)
        while self._batches_waiting and self.line.may_send_stream(size, t):
            self.endpoint.send(self._batches_waiting.popleft(), None)
        # With the batches, every change of mode has its BALANCE_STATE, whatever the
        # line: the replay restarts there (STARTUP) and takes the start-up hold's bias.
        forced = batches and mode != self._prev_mode
        self._prev_mode = mode
        # While SYSID runs, what it injects goes with the state of its tick.
        with_state = list(SYSID_RIDERS[m.BalanceState.id]) if sysid_on else []

        def state_messages() -> list[m.Message]:
            out = [message_from_columns(m.BalanceState, state, 0)]
            if with_state:
                out.append(message_from_columns(m.BalanceSysid, sysid, 0))
            return out

        def one(make: Callable[[], m.Message]) -> Callable[[], list[m.Message]]:
            return lambda: [make()]

        streams: list[tuple[int, float, Callable[[], list[m.Message]], list[int]]] = [
            (m.BalanceState.id, t, state_messages, with_state),
            (
                m.BalanceTruth.id,
                t,
                one(lambda: message_from_columns(m.BalanceTruth, tel["BALANCE_TRUTH"], 0)),
                [],
            ),
            (
                m.BalanceSensors.id,
                t,
                one(lambda: message_from_columns(m.BalanceSensors, tel["BALANCE_SENSORS"], 0)),
                [],
            ),
            (m.Attitude.id, t, one(lambda: self._attitude(state, tel["BALANCE_SENSORS"])), []),
            (m.LocalPositionNed.id, t, one(lambda: self._position(time_usec, v, yaw)), []),
            (m.SysStatus.id, t, one(self._sys_status), []),
            (m.ExtendedSysState.id, now, one(extended_sys_state), []),
            (
                m.HomePosition.id,
                now,
                one(lambda: home_position(time_usec, self.missions.origin)),
                [],
            ),
        ]
        for msg_id, at, make, extra in streams:
            interval = plan[msg_id]
            if forced and msg_id == m.BalanceState.id:
                for msg in make():
                    self._send(msg, None)
                continue
            if not self._is_due(msg_id, interval, at):
                continue
            # A message the line has no room for now waits for the next tick (it is made
            # then, from that tick's state), so that no stream is starved by those
            # before it in this order.
            size = sum(frame_bytes(k, signed) for k in (msg_id, *extra))
            if self.line.may_send_stream(size, t):
                self._sent(msg_id, interval, at)
                for msg in make():
                    self.endpoint.send(msg, None)
        for time_usec, severity, text in self.robot.pop_timed_events():
            self._statustext(severity, text, time_usec)
        for note in self._notes:
            self._statustext(m.Severity.INFO, note)
        self._notes.clear()
        self.heartbeat.tick(now)
        self.commands.tick(now)
        self.missions.server.tick(now)
        answered = {
            int(msg.message_id) for msg, _ in self._after_ack if isinstance(msg, m.MessageInterval)
        }
        for msg, peer in self._after_ack:
            self._send(msg, peer)
        self._after_ack.clear()
        self._announce_grants(self.plan(), answered)
        if now >= self._param_due:
            self.params.tick(now)
            # On a line with a rate, one PARAM_VALUE per call, paced to its share.
            self._param_due = now + self.line.param_interval()
        downloading = self.logs.transferring(now)
        if downloading != self._downloading:
            self._downloading = downloading
            self._plan = None
            if self.line.rate is not None:
                self._notes.append(
                    f"log download: telemetry reduced to {DOWNLOAD_TELEMETRY_SHARE:.0%} of the"
                    " line"
                    if downloading
                    else "log download over: telemetry back to its rates"
                )
        self._serve_logs(now)
        if now >= self._next_stats:
            self._next_stats = now + STATS_PERIOD_S
            self._loop_report = self.stats.report()
            self._send(self._loop_message(), None)
            self._send(self._link_message(), None)
            if self.log_folder is not None:
                self.log_folder.enforce_cap()
        for log in self._writers():
            # Every tick, a little at a time: the writer closes a chunk each second of
            # log time, so a batch never stalls the loop.
            log.write_columns(tel)

    def _attitude(
        self, state: Mapping[str, np.ndarray], sensors: Mapping[str, np.ndarray]
    ) -> m.Message:
        # MAVLink: pitch positive nose-up, yaw positive clockwise seen from above.
        return m.Attitude(
            int(state["time_usec"][0] // 1000),
            0.0,
            -float(state["pitch"][0]),
            # ATTITUDE.yaw is -pi .. pi; the encoders' yaw counts whole turns.
            math.remainder(-float(state["yaw"][0]), math.tau),
            0.0,
            -float(state["pitch_rate"][0]),
            -float(sensors["gyro_yaw"][0]),
        )

    def position(self) -> tuple[float, float]:
        """Where the robot is: (north, east) m of its start, as LOCAL_POSITION_NED has it."""
        return self._north, self._east

    def _position(self, time_usec: int, v: float, yaw: float) -> m.Message:
        return m.LocalPositionNed(
            time_usec // 1000,
            self._north,
            self._east,
            0.0,
            v * math.cos(yaw),
            -v * math.sin(yaw),
            0.0,
        )

    def _sys_status(self) -> m.Message:
        sensors = 0b1 | 0b10  # 3D gyro, 3D accelerometer
        stats = self.endpoint.stats().values()
        lost = sum(s.seq_lost for s in stats)
        seen = sum(s.frames_ok for s in stats) + lost
        drop = int(10000 * lost / seen) if seen else 0
        load = int(10 * self._loop_report["load"])
        # MAVProxy reads a clear GEOFENCE health bit as a breach (ArduPilot sets it while
        # no fence is breached): set unless the robot is outside its fence.
        health = sensors
        if not self.robot.outside_fence():
            health |= m.dialect.MAV_SYS_STATUS_GEOFENCE
        battery = battery_mv(self.robot.active_params.mot_vsup_v)
        return m.SysStatus(
            sensors, sensors, health, min(load, 1000), battery, -1, -1, drop, 0, 0, 0, 0, 0
        )

    def _link_message(self) -> m.Message:
        """BALANCE_LINK, with the streams' budget in effect (reduced while a log download
        runs on a line whose rate is known) and, while one runs, LOG_DATA's bytes a
        second since the last (0 once it is over: the budget is back too)."""
        t = self.robot.time_usec * 1e-6
        span = t - self._log_since
        log_bps = self._log_bytes / span if span > 0 and self._downloading else 0.0
        self._log_bytes, self._log_since = 0, t
        rate = self.line.rate
        reduced = self._downloading and rate is not None
        budget = DOWNLOAD_TELEMETRY_SHARE * rate if reduced and rate is not None else None
        return self.line.report(
            self.robot.time_usec, self.grants(), budget=budget, log_data_bps=log_bps
        )

    def _loop_message(self) -> m.Message:
        r = self._loop_report
        return m.BalanceLoop(
            self.robot.time_usec,
            float(self.robot.active_params.loop_rate_hz),
            r["period_mean"],
            r["period_err_p99"],
            r["period_err_max"],
            r["load"],
            self.stats.ticks & 0xFFFFFFFF,
            self.stats.overruns & 0xFFFFFFFF,
        )


def _stick(value: int) -> float:
    """MANUAL_CONTROL axis (-1000 .. 1000, INT16_MAX when unused) to -1 .. 1."""
    if abs(value) > 1000:
        return 0.0
    return value / 1000.0


def _result(reply: tuple[bool, str]) -> tuple[m.Result, str]:
    ok, reason = reply
    return (m.Result.ACCEPTED, "") if ok else (m.Result.DENIED, reason)


def run_loop(
    server: RobotServer,
    *,
    duration: float | None = None,
    stop: threading.Event | Stop | None = None,
    clock: Clock = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
) -> None:
    """Run the control loop at LOOP_RATE until ``duration`` s pass or ``stop`` is set.

    Between ticks the endpoint is polled with the time left, so the loop sleeps in the
    poll and messages are handled as they come.
    """
    stop = stop or threading.Event()
    start = clock()
    period = 1.0 / server.robot.active_params.loop_rate_hz
    deadline = start
    last: float | None = None  # no period before the first tick
    while not stop.is_set():
        now = clock()
        if duration is not None and now - start >= duration:
            break
        while now < deadline:
            left = deadline - now
            if left > FINE_WAIT_S:
                # epoll waits in whole milliseconds, rounded up: poll for all but the last
                # stretch, handling messages as they come ...
                received = server.endpoint.poll(left - FINE_WAIT_S)
                at = clock()
                for peer, msg in received:
                    server.handle(peer, msg, at)
            elif left > SPIN_S:
                # ... sleep most of that stretch with the clock's own precision ...
                sleep(left - SPIN_S)
            # ... and spin the last few microseconds, which a sleep would overshoot.
            now = clock()
        tick_start = now
        for peer, msg in server.endpoint.poll(0.0):
            server.handle(peer, msg, tick_start)
        server.tick(tick_start)
        if last is not None:
            server.stats.record(tick_start - last, clock() - tick_start)
        last = tick_start
        deadline += period
        if clock() - deadline > period:
            # Far behind (a stall): start again from now rather than run a burst of ticks.
            deadline = clock()


@contextlib.contextmanager
def running_robot(
    params: RobotParams | None = None,
    seed: int = 0,
    *,
    listen: str = "udpin:127.0.0.1:0",
    start: Start = "idle",
    log: LogWriter | None = None,
) -> Iterator[tuple[RobotServer, str]]:
    """A real-time robot on a thread of its own, for the demo, benchmarks and tests.

    Yields the server and the URL a ground station reaches it at (port 0 picks a free
    port). On exit the loop is stopped and joined and the link closed.
    """
    params = params or RobotParams()
    Robot(params, seed).run(1)  # load the compiled core before the clock starts
    link = open_link(listen)
    try:
        server = RobotServer(
            Robot(params, seed, start=start), Endpoint(link, m.ROBOT_SYSID, m.ROBOT_COMPID), log=log
        )
        stop = threading.Event()
        thread = threading.Thread(
            target=run_loop, args=(server,), kwargs={"stop": stop}, name="robot-loop"
        )
        thread.start()
        try:
            yield server, reaching_url(link.url)
        finally:
            stop.set()
            thread.join(10)
    finally:
        link.close()


def _open_endpoint(config: ServeConfig, key: bytes | None) -> tuple[Endpoint, str, int | None]:
    link: Link
    baud: int | None = None
    if config.listen is None:
        link, where = open_pty_pair(baud=config.baud)
        baud = config.baud
        if baud is not None:
            where = f"{where} at {baud} baud"
    else:
        spec = parse_url(config.listen)
        link = open_link(spec)
        where = link.url  # with the port the system chose for port 0
        if spec.kind == "serial":
            baud = spec.baud
    accept = allow_heartbeats_and_radios(m.ROBOT_SYSID) if key is not None else None
    endpoint = Endpoint(link, m.ROBOT_SYSID, m.ROBOT_COMPID, key, accept_unsigned=accept)
    return endpoint, where, baud


def serve_forever(config: ServeConfig, announce: Callable[[str], None] = lambda s: None) -> None:
    """``sim serve``: build the robot, open the endpoint and the log, run until stopped.

    SIGINT and SIGTERM stop the loop cleanly: the log is finished and the link closed.
    Raises the protocol's and simulator's errors for bad input, before anything starts.
    """
    params = from_values(RobotParams, dict(config.overrides))
    key = load_key(config.key) if config.key is not None else None
    # Load the compiled core before the clock starts: the first tick must not be late.
    Robot(params, config.seed).run(1)
    robot = Robot(params, config.seed)
    endpoint, where, baud = _open_endpoint(config, key)
    log = None
    folder: LogFolder | None = None
    try:
        if config.log is not None:
            log = open_onboard_log(
                config.log, params, {"mode": "realtime", "seed": str(config.seed)}
            )
        if config.log_dir is not None:
            folder = LogFolder(config.log_dir, config.log_dir_max_bytes)
        server = RobotServer(robot, endpoint, log=log, baud=baud, log_folder=folder)
        with stop_on_signals() as stop:
            announce(f"robot serving on {where}" + (" (signed)" if key else ""))
            run_loop(server, duration=config.duration, stop=stop)
            # What each peer sent, and what of it was garbage or refused.
            for peer, stats in endpoint.stats().items():
                announce(f"link {peer}: {stats.describe()}")
    finally:
        if log is not None:
            log.close()
        if folder is not None:
            folder.close()
        endpoint.link.close()
