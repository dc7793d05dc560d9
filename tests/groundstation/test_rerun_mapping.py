"""The mapping from messages to Rerun entities, checked against closed forms and itself.

- A stream cut into batches maps to exactly what the same rows give in one table (the
  live feed and the log viewer share the mapper, so this is what keeps them equal).
- Poses against closed forms and scipy's rotations; robot-time estimates by hand.
- Events: chunked STATUSTEXTs made by the project's own splitter come back whole; only
  parameter changes are events; the feed times untimed messages from the latest
  BALANCE_STATE.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from groundstation.rerun import entities as e
from groundstation.rerun import robot3d
from groundstation.rerun.feed import RerunFeed
from groundstation.rerun.mapping import Batch, EntityMapper
from groundstation.rerun.robot3d import Odometry, RobotGeometry, quaternions
from protocol import messages as m
from protocol.client import Received
from protocol.links import Peer
from protocol.log import Table, timed_table
from protocol.log.robot_time import estimate_robot_ns, robot_times
from protocol.services import statustext_messages
from sim_robot.realtime import message_from_columns
from sim_robot.scenarios import run_scenario

PEER = Peer("udp", "127.0.0.1:14550")
SEED = 20261215


@pytest.fixture(scope="module")
def telemetry() -> dict[str, dict[str, np.ndarray]]:
    # 25 deg start: start-up hold, then balance; big tilts, torques and a moving path.
    return run_scenario("fig12", duration=3.0, seed=0).telemetry


def _table(cols: dict[str, np.ndarray]) -> Table:
    return timed_table(dict(cols), np.asarray(cols["time_usec"], dtype=np.int64) * 1000, None)


def _flatten(batches: list[Batch]) -> dict[str, list[Any]]:
    """Entity -> [(times..., values...)] rows, from the arrow arrays send_columns would get."""
    out: dict[str, list[Any]] = {}
    for b in batches:
        times = [ix.as_arrow_array().cast("int64").to_pylist() for ix in b.indexes]
        values = [c.as_arrow_array().to_pylist() for c in b.columns]
        out.setdefault(b.entity, []).extend(zip(*times, *values, strict=True))
    return out


def _numbers(row: tuple[Any, ...]) -> np.ndarray | None:
    """A row's times and values as one float array (None if it holds text)."""
    flat: list[float] = []
    for item in row:
        for v in item if isinstance(item, list) else [item]:
            for x in v if isinstance(v, list) else [v]:
                if not isinstance(x, int | float):
                    return None
                flat.append(float(x))
    return np.asarray(flat)


def test_batches_map_to_what_one_table_maps_to(telemetry: dict[str, dict[str, np.ndarray]]) -> None:
    state = telemetry["BALANCE_STATE"]
    n = len(state["time_usec"])
    whole = _flatten(EntityMapper().map("BALANCE_STATE", _table(state)))
    rng = np.random.default_rng(SEED)
    cuts = np.sort(rng.choice(np.arange(1, n), size=60, replace=False))
    mapper = EntityMapper()
    parts: list[Batch] = []
    for lo, hi in zip(np.r_[0, cuts], np.r_[cuts, n], strict=True):
        parts.extend(mapper.map("BALANCE_STATE", _table({k: v[lo:hi] for k, v in state.items()})))
    cut = _flatten(parts)
    assert cut.keys() == whole.keys(), f"seed {SEED}"
    for entity, rows in whole.items():
        assert len(cut[entity]) == len(rows), entity
        for a, b in zip(cut[entity], rows, strict=True):
            flat_a, flat_b = _numbers(a), _numbers(b)
            if flat_a is None or flat_b is None:
                assert a == b, entity
            else:
                # The ground path is a running sum: batches add it up in another order.
                np.testing.assert_allclose(flat_a, flat_b, rtol=0, atol=1e-9, err_msg=entity)
    # A scenario starts in the start-up hold and then balances: one lane entry each.
    assert [r[1] for r in whole[e.MODE]] == [["STARTUP"], ["BALANCE"]]
    assert len(whole[e.PITCH.path]) == n


def test_scalars_are_the_telemetry_in_display_units(
    telemetry: dict[str, dict[str, np.ndarray]],
) -> None:
    state, truth = telemetry["BALANCE_STATE"], telemetry["BALANCE_TRUTH"]
    mapper = EntityMapper()
    rows = _flatten(mapper.map("BALANCE_STATE", _table(state)))
    rows |= _flatten(mapper.map("BALANCE_TRUTH", _table(truth)))

    def values(entity: str) -> np.ndarray:
        return np.asarray([r[1] for r in rows[entity]], dtype=float)

    deg = 180 / math.pi
    np.testing.assert_allclose(values(e.PITCH.path)[:, 0], state["pitch"] * deg)
    np.testing.assert_allclose(values(e.PITCH_ACCEL.path)[:, 0], state["accel_pitch"] * deg)
    np.testing.assert_allclose(values(e.PITCH_TRUE.path)[:, 0], truth["theta"] * deg)
    np.testing.assert_allclose(values(e.POSITION.path)[:, 0], state["x"])
    np.testing.assert_allclose(values(e.TORQUE_RIGHT.path)[:, 0], state["torque_right"])
    np.testing.assert_allclose(values(e.COV_ANGLE.path)[:, 0], state["cov_angle"] * deg**2)
    bound = values(e.INNOVATION_BOUND)
    np.testing.assert_allclose(bound[:, 0], 2 * np.sqrt(state["innovation_var"]) * deg)
    np.testing.assert_allclose(bound[:, 1], -bound[:, 0])
    times = np.asarray([r[0] for r in rows[e.PITCH.path]])
    np.testing.assert_array_equal(times, state["time_usec"] * 1000)


def test_ground_path_straight_then_along_the_heading() -> None:
    odo = Odometry()
    X, Y = odo.path(np.linspace(0.0, 1.0, 11), np.zeros(11))
    np.testing.assert_allclose(X, np.linspace(0.0, 1.0, 11))
    np.testing.assert_allclose(Y, 0.0)
    # Turned left by 90 deg, a further metre goes along +y.
    X, Y = odo.path(np.linspace(1.1, 2.0, 10), np.full(10, math.pi / 2))
    np.testing.assert_allclose(X, 1.0, atol=1e-12)
    np.testing.assert_allclose(Y, np.linspace(0.1, 1.0, 10))


def test_ground_path_of_a_steady_turn_is_a_circle() -> None:
    # 0.5 m/s while turning at 1 rad/s: a circle of radius 0.5 m about (0, 0.5).
    t = np.arange(0, 2 * math.pi, 0.001)
    X, Y = Odometry().path(0.5 * t, 1.0 * t)
    radius = np.hypot(X - 0.0, Y - 0.5)
    np.testing.assert_allclose(radius, 0.5, atol=1e-3)


@pytest.mark.parametrize("angle_deg", [-25.0, -5.0, 0.0, 10.0, 33.0])
def test_quaternions_rotate_as_scipy_does(angle_deg: float) -> None:
    angle = np.array([math.radians(angle_deg)])
    q = quaternions((0.0, 1.0, 0.0), angle)
    top = Rotation.from_quat(q[0]).apply([0.0, 0.0, 1.0])
    # A forward lean (theta > 0) moves the top of the body forward, along +x.
    np.testing.assert_allclose(top, [math.sin(angle[0]), 0.0, math.cos(angle[0])], atol=1e-12)


def test_poses_of_a_turn_on_the_spot() -> None:
    g = RobotGeometry()
    yaw = np.array([0.0, math.pi / 2])
    p = robot3d.poses(
        g, Odometry(), pitch_rad=np.zeros(2), x_m=np.zeros(2), x_ref_m=np.ones(2), yaw_rad=yaw
    )
    # Turning left on the spot: the left wheel rolls back, the right forward, by yaw D/2
    # over R; the top of a wheel moves the way its tread does.
    phi = g.wheel_separation_m / 2 * (math.pi / 2) / g.wheel_radius_m
    for side, sign in (("left", -1.0), ("right", 1.0)):
        top = Rotation.from_quat(p.wheel_rotation[side][1]).apply([0.0, 0.0, 1.0])
        np.testing.assert_allclose(top, [math.sin(sign * phi), 0.0, math.cos(phi)], atol=1e-12)
    # The target 1 m ahead, along the heading: +y once turned.
    np.testing.assert_allclose(p.target[1], [0.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(p.robot_translation[:, 2], g.wheel_radius_m)


def test_robot_time_of_untimed_rows_from_the_latest_reference() -> None:
    ref_receive = np.array([1_000, 2_000, 3_000], dtype=np.int64)
    ref_robot = np.array([10, 1_010, 2_500], dtype=np.int64)
    receive = np.array([500, 1_000, 1_500, 2_999, 3_500], dtype=np.int64)
    got = estimate_robot_ns(receive, ref_receive, ref_robot)
    np.testing.assert_array_equal(got, [-490, 10, 510, 2_009, 3_000])


def test_a_recording_times_its_statustext_from_balance_state() -> None:
    tables = {
        "BALANCE_STATE": {
            "time_usec": np.array([5_000_000, 5_005_000]),
            "log_time_ns": np.array([1_700_000_000_000_000_000, 1_700_000_000_005_000_000]),
        },
        "STATUSTEXT": {
            "text": np.array(["hi"], dtype=object),
            "log_time_ns": np.array([1_700_000_000_007_000_000]),
        },
    }
    given = {name: (cols, cols["log_time_ns"]) for name, cols in tables.items()}
    timed = robot_times(given, "unix")
    assert timed["STATUSTEXT"] is not None
    assert timed["STATUSTEXT"].tolist() == [5_007_000_000]
    on_board = robot_times(given, "boot")
    assert on_board["STATUSTEXT"] is not None
    assert on_board["STATUSTEXT"].tolist() == [1_700_000_000_007_000_000]


def _texts(batches: list[Batch]) -> list[tuple[str, str]]:
    rows = _flatten(batches)
    return [(r[1][0], r[2][0]) for r in rows.get(e.EVENTS_STATUSTEXT, [])]


def test_chunked_statustext_joins_across_batches() -> None:
    long = "refused: pitch reference 12.5 deg is beyond POS_MAX_PITCH (10 deg), set it first"
    chunks = statustext_messages(long, m.Severity.WARNING, text_id=7)
    assert len(chunks) == 2
    short = statustext_messages("balancing", m.Severity.INFO)
    mapper = EntityMapper()

    def table(msgs: list[Any], t0: int) -> Table:
        fields = {
            "severity": np.array([x.severity for x in msgs]),
            "text": np.array([x.text for x in msgs], dtype=object),
            "id": np.array([x.id for x in msgs]),
            "chunk_seq": np.array([x.chunk_seq for x in msgs]),
        }
        return timed_table(fields, np.arange(len(msgs), dtype=np.int64) + t0, None)

    first = mapper.map("STATUSTEXT", table([chunks[0]], 100))
    assert _texts(first) == []
    second = mapper.map("STATUSTEXT", table([chunks[1], *short], 200))
    assert _texts(second) == [(long, "WARN"), ("balancing", "INFO")]
    times = [r[0] for r in _flatten(second)[e.EVENTS_STATUSTEXT]]
    assert times == [200, 201]  # each text at the time of its last chunk


def test_only_parameter_changes_are_events() -> None:
    mapper = EntityMapper(params={"KF_R": 0.15, "BAL_K1": 110.5})
    names = np.array(["KF_R", "BAL_K1", "KF_R", "POS_KP"], dtype=object)
    values = np.array([0.15, 110.5, 0.2, 60.0])
    table = timed_table(
        {"param_id": names, "param_value": values}, np.arange(4, dtype=np.int64), None
    )
    rows = _flatten(mapper.map("PARAM_VALUE", table))[e.EVENTS_PARAMS]
    # The listing repeats known values; POS_KP is new, not a change; KF_R changed.
    assert [(r[0], r[1][0]) for r in rows] == [(2, "parameter KF_R: 0.15 -> 0.2")]


def test_command_acks_name_the_command_and_the_result() -> None:
    fields = {
        "command": np.array([m.Cmd.GOTO, m.Cmd.PITCH, 44999]),  # the last one unknown
        "result": np.array([m.Result.ACCEPTED, m.Result.DENIED, m.Result.UNSUPPORTED]),
    }
    rows = _flatten(EntityMapper().map("COMMAND_ACK", timed_table(fields, np.arange(3), None)))
    assert [(r[1][0], r[2][0]) for r in rows[e.EVENTS_COMMANDS]] == [
        ("command GOTO: ACCEPTED", "INFO"),
        ("command PITCH: DENIED", "WARN"),
        ("command 44999: UNSUPPORTED", "WARN"),
    ]


def test_the_feed_batches_every_interval_and_times_untimed_messages(
    telemetry: dict[str, dict[str, np.ndarray]],
) -> None:
    state = telemetry["BALANCE_STATE"]
    batches: list[list[tuple[str, Table]]] = []
    feed = RerunFeed(batches.append, interval_s=0.05)
    hello = statustext_messages("hello", m.Severity.INFO)[0]
    feed.on_message(Received(1000.0, PEER, hello))  # before any timed message
    feed.tick(0.0)
    for i in range(21):  # 100 ms of 200 Hz telemetry, received 1 ms after it was sent
        feed.on_message(
            Received(1000.001 + i * 0.005, PEER, message_from_columns(m.BalanceState, state, i))
        )
        feed.tick(i * 0.005)
    feed.on_message(Received(1000.2, PEER, statustext_messages("late", m.Severity.INFO)[0]))
    feed.flush()
    assert len(batches) == 3  # at 50 ms, at 100 ms, and the final flush
    by_name: dict[str, list[Table]] = {}
    for batch in batches:
        for name, table in batch:
            by_name.setdefault(name, []).append(table)
    assert sum(len(t) for t in by_name["BALANCE_STATE"]) == 21 == feed.fed["BALANCE_STATE"]
    early, late = by_name["STATUSTEXT"]
    assert early.robot_ns is None  # nothing to time it by yet: receive time only
    assert early.receive_ns is not None and early.receive_ns.tolist() == [1_000_000_000_000]
    last = 20
    offset = int(state["time_usec"][last]) * 1000 - round((1000.001 + last * 0.005) * 1e9)
    assert late.robot_ns is not None
    assert late.robot_ns.tolist() == [round(1000.2 * 1e9) + offset]
