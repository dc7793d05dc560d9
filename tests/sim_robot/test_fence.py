"""The fence kept in the tick: the room along a heading against a second computation
(a march along the ray on the clearance), the stopping distance against its closed
form, and seeded lockstep runs towards a 3 m fence with bounds on the plant's truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from protocol.params import from_values
from protocol.robot.mission import Circle, Fence, Polygon
from sim_robot.fence import fence_clearance, fence_room, stopping_distance, store_fence
from sim_robot.fence_trials import KINDS, FenceTrial, fence_trial, trial_params
from sim_robot.layout import new_state
from sim_robot.lockstep import Robot
from sim_robot.modes import event_text
from sim_robot.params import RobotParams

#: How far beyond the fence the truth may go in these runs (m): none.
TOLERANCE_M = 0.0
RADIUS_M = 3.0
MARGIN_M = RobotParams().fence_margin_m

# A square with a notch: not convex, so a straight line between two points inside it
# may leave it.
NOTCHED = Polygon(
    0, ((-2.0, -2.0), (-2.0, 2.0), (2.0, 2.0), (2.0, 0.5), (0.5, 0.0), (2.0, -0.5), (2.0, -2.0))
)


def _record(fence: Fence) -> np.void:
    st = new_state(RobotParams(), 0.0, 0.0)
    store_fence(st[0], fence)
    return st[0]


def _marched(s: np.void, margin: float, pn: float, pe: float, un: float, ue: float) -> float:
    """The room by marching along the ray in millimetres until the clearance is spent."""
    step = 1e-3
    t = 0.0
    while t < 20.0:
        clear, _ = fence_clearance(s, margin, pn + (t + step) * un, pe + (t + step) * ue)
        if clear < 0.0:
            return t
        t += step
    return math.inf


@pytest.mark.parametrize(
    "fence",
    [
        Fence((Circle(0, 0.0, 0.0, 3.0),)),
        Fence((Circle(0, 0.5, -0.3, 2.0),)),
        Fence((), (NOTCHED,)),
        Fence((Circle(0, 0.0, 0.0, 2.5),), (NOTCHED,)),
    ],
)
def test_the_room_along_a_heading_is_where_the_clearance_runs_out(fence: Fence) -> None:
    s = _record(fence)
    rng = np.random.default_rng(3)
    for _ in range(40):
        pn, pe = rng.uniform(-1.2, 1.2, 2)
        if fence_clearance(s, MARGIN_M, pn, pe)[0] <= 0.0:
            continue
        yaw = rng.uniform(-math.pi, math.pi)
        un, ue = math.cos(yaw), -math.sin(yaw)
        room = fence_room(s, MARGIN_M, pn, pe, un, ue)
        assert room == pytest.approx(_marched(s, MARGIN_M, pn, pe, un, ue), abs=2e-3)


def test_a_circle_gives_its_radius_less_the_margin_from_its_centre() -> None:
    s = _record(Fence((Circle(0, 0.0, 0.0, RADIUS_M),)))
    for yaw in np.linspace(-math.pi, math.pi, 9):
        room = fence_room(s, MARGIN_M, 0.0, 0.0, math.cos(yaw), -math.sin(yaw))
        assert room == pytest.approx(RADIUS_M - MARGIN_M, abs=1e-12)


def test_within_the_margin_only_inwards_and_outside_only_back() -> None:
    s = _record(Fence((Circle(0, 0.0, 0.0, RADIUS_M),)))
    at = RADIUS_M - 0.5 * MARGIN_M
    assert fence_room(s, MARGIN_M, at, 0.0, 1.0, 0.0) == 0.0
    # Heading in: across to the far side of the margin's circle.
    far = at + RADIUS_M - MARGIN_M
    assert fence_room(s, MARGIN_M, at, 0.0, -1.0, 0.0) == pytest.approx(far, abs=1e-9)
    clear, out = fence_clearance(s, MARGIN_M, RADIUS_M + 0.1, 0.0)
    assert out and clear == pytest.approx(-0.1 - MARGIN_M)
    poly = _record(Fence((), (NOTCHED,)))
    # Outside the polygon, beyond its north side: back south only.
    assert fence_room(poly, MARGIN_M, 2.2, -1.0, 1.0, 0.0) == 0.0
    assert fence_room(poly, MARGIN_M, 2.2, -1.0, -1.0, 0.0) == math.inf


def test_the_stopping_distance_is_the_lead_and_the_braking() -> None:
    p = RobotParams()
    a = min(p.drv_accel_m_s2, 0.5 * 7.64 * math.radians(p.pos_max_pitch_deg))
    for v in (0.2, 0.5, 0.8):
        # The reference's lead (POS_REF_TC, 1.5 / omega_z = 0.33 s) and v^2 / 2a.
        assert stopping_distance(p, v) == pytest.approx(v * 0.328 + v * v / (2 * a), rel=0.01)
    additive = from_values(RobotParams, {"POS_MODE": 0})
    assert stopping_distance(additive, 0.5) == pytest.approx(0.25 / (2 * p.drv_accel_m_s2))


def test_an_event_fits_one_statustext() -> None:
    for code in range(13, 17):
        _, text = event_text(code, -12.345, -12.345)
        assert text.startswith("fence: ") and len(text) <= 50, text


# ---------------------------------------------------------------- seeded lockstep runs
SEEDS = range(8)


@pytest.fixture(scope="module")
def trials() -> list[FenceTrial]:
    return [fence_trial(seed, radius_m=RADIUS_M, kind=KINDS[seed % len(KINDS)]) for seed in SEEDS]


def test_seeded_runs_towards_the_fence_stay_inside_it(trials: list[FenceTrial]) -> None:
    """Each kind of motion, at random bearings and speeds up to DRV_SPEED_MAX: the truth
    never beyond the fence (+ TOLERANCE_M), the robot stopped at its edge (within 5 cm
    of the margin's line, so the bound is not met by staying away), and standing."""
    assert {t.kind for t in trials} == set(KINDS)
    for t in trials:
        assert t.max_radius_m <= RADIUS_M + TOLERANCE_M, t
        assert not t.fell, t
        if t.fence_events:
            assert t.max_radius_m > RADIUS_M - MARGIN_M - 0.05, t
            assert t.final_radius_m <= RADIUS_M - MARGIN_M + 0.05, t
        else:
            assert t.kind == "sticks", t  # a turning stick may circle inside


def test_return_to_start_as_the_breach_action() -> None:
    t = fence_trial(4, radius_m=RADIUS_M, kind="drive", action=2, tail_s=25.0)
    assert t.fence_events == 1
    assert t.max_radius_m <= RADIUS_M + TOLERANCE_M
    assert t.max_radius_m > RADIUS_M - MARGIN_M - 0.05
    assert t.final_radius_m < 0.1


def test_a_drive_along_a_notched_polygon_stops_at_the_notch() -> None:
    """North-east of the start the notch's side is 0.5 m away: the drive stops the margin
    short of it, not at the polygon's outer side 2 m north."""
    params = trial_params(0.5, 1)
    robot = Robot(params, 1, start="balance")
    robot.advance(round(params.kf_hold_s * params.loop_rate_hz) + 1)
    robot.set_fence(Fence((), (NOTCHED,)))
    robot.drive(0.5)
    tel = robot.run(12 * params.loop_rate_hz)
    north = tel["BALANCE_TRUTH"]["north"]
    # The notch's apex at (0.5, 0): the robot comes no nearer than the margin, less its
    # overshoot.
    assert north.max() <= 0.5 - MARGIN_M + 0.03
    assert north.max() > 0.5 - MARGIN_M - 0.05
    assert any(text.startswith("fence: edge at") for _, text in robot.pop_events())


def test_pitch_mode_brakes_before_the_fence() -> None:
    """PITCH has no position reference: the robot brakes once its stopping distance is
    the room it has left."""
    params = trial_params(0.5, 1)
    robot = Robot(params, 2, start="balance")
    robot.advance(round(params.kf_hold_s * params.loop_rate_hz) + 1)
    robot.set_fence(Fence((Circle(0, 0.0, 0.0, RADIUS_M),)))
    robot.pitch(1.5)
    tel = robot.run(15 * params.loop_rate_hz)
    truth = tel["BALANCE_TRUTH"]
    assert np.hypot(truth["north"], truth["east"]).max() <= RADIUS_M + TOLERANCE_M
    assert robot.mode.name == "BALANCE"


def test_a_robot_pushed_out_of_the_fence_comes_back() -> None:
    """Found outside (a push): the event, then the hold brings it back inside."""
    params = trial_params(0.5, 1)
    robot = Robot(params, 3, start="balance")
    robot.advance(round(params.kf_hold_s * params.loop_rate_hz) + 1)
    robot.set_fence(Fence((Circle(0, 0.0, 0.0, 0.5),)))
    robot.push(30.0, 0.3)
    tel = robot.run(10 * params.loop_rate_hz)
    truth = tel["BALANCE_TRUTH"]
    radius = np.hypot(truth["north"], truth["east"])
    assert radius.max() > 0.5  # the push took it out
    assert radius[-1] < 0.5
    assert any(text.startswith("fence: outside at") for _, text in robot.pop_events())


def test_a_step_goto_beyond_the_fence_is_cut_at_its_edge() -> None:
    """The paper's step of the reference, 5 m out through a 1.5 m fence: the reference
    is put back at the edge, and the loop's own braking stops the robot inside."""
    params = trial_params(0.5, 1)
    robot = Robot(params, 3, start="balance")
    robot.advance(round(params.kf_hold_s * params.loop_rate_hz) + 1)
    robot.set_fence(Fence((Circle(0, 0.0, 0.0, 1.5),)))
    assert robot.goto(5.0, step=True)[0]
    tel = robot.run(10 * params.loop_rate_hz)
    truth = tel["BALANCE_TRUTH"]
    assert np.hypot(truth["north"], truth["east"]).max() <= 1.5 - MARGIN_M + 0.1
    assert tel["BALANCE_STATE"]["x_ref"].max() <= 1.5 - MARGIN_M + 0.01
    assert any(text.startswith("fence: edge at") for _, text in robot.pop_events())


def test_a_fence_set_short_of_a_fast_drive_is_kept_by_the_loops_braking() -> None:
    """Set while the robot drives at 0.8 m/s with 0.3 m to the edge, a third of its
    stopping distance: the reference is put back at the edge, the speed-aware loop
    brakes as hard as it plans to, and the truth stays inside the fence."""
    params = trial_params(0.8, 1)
    robot = Robot(params, 3, start="balance")
    robot.advance(round(params.kf_hold_s * params.loop_rate_hz) + 1)
    robot.drive(0.8)
    robot.advance(4 * params.loop_rate_hz)
    state = robot.state()
    assert stopping_distance(params, state["v_h"]) > 0.8
    radius = state["pn_h"] + 0.3 + MARGIN_M
    robot.set_fence(Fence((Circle(0, 0.0, 0.0, radius),)))
    tel = robot.run(8 * params.loop_rate_hz)
    truth = tel["BALANCE_TRUTH"]
    assert np.hypot(truth["north"], truth["east"]).max() <= radius + TOLERANCE_M
    assert robot.mode.name == "BALANCE"


@pytest.mark.parametrize(
    "fence",
    [
        Fence((Circle(0, 0.5, -0.3, 2.0),)),
        Fence((), (NOTCHED,)),
        Fence((Circle(0, 0.0, 0.0, 2.5),), (NOTCHED,)),
    ],
)
def test_upload_refuses_exactly_the_points_the_tick_s_edge_keeps_the_robot_from(
    fence: Fence,
) -> None:
    """A waypoint is taken at upload when the tick's clearance (``fence_clearance``, a
    second implementation of the margin's edge) is not negative there, and refused with
    its item and FENCE_MARGIN when the point is inside the fence but within the margin:
    seeded points over the fence, many in the margin's band."""
    from protocol.robot.mission import NAV_WAYPOINT, Origin, plan_of
    from protocol.services import MissionItem, MissionRefused
    from protocol.services.mission_items import MAV_FRAME_LOCAL_NED

    s = _record(fence)
    rng = np.random.default_rng(7)
    refused_in_band = 0
    for pn, pe in rng.uniform(-2.6, 2.6, size=(400, 2)):
        item = MissionItem(NAV_WAYPOINT, MAV_FRAME_LOCAL_NED, x=round(pn * 1e4), y=round(pe * 1e4))
        n, e = item.x / 1e4, item.y / 1e4
        clear, out = fence_clearance(s, MARGIN_M, n, e)
        try:
            plan_of([item], Origin(), fence=fence, margin_m=MARGIN_M)
        except MissionRefused as exc:
            assert clear < 1e-9, (n, e, clear)
            if not out:
                assert exc.reason.startswith("item 0: ") and "within FENCE_MARGIN 0.3 m" in (
                    exc.reason
                )
                refused_in_band += 1
        else:
            assert clear >= -1e-9, (n, e, clear)
    assert refused_in_band > 20
