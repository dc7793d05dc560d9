"""Reference shaping, as a property over random targets and limits (Hypothesis).

Checked against the closed-form bounds the shaper promises: speed within the commanded
limit, acceleration within DRV_ACCEL, landing exactly on the target, never beyond it.
"""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from protocol.params import from_values
from sim_robot.layout import REF_POSITION, REF_VELOCITY, new_state, pack_params
from sim_robot.modes import shape_position, shape_yaw
from sim_robot.params import RobotParams


@settings(max_examples=40, deadline=None)
@given(
    distance=st.floats(-2.0, 2.0),
    vmax=st.floats(0.1, 1.0),
    accel=st.floats(0.2, 2.0),
    v0_share=st.floats(-1.0, 1.0),
)
def test_position_reference_lands_on_target_within_its_limits(
    distance: float, vmax: float, accel: float, v0_share: float
) -> None:
    params = from_values(RobotParams, {"DRV_ACCEL": accel, "DRV_SPEED_MAX": 1.0})
    p = pack_params(params)[0]
    state = new_state(params, 0.0, 0.0)
    s = state[0]
    s["ref_kind"] = REF_POSITION
    s["ref_x_tgt"] = distance
    s["ref_vmax"] = vmax
    s["v_ref"] = v0_share * vmax  # already moving, either way
    dt = p["dt"]
    limit = max(vmax, abs(s["v_ref"]))
    v_prev = float(s["v_ref"])
    overshoot_room = v_prev**2 / (2 * accel) + accel * dt * dt  # braking from v0 if it points away
    arrived = False
    for _ in range(int((4.0 / vmax + 4.0 * vmax / accel + 2.0) / dt)):
        arrived = shape_position(s, p)
        v = float(s["v_ref"])
        assert abs(v) <= limit + 1e-12
        if not arrived:
            assert abs(v - v_prev) <= accel * dt * (1 + 1e-9)
            assert abs(float(s["x_ref"])) <= abs(distance) + overshoot_room + 1e-9
        v_prev = v
        if arrived:
            break
    assert arrived
    assert float(s["x_ref"]) == distance and float(s["v_ref"]) == 0.0
    assert int(s["ref_kind"]) == REF_VELOCITY


@settings(max_examples=30, deadline=None)
@given(angle=st.floats(-360.0, 360.0), rate=st.floats(5.0, 180.0))
def test_yaw_reference_turns_by_the_angle_at_the_rate(angle: float, rate: float) -> None:
    params = RobotParams()
    p = pack_params(params)[0]
    state = new_state(params, 0.0, 0.0)
    s = state[0]
    s["yaw_kind"] = 1  # YAW_ANGLE
    s["yaw_tgt"] = math.radians(angle)
    s["yaw_rmax"] = math.radians(rate)
    ticks = 0
    while not shape_yaw(s, p):
        ticks += 1
        assert abs(float(s["yaw_v"])) == math.radians(rate)
    assert float(s["yaw_ref"]) == math.radians(angle) and float(s["yaw_v"]) == 0.0
    assert abs(ticks * p["dt"] - abs(angle) / rate) <= p["dt"] + 1e-12
