"""The speed-aware position loop's design, checked against closed forms.

The torque-free point comes from the model's own terms (sim_robot.model.model_terms);
the derived gains and limits from the motor figures of design notes section 3; the
linearised loops (a second model, written here from the equations of design notes
sections 1 and 2) show why the cascade on the axle cycles on a taller body and the
loop on the torque-free point does not.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from protocol.params import from_values
from sim_robot.layout import pack_params
from sim_robot.model import model_terms
from sim_robot.motors import motor_figures
from sim_robot.params import RobotParams
from sim_robot.position_design import position_design

TABLE_III = (0.5, 7.0, 0.07, 0.3, 9.8)  # M_w, M_b, R, L, g


def test_the_point_at_height_c_is_not_moved_by_the_torque() -> None:
    d = position_design(RobotParams())
    c, k_g = d.point_height_m, d.lean_accel_m_s2
    f1, _, g1, f3, _, g2 = model_terms(0.0, 0.0, *TABLE_III)
    # y'' = x'' + c th'' = (f3 + c f1) + (g2 + c g1) C: no C at upright ...
    assert g2 + c * g1 == pytest.approx(0.0, abs=1e-12)
    # ... and the lean alone accelerates it, k_g per radian.
    th = 1e-6
    f1, _, _, f3, _, _ = model_terms(th, 0.0, *TABLE_III)
    assert (f3 + c * f1) / th == pytest.approx(k_g, rel=1e-9)
    assert c == pytest.approx(0.3662, abs=1e-4) and k_g == pytest.approx(7.636, abs=1e-3)
    assert d.zero_rad_s == pytest.approx(math.sqrt(k_g / c))


def test_derived_defaults_come_from_the_motors_the_model_and_the_lean_limit() -> None:
    p = RobotParams()
    d = position_design(p)
    top = motor_figures(p)["top_speed_m_s"]
    assert d.top_speed_m_s == pytest.approx(top) and top == pytest.approx(1.32, abs=0.005)
    assert d.speed_limit_m_s == pytest.approx(0.65 * top)
    # 70 % of the peak current still available at the speed limit.
    emf_current = (p.mot_vsup_v - p.mot_kt * p.mot_gear * d.speed_limit_m_s / p.mdl_r_m)
    assert emf_current / p.mot_ra_ohm / p.mot_imax_a == pytest.approx(0.70, abs=0.01)
    th_max = math.radians(p.pos_max_pitch_deg)
    assert d.speed_kp_rad_s_m == pytest.approx(th_max / d.speed_limit_m_s)
    assert math.degrees(d.speed_kp_rad_s_m) == pytest.approx(11.67, abs=0.005)
    assert d.position_kp_1_s == pytest.approx(0.5 * d.lean_accel_m_s2 * d.speed_kp_rad_s_m)
    # The linear position loop: s^2 + k_g Kv s + k_g Kv Kx, damping ratio 1/sqrt(2).
    w_v = d.lean_accel_m_s2 * d.speed_kp_rad_s_m
    assert w_v / (2.0 * math.sqrt(w_v * d.position_kp_1_s)) == pytest.approx(1 / math.sqrt(2))
    assert d.brake_m_s2 == pytest.approx(0.5 * d.lean_accel_m_s2 * th_max)
    assert d.reference_tc_s == pytest.approx(1.5 / d.zero_rad_s)
    assert d.reference_tc_s == pytest.approx(0.33, abs=0.005)
    # The pitch loop's slower pole (design notes section 2: -21.4).
    assert d.pitch_rate_rad_s == pytest.approx(21.4, abs=0.05)
    assert d.observer_tc_s == pytest.approx(1.0 / d.zero_rad_s)
    # The loops are more than a decade apart.
    assert d.pitch_rate_rad_s > 10.0 * d.lean_accel_m_s2 * d.speed_kp_rad_s_m
    assert d.shrink_from_m_s == pytest.approx(0.6 * d.speed_limit_m_s)


def test_a_set_parameter_replaces_the_derived_value_and_the_design_follows_the_robot() -> None:
    set_ = from_values(
        RobotParams,
        {"POS_SPD_KP": 20.0, "POS_X_KP": 1.5, "POS_BRAKE": 0.4, "POS_REF_TC": 0.5},
    )
    d = position_design(set_)
    assert d.speed_kp_rad_s_m == pytest.approx(math.radians(20.0))
    assert (d.position_kp_1_s, d.brake_m_s2, d.reference_tc_s) == (1.5, 0.4, 0.5)
    # Half the supply: half the speed limit, twice the derived speed gain.
    half = position_design(from_values(RobotParams, {"MOT_VSUP": 12.0}))
    base = position_design(RobotParams())
    assert half.speed_limit_m_s == pytest.approx(0.5 * base.speed_limit_m_s)
    assert half.speed_kp_rad_s_m == pytest.approx(2.0 * base.speed_kp_rad_s_m)
    tall = position_design(from_values(RobotParams, {"MDL_L": 0.36}))
    assert tall.point_height_m > base.point_height_m
    rec = pack_params(RobotParams())[0]
    assert rec["pos_c"] == base.point_height_m and rec["pos_vmax"] == base.speed_limit_m_s


# ------------------------------------------------------------------ linearised loops
def _closed_loop(sim_l: float, axle: bool, *, sim_mb: float = 7.0) -> np.ndarray:
    """Eigenvalues of the linearised loop: a plant with body mass ``sim_mb`` and height
    ``sim_l``, the pitch law on the default model, and the cascade on the axle (POS_MODE
    1, Table IV gains) or the speed-aware loop on the torque-free point (no limits
    reached, continuous time). States (th, th', x, x', z1)."""
    mw, _, r, _, g = TABLE_III

    def lin(mb: float, lc: float) -> tuple[float, float, float, float]:
        den = mb + 12.0 * mw
        m3 = mb + 3.0 * mw
        a = 3.0 * g * m3 / (lc * den)
        b = -3.0 * (mb * lc + m3 * r) / (mb * lc * lc * r * den)
        return a, b, -3.0 * mb * g / den, (4.0 * lc + 3.0 * r) / (lc * r * den)

    a, b, a3, b3 = lin(sim_mb, sim_l)
    am, bm, _, _ = lin(7.0, 0.3)
    p = RobotParams()
    k1, k2, c1 = p.bal_k1, p.bal_k2, p.bal_c1
    if axle:
        ref = np.array([0.0, 0.0, -math.radians(p.pos_kp), -math.radians(p.pos_kd), 0.0])
    else:
        d = position_design(p)
        c, kv, kx = d.point_height_m, d.speed_kp_rad_s_m, d.position_kp_1_s
        # th_ref = Kv (Kx (0 - y) - y'), y = x + c th
        ref = kv * np.array([-kx * c, -c, -kx, -1.0, 0.0])
    unit = np.eye(5)
    e1 = ref - unit[0]
    e2 = k1 * e1 + c1 * unit[4] - unit[1]
    torque = ((1 + c1 - k1 * k1) * e1 + (k1 + k2) * e2 - k1 * c1 * unit[4] - am * unit[0]) / bm
    m = np.zeros((5, 5))
    m[0, 1] = m[2, 3] = 1.0
    m[1] = a * unit[0] + b * torque
    m[3] = a3 * unit[0] + b3 * torque
    m[4] = e1
    return np.linalg.eigvals(m)


def test_the_cascade_on_the_axle_loses_stability_on_a_body_taller_than_0_34_m() -> None:
    # The oscillation the issue saw at 3-5 Hz on SIM_L 0.36 (saturation lowers it).
    assert np.max(_closed_loop(0.33, axle=True).real) < 0.0
    unstable = _closed_loop(0.36, axle=True)
    worst = unstable[np.argmax(unstable.real)]
    assert worst.real > 0.0 and 25.0 < abs(worst.imag) < 45.0


@pytest.mark.parametrize("sim_mb", [4.9, 7.0, 9.1])
@pytest.mark.parametrize("sim_l", [0.15, 0.24, 0.3, 0.36, 0.45])
def test_the_loop_on_the_torque_free_point_stays_stable_and_damped(
    sim_l: float, sim_mb: float
) -> None:
    ev = _closed_loop(sim_l, axle=False, sim_mb=sim_mb)
    assert np.max(ev.real) < 0.0
    # The position mode (the pair near 1 rad/s) stays well damped (designed for 0.71).
    slow = ev[(np.abs(ev) < 5.0) & (np.abs(ev.imag) > 1e-9)]
    assert slow.size == 2
    zeta = -slow.real / np.abs(slow)
    assert np.all((zeta > 0.55) & (zeta < 0.85)), zeta
