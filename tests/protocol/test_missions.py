"""The mission protocol's services, joined through real pack/parse on a virtual clock.

Every frame goes through the sans-I/O endpoint core (headers, float32 rounding, the
MAVLink 2 extension fields are real); only time is virtual and loss is seeded. Checked
against the list sent (a round trip), the stored list before a failed upload, and the
protocol's message sequence.
"""

from __future__ import annotations

import math
import random
from collections import deque
from collections.abc import Callable

import pytest

from protocol.endpoint import EndpointCore
from protocol.links import Peer
from protocol.messages import (
    Message,
    MissionAck,
    MissionCount,
    MissionCurrent,
    MissionItemFloat,
    MissionItemInt,
    MissionItemReached,
    MissionRequest,
    MissionRequestInt,
    dialect,
)
from protocol.services import (
    MissionClient,
    MissionItem,
    MissionOp,
    MissionRefused,
    MissionServer,
)
from protocol.services.mission_items import (
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_FRAME_LOCAL_NED,
    MAV_FRAME_MISSION,
    MAV_MISSION_TYPE_ALL,
    MAV_MISSION_TYPE_FENCE,
    MAV_MISSION_TYPE_MISSION,
    MAV_MISSION_TYPE_RALLY,
    item_float_message,
    item_of,
)
from tests.plan_ids import crc_of

GCS = Peer("udp", "127.0.0.1:40001")
OTHER_GCS = Peer("udp", "127.0.0.1:40002")
ROBOT = Peer("udp", "127.0.0.1:14550")


class LossyChannel:
    """A vehicle's server and a ground station's client joined by pack/receive, each way
    dropping frames with probability ``loss`` (seeded), delivering the rest a step later."""

    def __init__(self, rng: random.Random, loss: float = 0.0, step: float = 0.01):
        self.now = 0.0
        self.rng = rng
        self.loss = loss
        self.step = step
        self.robot_ep = EndpointCore(1, 1)
        self.gcs_ep = EndpointCore(255, 190)
        self.to_robot: deque[bytes] = deque()
        self.to_gcs: deque[bytes] = deque()
        self.cut = False  # the ground station's frames stop reaching the robot
        self.from_robot: list[Message] = []
        self.server = MissionServer(self.robot_send, system_id=1, component_id=1)
        self.client = MissionClient(self.gcs_send, target_system=1, target_component=1)

    def robot_send(self, msg: Message, peer: Peer | None) -> None:
        self.from_robot.append(msg)
        if self.rng.random() >= self.loss:
            self.to_gcs.append(self.robot_ep.pack(msg))

    def gcs_send(self, msg: Message, peer: Peer | None) -> None:
        data = self.gcs_ep.pack(msg)
        if not self.cut and self.rng.random() >= self.loss:
            self.to_robot.append(data)

    def pump(self) -> None:
        to_robot, self.to_robot = self.to_robot, deque()
        to_gcs, self.to_gcs = self.to_gcs, deque()
        for data in to_robot:
            for msg in self.robot_ep.receive(GCS, data, self.now):
                self.server.on_message(GCS, msg, self.now)
        for data in to_gcs:
            for msg in self.gcs_ep.receive(ROBOT, data, self.now):
                self.client.on_message(ROBOT, msg, self.now)
        self.now += self.step
        self.server.tick(self.now)
        self.client.tick(self.now)

    def run(self, op: MissionOp, limit: float = 120.0) -> MissionOp:
        start = self.now
        while not op.done:
            assert self.now - start < limit, "not done in virtual time"
            self.pump()
        return op

    def deliver(self, msg: Message, peer: Peer = GCS) -> None:
        """``msg`` from a ground station straight to the server."""
        (got,) = self.robot_ep.receive(peer, self.gcs_ep.pack(msg), self.now)
        self.server.on_message(peer, got, self.now)


def waypoints(count: int, rng: random.Random) -> list[MissionItem]:
    """A mixed list as planners send it: local and global waypoints, speed changes, NaN
    yaw, a return to launch at the end."""
    items: list[MissionItem] = []
    for k in range(count - 1):
        if k % 10 == 5:
            items.append(
                MissionItem(
                    dialect.MAV_CMD_DO_CHANGE_SPEED,
                    MAV_FRAME_MISSION,
                    param1=1,
                    param2=0.3 + k / 100,
                )
            )
        elif k % 2:
            items.append(
                MissionItem(
                    dialect.MAV_CMD_NAV_WAYPOINT,
                    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                    x=473977418 + rng.randrange(-5000, 5000),
                    y=85455939 + rng.randrange(-5000, 5000),
                    param4=math.nan,
                )
            )
        else:
            items.append(
                MissionItem(
                    dialect.MAV_CMD_NAV_WAYPOINT,
                    MAV_FRAME_LOCAL_NED,
                    x=rng.randrange(-30000, 30000),
                    y=rng.randrange(-30000, 30000),
                    param2=0.05 + k / 1000,
                )
            )
    items.append(MissionItem(dialect.MAV_CMD_NAV_RETURN_TO_LAUNCH, MAV_FRAME_MISSION))
    return items


def upload(
    ch: LossyChannel, items: list[MissionItem], kind: int = MAV_MISSION_TYPE_MISSION
) -> MissionOp:
    return ch.run(ch.client.start_upload(items, kind, now=ch.now, deadline=None))


def download(ch: LossyChannel, kind: int = MAV_MISSION_TYPE_MISSION) -> list[MissionItem]:
    op = ch.client.start_download(kind, now=ch.now, deadline=None)
    ch.run(op)
    assert op.error is None, op.error
    return op.items


def clear(ch: LossyChannel, kind: int) -> MissionOp:
    return ch.run(ch.client.start_clear(kind, now=ch.now, deadline=None))


def test_items_survive_both_message_forms_bit_for_bit(rng: random.Random) -> None:
    for item in waypoints(30, rng):
        back = item_of(item_float_message(item, 3, 0, 1, 1))
        # The float form holds a latitude to float32 (~1 m): only local items and commands
        # come back exactly; a global one within a few units of 1e-7 deg x 8.
        if item.frame == MAV_FRAME_GLOBAL_RELATIVE_ALT_INT:
            assert abs(back.x - item.x) <= 8 and abs(back.y - item.y) <= 8
        else:
            assert back == item
    nan_yaw = MissionItem(16, MAV_FRAME_LOCAL_NED, param4=math.nan)
    assert nan_yaw == MissionItem(16, MAV_FRAME_LOCAL_NED, param4=float("nan"))
    assert nan_yaw != MissionItem(16, MAV_FRAME_LOCAL_NED)


def test_upload_and_download_round_trip_both_lists(rng: random.Random) -> None:
    ch = LossyChannel(rng)
    mission = waypoints(12, rng)
    fence = [
        MissionItem(dialect.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, MAV_FRAME_LOCAL_NED, param1=3.0),
        *[
            MissionItem(
                dialect.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                MAV_FRAME_LOCAL_NED,
                x=x,
                y=y,
                param1=3,
            )
            for x, y in ((0, 0), (20000, 0), (0, 20000))
        ],
    ]
    assert upload(ch, mission).error is None
    assert upload(ch, fence, MAV_MISSION_TYPE_FENCE).error is None
    assert ch.server.mission == mission and ch.server.fence == fence
    assert download(ch) == mission
    assert download(ch, MAV_MISSION_TYPE_FENCE) == fence
    # The protocol's own sequence: one request per item, in order, without loss.
    requests = [int(m.seq) for m in ch.from_robot if isinstance(m, MissionRequestInt)]
    assert requests == [*range(12), *range(4)]


def test_plan_ids_name_each_stored_list_in_current_ack_and_count(rng: random.Random) -> None:
    """MAVLink's plan identities: the accepted upload's MISSION_ACK, a download's
    MISSION_COUNT and MISSION_CURRENT carry the same id of each list, equal to a second
    computation over the items as they came down; another list of the same count has
    another id, an empty list 0."""
    ch = LossyChannel(rng)
    mission = waypoints(6, rng)
    fence = [MissionItem(dialect.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, MAV_FRAME_LOCAL_NED, param1=3)]
    up = upload(ch, mission)
    assert up.error is None
    assert upload(ch, fence, MAV_MISSION_TYPE_FENCE).error is None
    ch.from_robot.clear()
    op = ch.client.start_download(MAV_MISSION_TYPE_MISSION, now=ch.now, deadline=None)
    ch.run(op)
    came = [msg for msg in ch.from_robot if isinstance(msg, MissionItemInt)]
    assert op.items == mission
    mission_id = crc_of(came)
    assert up.opaque_id == op.opaque_id == mission_id != 0
    ch.server.set_current(0)
    ch.pump()
    ch.pump()
    current = ch.client.current
    assert current is not None
    fence_id = ch.server.plan_id(MAV_MISSION_TYPE_FENCE)
    assert (current.mission_id, current.fence_id, current.rally_points_id) == (
        mission_id,
        fence_id,
        0,
    )
    # The fence changed, same count: another id. The same fence again: the same id.
    other = [MissionItem(dialect.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, MAV_FRAME_LOCAL_NED, param1=4)]
    assert upload(ch, other, MAV_MISSION_TYPE_FENCE).opaque_id not in (0, fence_id)
    assert upload(ch, fence, MAV_MISSION_TYPE_FENCE).opaque_id == fence_id

    # A refused upload's ACK carries no id, and the list's stays.
    def refuse(kind: int, items: list[MissionItem]) -> None:
        raise MissionRefused(dialect.MAV_MISSION_DENIED, "refused")

    ch.server._validate = refuse
    refused = upload(ch, other, MAV_MISSION_TYPE_FENCE)
    assert refused.error is not None and refused.opaque_id == 0
    assert ch.server.plan_id(MAV_MISSION_TYPE_FENCE) == fence_id
    ch.server._validate = None
    assert clear(ch, MAV_MISSION_TYPE_ALL).error is None
    assert ch.server.current_message().mission_id == 0 == ch.server.current_message().fence_id


def test_plan_ids_are_extensions_a_decoder_without_them_reads_as_before() -> None:
    """pymavlink's own common dialect (2.4.50's, without the plan ids) decodes the
    robot's MISSION_CURRENT, MISSION_ACK and MISSION_COUNT: their CRC_EXTRA is unchanged
    and the extension bytes beyond what it knows are dropped."""
    from pymavlink.dialects.v20 import common

    old = common.MAVLink(None, srcSystem=255, srcComponent=190)
    ep = EndpointCore(1, 1)
    sent = [
        MissionCurrent(2, 5, 3, 1, 0xDEADBEEF, 7, 0),
        MissionAck(255, 190, 0, 1, 0x12345678),
        MissionCount(255, 190, 5, 0, 0x9ABCDEF0),
    ]
    for msg in sent:
        got = old.parse_char(bytearray(ep.pack(msg)))
        assert got is not None and got.get_type() == msg.get_type()
        assert msg.crc_extra == type(got).crc_extra
        for name in got.fieldnames:
            assert getattr(got, name) == getattr(msg, name), name


def test_a_100_item_mission_through_20_percent_loss_each_way_comes_back_identical(
    rng: random.Random,
) -> None:
    ch = LossyChannel(rng, loss=0.2)
    mission = waypoints(100, rng)
    op = upload(ch, mission)
    assert op.error is None, op.error
    assert ch.server.mission == mission
    assert download(ch) == mission
    # Loss was there and was repaired: some items were asked for more than once.
    asked = [int(m.seq) for m in ch.from_robot if isinstance(m, MissionRequestInt)]
    assert len(asked) > 100 and sorted(set(asked)) == list(range(100))


def test_an_upload_cut_short_leaves_the_previous_mission(rng: random.Random) -> None:
    ch = LossyChannel(rng)
    first = waypoints(5, rng)
    assert upload(ch, first).error is None
    op = ch.client.start_upload(waypoints(20, rng), 0, now=ch.now, deadline=None)
    # Seven items in: the eighth is asked for, and its answer is the first lost.
    while len([m for m in ch.from_robot if isinstance(m, MissionRequestInt)]) < 5 + 8:
        ch.pump()
    ch.cut = True  # the ground station goes silent mid-transfer
    for _ in range(int(ch.server.transfer_timeout / ch.step) + 10):
        ch.pump()
    ch.cut = False
    ch.run(op)
    assert op.error is not None and "OPERATION_CANCELLED" in op.error
    assert "7 of 20 items in" in op.error and "the previous one is kept" in op.error
    assert ch.server.mission == first
    assert download(ch) == first


def test_a_refused_list_says_which_item_and_keeps_the_old_one(rng: random.Random) -> None:
    ch = LossyChannel(rng)
    first = waypoints(3, rng)
    assert upload(ch, first).error is None

    def no_loiter(kind: int, items: list[MissionItem]) -> None:
        for seq, item in enumerate(items):
            if item.command == dialect.MAV_CMD_NAV_LOITER_TIME:
                raise MissionRefused(
                    dialect.MAV_MISSION_UNSUPPORTED, f"item {seq}: NAV_LOITER_TIME is not supported"
                )

    ch.server._validate = no_loiter
    bad = [*first, MissionItem(dialect.MAV_CMD_NAV_LOITER_TIME, MAV_FRAME_LOCAL_NED, param1=5)]
    op = upload(ch, bad)
    assert op.result == dialect.MAV_MISSION_UNSUPPORTED
    assert op.error == (
        "mission upload refused (MAV_MISSION_UNSUPPORTED): item 3: NAV_LOITER_TIME is not supported"
    )
    assert ch.server.mission == first


def test_a_lost_final_ack_is_answered_again(rng: random.Random) -> None:
    ch = LossyChannel(rng)
    items = waypoints(3, rng)
    op = ch.client.start_upload(items, 0, now=ch.now, deadline=None)
    # Drop exactly the first MISSION_ACK the robot sends.
    send = ch.robot_send
    dropped: list[Message] = []

    def lose_first_ack(msg: Message, peer: Peer | None) -> None:
        if isinstance(msg, MissionAck) and not dropped:
            dropped.append(msg)
            return
        send(msg, peer)

    ch.server._send = lose_first_ack
    ch.run(op)
    assert dropped and op.error is None
    assert ch.server.mission == items


def test_rally_points_read_back_empty_and_refused_on_upload(rng: random.Random) -> None:
    ch = LossyChannel(rng)
    assert download(ch, MAV_MISSION_TYPE_RALLY) == []
    op = upload(ch, waypoints(2, rng), MAV_MISSION_TYPE_RALLY)
    assert op.result == dialect.MAV_MISSION_UNSUPPORTED
    assert op.error is not None and "only a mission and a fence" in op.error


def test_too_many_items_are_refused_for_space(rng: random.Random) -> None:
    ch = LossyChannel(rng)
    ch.server.capacity = 10
    op = upload(ch, waypoints(11, rng))
    assert op.result == dialect.MAV_MISSION_NO_SPACE and ch.server.mission == []


def test_clear_all_and_each(rng: random.Random) -> None:
    ch = LossyChannel(rng, loss=0.2)
    changed: list[int] = []
    ch.server._on_change = changed.append
    assert upload(ch, waypoints(4, rng)).error is None
    fence = [MissionItem(dialect.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, MAV_FRAME_LOCAL_NED, param1=2)]
    assert upload(ch, fence, MAV_MISSION_TYPE_FENCE).error is None
    assert (
        ch.run(ch.client.start_clear(MAV_MISSION_TYPE_FENCE, now=ch.now, deadline=None)).error
        is None
    )
    assert ch.server.fence == [] and len(ch.server.mission) == 4
    assert upload(ch, fence, MAV_MISSION_TYPE_FENCE).error is None
    assert (
        ch.run(ch.client.start_clear(MAV_MISSION_TYPE_ALL, now=ch.now, deadline=None)).error is None
    )
    assert ch.server.fence == [] and ch.server.mission == []
    assert changed == [0, 1, 1, 1, 0, 1]


def test_set_current_and_progress(rng: random.Random) -> None:
    ch = LossyChannel(rng)
    chosen: list[int] = []
    ch.server._on_current = chosen.append
    assert upload(ch, waypoints(6, rng)).error is None
    op = ch.run(ch.client.start_set_current(4, now=ch.now, deadline=None))
    assert op.error is None and chosen == [4]
    assert ch.client.current is not None and (ch.client.current.seq, ch.client.current.total) == (
        4,
        6,
    )
    bad = ch.run(ch.client.start_set_current(9, now=ch.now, deadline=None))
    assert bad.error == "MISSION_SET_CURRENT 9: the mission has 6 items (0..5)"
    assert ch.server.current == 4
    # The download marks the current item.
    down = ch.client.start_download(0, now=ch.now, deadline=None)
    ch.run(down)
    assert down.current == 4
    ch.server.reached(4)
    ch.pump()
    assert any(isinstance(m, MissionItemReached) and m.seq == 4 for m in ch.from_robot)
    # MISSION_CURRENT goes out once a second without being asked.
    before = sum(isinstance(m, MissionCurrent) for m in ch.from_robot)
    for _ in range(300):
        ch.pump()
    assert sum(isinstance(m, MissionCurrent) for m in ch.from_robot) - before == 3


def test_the_deprecated_float_forms_are_answered_in_kind(rng: random.Random) -> None:
    ch = LossyChannel(rng)
    items = waypoints(4, rng)
    ch.server.lists[0] = items
    ch.deliver(MissionRequest(1, 1, 2, 0))
    (answer,) = [m for m in ch.from_robot if isinstance(m, MissionItemFloat)]
    assert int(answer.seq) == 2 and item_of(answer) == items[2]
    # And an upload answered with MISSION_ITEM (as older MAVProxy does) is taken.
    ch.from_robot.clear()
    ch.deliver(MissionCount(1, 1, 1, 0))
    ch.deliver(item_float_message(items[0], 0, 0, 1, 1))
    assert ch.server.mission == [items[0]]
    assert [type(m) for m in ch.from_robot] == [MissionRequestInt, MissionAck]


def test_a_second_ground_station_waits_for_the_first(rng: random.Random) -> None:
    ch = LossyChannel(rng)
    ch.deliver(MissionCount(1, 1, 3, 0))
    ch.deliver(MissionCount(1, 1, 2, 0), OTHER_GCS)
    acks = [m for m in ch.from_robot if isinstance(m, MissionAck)]
    assert [int(a.type) for a in acks] == [dialect.MAV_MISSION_DENIED]
    assert ch.server.uploading == 0


def test_a_request_out_of_range_is_an_invalid_sequence(rng: random.Random) -> None:
    ch = LossyChannel(rng)
    ch.deliver(MissionRequestInt(1, 1, 0, 0))
    (ack,) = [m for m in ch.from_robot if isinstance(m, MissionAck)]
    assert int(ack.type) == dialect.MAV_MISSION_INVALID_SEQUENCE


@pytest.mark.parametrize("limit", [0.5])
def test_nobody_there_ends_at_the_deadline(rng: random.Random, limit: float) -> None:
    ch = LossyChannel(rng, loss=1.0)
    done: list[MissionOp] = []
    on_done: Callable[[MissionOp], None] = done.append
    op = ch.client.start_upload(waypoints(3, rng), 0, now=ch.now, deadline=limit, on_done=on_done)
    ch.run(op)
    assert done == [op]
    assert op.error == "mission upload: no MISSION_REQUEST for the 3 items within 0.5 s"


def test_a_vehicle_that_never_answers_is_told_before_the_deadline(rng: random.Random) -> None:
    ch = LossyChannel(rng, loss=1.0)
    ch.client.answer_within = 2.0
    op = ch.run(ch.client.start_download(0, now=ch.now, deadline=60.0))
    assert op.error == "mission download: no MISSION_COUNT within 2 s"
    assert ch.now < 2.1
