"""Every message the robot sends is in the line's plan: a session over a 5,760 B/s line
(a 57,600-baud radio, told by TEL_LINE_RATE) with a mission run and a SYSID chirp,
recorded by the ground station's recorder from its own connection, then counted by
message id from the recording.

Checked against the plan the robot keeps (:meth:`RobotServer.line_plan`): each id
recorded is in it, the streams with BALANCE_SYSID riding on BALANCE_STATE get what they
are granted and no more, counted on the robot's clock (BALANCE_SYSID's bytes are planned,
so BALANCE_STATE is not held back for them), and the answers stay within what the plan
leaves them.
"""

from __future__ import annotations

import queue
import threading
import time
from pathlib import Path

import numpy as np

from analysis.load import load_log
from groundstation.recorder import Recorder, open_recording
from protocol import messages as m
from protocol.client import Connection
from protocol.services import MissionItem
from protocol.services.line_share import TELEMETRY_SHARE, LinePlan, frame_bytes
from protocol.services.mission_items import MAV_FRAME_LOCAL_NED, MAV_FRAME_MISSION
from sim_robot.params import RobotParams
from sim_robot.realtime import RobotServer, running_robot

RATE = 5760.0
SYSID_S = 4.0


def _square() -> list[MissionItem]:
    wp = m.dialect.MAV_CMD_NAV_WAYPOINT
    at = [(0.5, 0.0), (0.5, 0.5), (0.0, 0.5), (0.0, 0.0)]
    return [
        MissionItem(m.dialect.MAV_CMD_DO_CHANGE_SPEED, MAV_FRAME_MISSION, param1=1, param2=0.4),
        *(MissionItem(wp, MAV_FRAME_LOCAL_NED, x=round(n * 1e4), y=round(e * 1e4)) for n, e in at),
    ]


def _wait_mode(conn: Connection, mode: m.BalanceMode, timeout: float) -> None:
    sub = conn.subscribe(m.BalanceState)
    try:
        deadline = time.monotonic() + timeout  # a hang guard only
        while sub.get(5.0).msg.mode != mode:
            assert time.monotonic() < deadline, f"no {mode.name}"
    finally:
        conn.unsubscribe(sub)


def _robot_s(conn: Connection) -> float:
    sub = conn.subscribe(m.BalanceState)
    try:
        return float(sub.get(5.0).msg.time_usec) * 1e-6
    finally:
        conn.unsubscribe(sub)


def _session(server: RobotServer, url: str, path: Path) -> tuple[LinePlan, LinePlan, float, float]:
    """The recorded session; the plans while the mission runs and while SYSID injects,
    and the robot times (s) SYSID's chirp ran between."""
    writer = open_recording(path, source="test", params=None)
    rec = Recorder(writer, path=path)
    with Connection(url) as conn:
        sub = conn.subscribe()
        done = threading.Event()

        def drain() -> None:
            while not done.is_set():
                try:
                    rec.feed(sub.get(0.2))
                except queue.Empty:
                    continue

        feeder = threading.Thread(target=drain, name="recorder")
        feeder.start()
        try:
            conn.wait_heartbeat(30)
            assert conn.command(m.Cmd.REQUEST_MESSAGE, m.AutopilotVersion.id).accepted
            assert conn.param_get("FS_TILT") is not None
            conn.mission_clear(255)
            conn.mission_upload(_square())
            conn.mission_download()
            assert conn.command(m.Cmd.BALANCE).accepted
            _wait_mode(conn, m.BalanceMode.BALANCE, 30)
            assert conn.command(m.Cmd.MISSION_START, 0, 0).accepted
            time.sleep(3.0)
            in_mission = server.line_plan()
            assert conn.command(m.Cmd.SYSID, 1, 1.0, 0.5, 4.0, SYSID_S, 0.0, 0.0).accepted
            _wait_mode(conn, m.BalanceMode.SYSID, 30)
            began = _robot_s(conn)
            time.sleep(SYSID_S / 2)
            in_sysid = server.line_plan()
            _wait_mode(conn, m.BalanceMode.BALANCE, 30)
            ended = _robot_s(conn)
        finally:
            done.set()
            feeder.join(10)
            conn.unsubscribe(sub)
    rec.close()
    return in_mission, in_sysid, began, ended


def _ids(log_names: list[str]) -> dict[str, int]:
    by_name = {cls.msgname: k for k, cls in m.dialect.mavlink_map.items()}
    return {name: by_name[name] for name in log_names if name in by_name}


def test_every_message_sent_is_in_the_line_plan(tmp_path: Path) -> None:
    params = RobotParams(tel_line_rate_bps=RATE)
    path = tmp_path / "session.mcap"
    with running_robot(params) as (server, url):
        in_mission, in_sysid, began, ended = _session(server, url, path)
    log = load_log(path)
    sent = {name: len(t) for name, t in log.tables.items() if len(t)}
    ids = _ids(list(sent))
    # What the session was: a mission run, SYSID injecting, requests answered.
    for name in ("MISSION_CURRENT", "MISSION_ITEM_INT", "BALANCE_SYSID", "COMMAND_ACK"):
        assert name in sent, sorted(sent)
    # Every message id the robot sent is counted in its plan.
    missing = [n for n, k in ids.items() if not (in_mission.covers(k) or in_sysid.covers(k))]
    assert not missing, missing
    assert set(ids) >= {n for n in sent if n != "RawFrame"}, sorted(sent)

    # While SYSID injects, BALANCE_SYSID rides on BALANCE_STATE and is planned with it:
    # the streams with it take the streams' share of the line, no more ...
    state_id, sysid_id = m.BalanceState.id, m.BalanceSysid.id
    assert sum(in_sysid.streams.values()) <= TELEMETRY_SHARE * RATE * (1 + 1e-9)
    assert in_sysid.streams[sysid_id] > 0 and in_mission.streams.get(sysid_id, 0.0) == 0.0
    # ... and each gets what it is granted, counted on the robot's clock (a rider the
    # plan left out would hold BALANCE_STATE back, below its grant).
    a, b = began + 0.5, ended - 0.5
    for msg_id, name in ((state_id, "BALANCE_STATE"), (sysid_id, "BALANCE_SYSID")):
        t = np.asarray(log.tables[name].columns["time_usec"], dtype=np.int64) * 1e-6
        hz = int(((t >= a) & (t <= b)).sum()) / (b - a)
        granted_hz = in_sysid.streams[msg_id] / frame_bytes(msg_id, signed=False)
        assert 0.85 * granted_hz <= hz <= 1.05 * granted_hz + 1.0 / (b - a), (name, hz)

    # The reports go once a second (those sent on an event or a request too, as
    # MISSION_CURRENT at each new item, are answers beyond that); the answers share
    # what the rest leaves.
    wall_s = max(
        (int(t.log_time_ns.max()) - int(t.log_time_ns.min())) * 1e-9
        for t in log.tables.values()
        if len(t)
    )
    answered = 0.0
    for name, k in ids.items():
        frame = frame_bytes(k, signed=False)
        share = in_mission.allotment(k)
        if share is None:
            answered += sent[name] * frame
        elif k in in_mission.reports:
            periodic = share / frame * wall_s + 2
            if k in in_mission.answers:
                answered += max(0.0, sent[name] - periodic) * frame
            else:
                assert sent[name] <= periodic, name
    assert in_mission.answers_bps is not None
    assert answered <= in_mission.answers_bps * wall_s
