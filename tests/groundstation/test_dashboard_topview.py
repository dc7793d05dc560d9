"""The dashboard's view from above, as pure functions: each drawn dot checked against the
closed form of what it draws (a point on a circle lies at its radius, a leg's dots on
the segment between its points, within half a dot), the robot where its pose is, and
the plane model's trail fed real BALANCE_STATE messages."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from groundstation.dashboard.plane import Plan, PlaneTrack, PlaneView, Pose
from groundstation.dashboard.topview import LEGS, ROBOT, TRAIL, Frame, circle, draw
from groundstation.plan_ids import PlanIds
from protocol import messages as m
from protocol.robot.mission import Circle, Fence, Polygon, Waypoint
from sim_robot.path_figures import segment_distance

SQUARE = ((2.0, 0.0), (2.0, 2.0), (0.0, 2.0), (0.0, 0.0))


def view(pose: Pose | None = None, trail: tuple[list[float], list[float]] = ([], [])) -> PlaneView:
    fence = Fence(
        circles=(Circle(0, 0.0, 0.0, 3.0),),
        polygons=(Polygon(1, ((-1.0, -1.0), (3.0, -1.0), (3.0, 3.0), (-1.0, 3.0))),),
    )
    waypoints = tuple(Waypoint(k + 1, n, e) for k, (n, e) in enumerate(SQUARE))
    return PlaneView(
        Plan(waypoints, fence, 5),
        2,
        5,
        PlanIds(5),
        pose,
        np.asarray(trail[0], dtype=np.float64),
        np.asarray(trail[1], dtype=np.float64),
    )


def dot_centres(frame: Frame, rows: np.ndarray, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return frame.north_top_m - rows * frame.m_per_dot, frame.east_left_m + cols * frame.m_per_dot


def test_the_frame_holds_everything_at_one_scale_north_up() -> None:
    d = draw(view(Pose(2.0, 1.0, -math.pi / 2)), 60, 16)
    f = d.frame
    assert (f.rows, f.cols) == (64, 120)
    # The whole fence is inside, with its round-number room: north 3 .. -3, east -3 .. 3.
    top, left = f.north_top_m, f.east_left_m
    bottom, right = top - (f.rows - 1) * f.m_per_dot, left + (f.cols - 1) * f.m_per_dot
    assert top >= 3.0 and bottom <= -3.0 and left <= -3.0 and right >= 3.0
    # One scale: the frame is as many metres per dot across as down.
    assert (top - bottom) / (f.rows - 1) == pytest.approx((right - left) / (f.cols - 1))


def test_the_fence_circle_s_dots_lie_on_it() -> None:
    d = draw(view(), 60, 16)
    mask = np.zeros((d.frame.rows, d.frame.cols), dtype=np.bool_)
    circle(mask, d.frame, 0.0, 0.0, 3.0)
    rows, cols = np.nonzero(mask)
    north, east = dot_centres(d.frame, rows, cols)
    err = np.abs(np.hypot(north, east) - 3.0)
    assert err.max() <= d.frame.m_per_dot * math.sqrt(0.5) + 1e-9
    # And round it all: every eighth of a turn has its dots.
    angles = np.arctan2(east, north)
    counts = np.histogram(angles, bins=8, range=(-math.pi, math.pi))[0]
    assert counts.min() > 0


def test_each_cell_of_the_legs_lies_on_the_path() -> None:
    """Every cell the legs own holds a dot of the square's path (from the start, through
    its points): its cell's centre within a cell's half-diagonal of the path."""
    d = draw(view(), 60, 16)
    f = d.frame
    owned = np.argwhere(d.owner == LEGS)
    assert len(owned) > 10
    cell_n = f.north_top_m - (owned[:, 0] * 4 + 1.5) * f.m_per_dot
    cell_e = f.east_left_m + (owned[:, 1] * 2 + 0.5) * f.m_per_dot
    points = [(0.0, 0.0), *SQUARE]
    near = np.min(
        [segment_distance(cell_n, cell_e, a, b) for a, b in itertools.pairwise(points)],
        axis=0,
    )
    assert near.max() <= f.m_per_dot * math.hypot(2, 1.5) + 1e-9


def test_the_robot_is_drawn_where_its_pose_is_with_the_points_numbered() -> None:
    pose = Pose(2.0, 1.0, -math.pi / 2)  # facing east, half way along the second leg
    d = draw(view(pose, ([0.0, 1.0, 2.0, 2.0], [0.0, 0.0, 0.0, 1.0])), 60, 16)
    f = d.frame
    row, col = f.dots(np.array([pose.north_m]), np.array([pose.east_m]))
    cell = (int(np.rint(row[0])) // 4, int(np.rint(col[0])) // 2)
    assert d.owner[cell] == ROBOT
    # The heading tick goes east of it (a cell right of the robot's is the robot's too).
    assert d.owner[cell[0], cell[1] + 1] == ROBOT
    # The trail between the start and the first point, where no leg is drawn over it.
    assert (d.owner == TRAIL).any()
    # Each point's item number beside it; the current (2) marked; no number for home.
    for k, (n, e) in enumerate(SQUARE):
        r, c = f.dots(np.array([n]), np.array([e]))
        where = (int(np.rint(r[0])) // 4, int(np.rint(c[0])) // 2 + 1)
        assert d.labels[where] == (str(k + 1), k + 1 == 2)


def test_the_track_keeps_a_point_a_centimetre_and_starts_again_after_a_restart() -> None:
    track = PlaneTrack()

    def state(t_s: float, north: float, east: float, yaw: float = 0.0) -> m.Message:
        msg = m.BalanceState(*([0] * len(m.BalanceState.fieldnames)))
        msg.time_usec, msg.north, msg.east, msg.yaw = round(t_s * 1e6), north, east, yaw
        return msg

    for k in range(101):  # 1 m north in 1 mm steps: a point a centimetre
        track.feed(state(1.0 + k * 0.005, k * 0.001, 0.0))
    v = track.view()
    steps = np.diff(v.trail_north_m)
    assert v.trail_north_m[0] == 0.0 and len(steps) >= 9
    assert steps.min() >= 0.01 - 1e-12 and steps.max() < 0.0111  # the first mm beyond
    assert v.pose == Pose(pytest.approx(0.1), 0.0, 0.0)  # type: ignore[arg-type]
    track.feed(m.MissionCurrent(3, 5, 2, 1))
    assert (track.view().current, track.view().mission_items) == (3, 5)
    assert track.view().robot_ids == PlanIds(5) == Plan(items=5).ids  # no ids: the count
    track.feed(m.MissionCurrent(3, 5, 2, 1, 0xDEADBEEF, 7))
    assert track.view().robot_ids == PlanIds(5, 0xDEADBEEF, 7) != Plan(items=5, fence_id=7).ids
    track.feed(state(0.1, 0.0, 0.0))  # the robot's clock went back: it restarted
    assert len(track.view().trail_north_m) == 1
