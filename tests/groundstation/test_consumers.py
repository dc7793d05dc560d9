"""The consumers of a session composed as the commands compose them, against a real-time
robot on loopback UDP that is stopped and started again on the same port: the recording
goes on into a new segment that holds the new robot's parameters, the command is told,
and closing says what was recorded. Checked against the file, read back."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from analysis.info import log_info
from groundstation.consumers import Consumers
from groundstation.notice import Notice
from groundstation.session import Session
from protocol.log import log_records, read_log
from protocol.params import from_values
from sim_robot.params import RobotParams
from sim_robot.realtime import running_robot

#: Deadline of each condition waited for (s): a loaded machine is slow, never this slow.
WAIT_S = 60.0


def wait_until(condition: Callable[[], bool], what: str) -> None:
    end = time.monotonic() + WAIT_S
    while not condition():
        assert time.monotonic() < end, f"{what}: not within {WAIT_S:g} s"
        time.sleep(0.02)


def test_a_restarted_robot_is_a_new_segment_with_its_parameters_listed_again(
    tmp_path: Path,
) -> None:
    path = tmp_path / "restart.mcap"
    notices: list[Notice] = []
    second = from_values(RobotParams, {"KF_R": 0.3})  # the robot restarted with a change
    with running_robot() as (_server, url):
        listen = url.replace("udpout:", "udpin:")
        session = Session(url, command="test consumers")
        consumers = Consumers(session, notify=notices.append)
        consumers.subscribe(record=True, rerun=False)
        session.wait_robot()
        first = session.param_list()
        consumers.record(path, source="test consumers", params=first)
        recorder = consumers.recorder
        assert recorder is not None
        # The new robot's clock starts again from 0: well behind this one's.
        wait_until(lambda: recorder.messages > 400, "the first robot recorded")
    try:
        with running_robot(second, listen=listen):
            wait_until(lambda: recorder.restarts == 1, "the restart noticed")
            wait_until(lambda: bool(notices), "the restart said")
            assert consumers.alive
            lines = consumers.close()  # the listing under way finishes first
    finally:
        session.close()

    assert notices == [Notice("the robot restarted: new segment, listing its parameters")]
    assert len(lines) == 1 and lines[0].startswith("recorded ")
    assert lines[0].endswith(f", 0 dropped, 2 segments (robot restarted) -> {path}")
    contents = read_log(path)
    records = log_records(contents)
    assert not contents.truncated and contents.params == first
    (segment,) = [d for name, d in contents.metadata if name == "segment"]
    # The recorder's own count is the command's and log info's: two segments.
    (closing,) = [d for name, d in contents.metadata if name == "recorder"]
    assert closing["segments"] == "2" == str(len(_state_segments(path)))
    start = int(segment["log_time_ns"])
    listed = {
        r.fields["param_id"]: r.fields["param_value"]
        for r in records
        if r.name == "PARAM_VALUE" and r.log_time_ns >= start
    }
    assert set(listed) == set(first) and len(first) > 50
    assert abs(first["KF_R"] - 0.15) < 1e-6 and abs(listed["KF_R"] - 0.3) < 1e-6


def _state_segments(path: Path) -> tuple[object, ...]:
    state = log_info(path).balance_state
    assert state is not None
    return state.segments


def test_a_recording_holds_the_mission_its_legs_are_measured_against(tmp_path: Path) -> None:
    """The robot's lists are downloaded when recording starts and when its item count
    changes (a mission uploaded by another ground station meanwhile), so that the
    recording alone gives the mission's legs (``log summary``), on the robot's clock."""
    from analysis.legs import mission_legs
    from analysis.load import load_log
    from protocol import messages as m
    from protocol.client import Connection
    from protocol.services import MissionItem
    from protocol.services.mission_items import MAV_FRAME_LOCAL_NED

    path = tmp_path / "mission.mcap"
    point = MissionItem(m.dialect.MAV_CMD_NAV_WAYPOINT, MAV_FRAME_LOCAL_NED, x=4000)
    with running_robot(start="balance") as (server, url), Connection(url) as other:
        session = Session(url, command="test consumers")
        try:
            consumers = Consumers(session)
            consumers.subscribe(record=True, rerun=False)
            session.wait_robot()
            consumers.record(path, source="test consumers", params=session.param_list())
            wait_until(lambda: server.robot.mode == m.BalanceMode.BALANCE, "balancing")
            other.mission_upload([point])  # from another ground station
            recorder = consumers.recorder
            assert recorder is not None
            assert other.command(m.Cmd.MISSION_START, 0).accepted
            wait_until(lambda: server.runner.phase.value == "complete", "the mission run")
            time.sleep(1.5)  # a MISSION_CURRENT after it, and the state in the recording
            assert consumers.close()[0].startswith("recorded ")
        finally:
            session.close()
    log = load_log(path)
    items = log.tables["MISSION_ITEM_INT"]
    assert items.columns["x"].tolist()[-1] == 4000
    legs = mission_legs(log)
    assert [leg.seq for leg in legs.legs] == [0], legs.note
    (leg,) = legs.legs
    assert (leg.to_north_m, leg.to_east_m) == (0.4, 0.0)
    assert leg.miss_m <= server.robot.params.mis_accept_m + 0.01
    assert 0.4 / server.robot.params.drv_speed_m_s < leg.duration_s < 30.0


def test_the_recording_follows_the_plan_ids_and_without_them_the_count(tmp_path: Path) -> None:
    """A fence changed with the same count (another circle) is downloaded into the
    recording again, as MISSION_CURRENT's fence id changed; from a robot that sends no
    ids (all 0) a change of the mission's count still is. Seen by the session's own
    MISSION_ITEM_INT answers and checked in the file read back."""
    import queue

    from protocol import messages as m
    from protocol.client import Connection
    from protocol.services import MissionItem
    from protocol.services.mission_items import MAV_FRAME_LOCAL_NED, MAV_MISSION_TYPE_FENCE

    circle = m.dialect.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
    point = m.dialect.MAV_CMD_NAV_WAYPOINT

    def fence(radius_m: float) -> list[MissionItem]:
        return [MissionItem(circle, MAV_FRAME_LOCAL_NED, param1=radius_m)]

    def mission(*xs: int) -> list[MissionItem]:
        return [MissionItem(point, MAV_FRAME_LOCAL_NED, x=x) for x in xs]

    path = tmp_path / "lists.mcap"
    with running_robot() as (server, url), Connection(url) as other:
        other.mission_upload(fence(2.0), MAV_MISSION_TYPE_FENCE)
        session = Session(url, command="test consumers")
        try:
            items = session.subscribe(m.MissionItemInt, maxsize=256)
            consumers = Consumers(session)
            consumers.subscribe(record=True, rerun=False)
            session.wait_robot()
            consumers.record(path, source="test consumers", params=session.param_list())

            def downloads(want: Callable[[m.Message], bool], what: str) -> None:
                end = time.monotonic() + WAIT_S
                while True:
                    assert time.monotonic() < end, f"{what}: not within {WAIT_S:g} s"
                    try:
                        if want(items.get(0.1).msg):
                            return
                    except queue.Empty:
                        pass

            downloads(lambda msg: msg.mission_type == 1 and msg.param1 == 2.0, "the first fence")
            other.mission_upload(fence(3.0), MAV_MISSION_TYPE_FENCE)  # same count, new id
            downloads(lambda msg: msg.mission_type == 1 and msg.param1 == 3.0, "the new fence")
            # A robot without plan ids: 0 in MISSION_CURRENT and MISSION_COUNT alike.
            server.missions.server.plan_id = lambda mission_type: 0  # type: ignore[method-assign]
            other.mission_upload(mission(1000, 2000))
            downloads(lambda msg: msg.mission_type == 0 and msg.x == 2000, "a mission of 2")
            assert other.mission_list().opaque_id == 0
            assert consumers.close()[0].startswith("recorded ")
        finally:
            session.close()
    listed = [r.fields for r in log_records(read_log(path)) if r.name == "MISSION_ITEM_INT"]
    radii = [f["param1"] for f in listed if f["mission_type"] == 1]
    assert 2.0 in radii and 3.0 in radii
    assert [f["x"] for f in listed if f["mission_type"] == 0][-2:] == [1000, 2000]
