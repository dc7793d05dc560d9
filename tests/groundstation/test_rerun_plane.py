"""The plane in Rerun: a lockstep ``square`` run's on-board log (with a fence written
beside its mission, as the real-time robot's log holds both) through ``log view
--rerun save=``, as a process, read back with rerun's own reader; and the live feed of a
real-time robot whose mission a ground station downloads. Checked against the square's
closed form (its corners), the contract's placing of the fence, and the track thinned a
second time by a plain loop over the logged poses."""

from __future__ import annotations

import math
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rerun.chunk import RrdReader

from groundstation.rerun import blueprint as bp
from groundstation.rerun import entities as e
from groundstation.rerun.feed import LiveRerun
from groundstation.rerun.mode import RerunMode, SinkKind
from groundstation.rerun.readback import summarize, visual_bounds_2d
from protocol import messages as m
from protocol.client import Connection
from protocol.log import read_log
from protocol.services import MissionItem
from protocol.services.mission_items import (
    MAV_FRAME_LOCAL_NED,
    MAV_MISSION_TYPE_FENCE,
    MAV_MISSION_TYPE_MISSION,
    item_int_message,
)
from sim_robot.onboard_log import open_onboard_log, write_events
from sim_robot.realtime import running_robot
from sim_robot.scenarios import run_scenario, square_path

ENTRY = "from groundstation.cli import main; main.main()"
CIRCLE = m.dialect.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
VERTEX = m.dialect.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
POLYGON = ((-1.0, -1.0), (3.0, -1.0), (3.0, 3.0), (-1.0, 3.0))


def fence_items() -> list[MissionItem]:
    return [
        MissionItem(CIRCLE, MAV_FRAME_LOCAL_NED, param1=3.5),
        *(
            MissionItem(VERTEX, MAV_FRAME_LOCAL_NED, x=round(n * 1e4), y=round(e * 1e4), param1=4)
            for n, e in POLYGON
        ),
    ]


@pytest.fixture(scope="module")
def square_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    run = run_scenario("square", seed=0)
    path = tmp_path_factory.mktemp("plane") / "square.mcap"
    with open_onboard_log(path, run.params, {"scenario": "square", "mode": "lockstep"}) as log:
        log.write_columns(run.telemetry)
        write_events(log, run.events)
        start_ns = run.mission[0][0] * 1000
        for seq, item in enumerate(fence_items()):
            log.write(item_int_message(item, seq, MAV_MISSION_TYPE_FENCE, 0, 0), start_ns)
        for time_usec, msg in run.mission:
            log.write(msg, time_usec * 1000)
    return path


@pytest.fixture(scope="module")
def square_rrd(square_log: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    rrd = tmp_path_factory.mktemp("plane-rrd") / "square.rrd"
    result = subprocess.run(
        [sys.executable, "-c", ENTRY, "log", "view", str(square_log), "--rerun", f"save={rrd}"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    return rrd


def rows_of(rrd: Path, entity: str) -> list[dict[str, Any]]:
    """Every row of ``entity`` in the file (static ones too), as rerun's reader gives
    them: column name -> value."""
    out = []
    for chunk in RrdReader(rrd).stream().to_chunks():
        if chunk.entity_path != entity:
            continue
        batch = chunk.to_record_batch()
        names = batch.schema.names
        for k in range(batch.num_rows):
            out.append({n: batch.column(n)[k].as_py() for n in names})
    return out


def only(rrd: Path, entity: str, column: str) -> Any:
    rows = [r for r in rows_of(rrd, entity) if r.get(column) is not None]
    assert len(rows) == 1, (entity, len(rows))
    return rows[0][column]


def test_the_mission_s_path_and_points_in_3d_and_from_above(square_rrd: Path) -> None:
    got = summarize(square_rrd)
    assert {e.WORLD_PATH, e.WORLD_POINTS, e.PLANE_PATH, e.PLANE_POINTS} <= got.static
    corners = [(0.0, 0.0), *square_path(2.0)]
    (strip,) = only(square_rrd, e.WORLD_PATH, "LineStrips3D:strips")
    # The world: x north, y west, just above the floor.
    np.testing.assert_allclose(strip, [(n, -ea, 0.01) for n, ea in corners], atol=1e-6)
    (strip2,) = only(square_rrd, e.PLANE_PATH, "LineStrips2D:strips")
    # From above: x east, y south (north up).
    np.testing.assert_allclose(strip2, [(ea, -n) for n, ea in corners], atol=1e-6)
    labels = only(square_rrd, e.PLANE_POINTS, "Points2D:labels")
    assert labels == ["0", "1", "2", "3"]
    np.testing.assert_allclose(
        only(square_rrd, e.PLANE_POINTS, "Points2D:positions"),
        [(ea, -n) for n, ea in square_path(2.0)],
        atol=1e-6,
    )


def test_the_fence_s_circle_and_polygon(square_rrd: Path) -> None:
    circle, polygon = only(square_rrd, e.PLANE_FENCE, "LineStrips2D:strips")
    radius = np.hypot(*np.asarray(circle).T)
    np.testing.assert_allclose(radius, 3.5, rtol=1e-6)
    assert len(circle) > 36
    np.testing.assert_allclose(polygon, [(ea, -n) for n, ea in (*POLYGON, POLYGON[0])], atol=1e-6)
    world = only(square_rrd, e.WORLD_FENCE, "LineStrips3D:strips")
    np.testing.assert_allclose(
        np.asarray(world[1])[:, :2], [(n, -ea) for n, ea in (*POLYGON, POLYGON[0])], atol=1e-6
    )


def test_the_view_from_above_frames_the_fence_the_path_and_the_track(
    square_rrd: Path, square_log: Path
) -> None:
    # Left to itself Rerun frames the view on the robot's marker, the first thing it shows.
    [(x, y)] = visual_bounds_2d(square_rrd)
    state = read_log(square_log, ["BALANCE_STATE"]).tables["BALANCE_STATE"].columns
    # What must show, from above (x east, y south): the 3.5 m circle about the start, the
    # polygon, the square's corners and every logged pose.
    east = np.concatenate([[-3.5, 3.5], [p[1] for p in POLYGON], state["east"]])
    south = -np.concatenate([[-3.5, 3.5], [p[0] for p in POLYGON], state["north"]])
    assert x[0] < east.min() and east.max() < x[1], x
    assert y[0] < south.min() and south.max() < y[1], y
    # framed on them: a margin, not the whole floor
    assert x[1] - x[0] < 2 * (east.max() - east.min()) and x[1] - x[0] == pytest.approx(
        y[1] - y[0]
    )


def test_the_track_is_the_logged_poses_a_centimetre_apart(
    square_log: Path, square_rrd: Path
) -> None:
    state = read_log(square_log).tables["BALANCE_STATE"]
    north = np.asarray(state.columns["north"], dtype=np.float64)
    east = np.asarray(state.columns["east"], dtype=np.float64)
    t_ns = np.asarray(state.columns["time_usec"], dtype=np.int64) * 1000
    kept, last = [], None
    for k in range(len(north)):  # a second thinning: a plain loop
        if last is None or math.hypot(north[k] - last[0], east[k] - last[1]) >= 0.01:
            kept.append(k)
            last = (north[k], east[k])
    rows = [r for r in rows_of(square_rrd, e.PLANE_TRACK) if r.get("Points2D:positions")]
    assert len(rows) == len(kept) > 600  # 8 m of square, a point each 1-1.25 cm at 200 Hz
    times = np.array([r["robot_time"] for r in rows], dtype="timedelta64[ns]").astype(np.int64)
    order = np.argsort(times)
    np.testing.assert_array_equal(times[order], t_ns[kept])
    positions = np.array([r["Points2D:positions"][0] for r in rows])[order]
    np.testing.assert_allclose(positions, np.stack([east[kept], -north[kept]], 1), atol=1e-9)
    got = summarize(square_rrd)
    assert got.rows[e.WORLD_TRACK] == len(kept)
    # The robot from above: a pose at every state, on the robot's time.
    assert got.rows[e.PLANE_ROBOT] == len(north)
    assert f"{e.PLANE_ROBOT}/marker" in got.static
    assert ("2D", bp.PLANE_VIEW) in got.views and {n for _, n in got.views} == set(bp.ALL_VIEWS)


def test_live_the_mission_a_ground_station_downloads_is_drawn(tmp_path: Path) -> None:
    rrd = tmp_path / "live.rrd"
    square = [
        MissionItem(m.dialect.MAV_CMD_NAV_WAYPOINT, MAV_FRAME_LOCAL_NED, x=x, y=y)
        for x, y in ((10000, 0), (10000, 10000), (0, 0))
    ]
    with running_robot(seed=0) as (_server, url), Connection(url) as gcs:
        gcs.wait_heartbeat(10)
        gcs.mission_upload(square)
        sub = gcs.subscribe()
        live = LiveRerun(RerunMode(SinkKind.SAVE, path=rrd), fallback=rrd, recording_name="t")
        live.follow(sub)
        try:
            assert live.wait_open(10) is not None
            items, _ = gcs.mission_download(MAV_MISSION_TYPE_MISSION)
            assert items == square
            time.sleep(0.5)  # two batches of the feed
        finally:
            live.close()
    (strip,) = only(rrd, e.PLANE_PATH, "LineStrips2D:strips")
    np.testing.assert_allclose(strip, [(0, 0), (0, -1), (1, -1), (0, 0)], atol=1e-6)
