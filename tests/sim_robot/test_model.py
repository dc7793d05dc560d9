"""The plant model and its integrator.

Checked against the test values of design notes section 1 (closed form), a numerical
Jacobian against the closed-form linearisation, and invariants of the unforced motion
(energy and the horizontal momentum, conserved by the exact solution).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from protocol.params import from_values
from sim_robot.layout import new_state, pack_params
from sim_robot.model import advance_plant, linear_model, model_terms, plant_accel, printed_terms
from sim_robot.motors import torque_window, wheel_torque
from sim_robot.params import RobotParams

TABLE_III = (0.5, 7.0, 0.07, 0.3, 9.8)  # M_w, M_b, R, L, g


def test_terms_at_upright_match_the_design_notes() -> None:
    eps = 1e-6
    f1, _, g1, f3, _, g2 = model_terms(eps, 0.0, *TABLE_III)
    assert f1 / eps == pytest.approx(64.08, abs=1e-2)
    assert g1 == pytest.approx(-14.10, abs=1e-2)
    assert f3 / eps == pytest.approx(-15.83, abs=1e-2)
    assert g2 == pytest.approx(5.165, abs=1e-3)


@pytest.mark.parametrize(
    ("theta_deg", "rate", "expected"),
    [
        (5.0, 0.0, {"f1": 5.517, "g1": -13.890, "f3": -1.358, "g2": 5.099}),
        (
            25.0,
            2.0,
            {"f1": 21.016, "f2": -1.921, "g1": -10.146, "f3": -4.706, "f4": 0.848, "g2": 3.952},
        ),
    ],
)
def test_terms_match_the_design_notes_test_values(
    theta_deg: float, rate: float, expected: dict[str, float]
) -> None:
    names = ("f1", "f2", "g1", "f3", "f4", "g2")
    got = dict(zip(names, model_terms(math.radians(theta_deg), rate, *TABLE_III), strict=True))
    for name, value in expected.items():
        assert got[name] == pytest.approx(value, abs=1e-3), name


def test_printed_terms_are_the_papers_eq_19() -> None:
    f1, _, g1, _, _, _ = printed_terms(math.radians(5.0), 0.0, *TABLE_III)
    assert f1 == pytest.approx(6.321, abs=1e-3)
    assert g1 == pytest.approx(-16.715, abs=1e-3)


@pytest.mark.parametrize(("theta", "rate", "torque"), [(0.1, 0.5, 2.0), (-0.4, -1.5, -7.0)])
def test_mass_matrix_solve_equals_the_f_g_form(theta: float, rate: float, torque: float) -> None:
    rec = pack_params(RobotParams())[0]
    thdd, xdd, _ = plant_accel(rec, theta, rate, torque, 0.0, 0.0)
    f1, f2, g1, f3, f4, g2 = model_terms(theta, rate, *TABLE_III)
    assert thdd == pytest.approx(f1 + f2 + g1 * torque, rel=1e-12)
    assert xdd == pytest.approx(f3 + f4 + g2 * torque, rel=1e-12)


def test_linearisation_at_upright_matches_the_closed_form() -> None:
    rec = pack_params(RobotParams())[0]

    def f(state: np.ndarray, c: float) -> np.ndarray:
        th, thd, _, xd = state
        thdd, xdd, _ = plant_accel(rec, th, thd, c, 0.0, 0.0)
        return np.array([thd, thdd, xd, xdd])

    eps = 1e-6
    jac_a = np.zeros((4, 4))
    for j in range(4):
        d = np.zeros(4)
        d[j] = eps
        jac_a[:, j] = (f(d, 0.0) - f(-d, 0.0)) / (2 * eps)
    jac_b = ((f(np.zeros(4), eps) - f(np.zeros(4), -eps)) / (2 * eps)).reshape(4, 1)
    a, b = linear_model(*TABLE_III)
    np.testing.assert_allclose(jac_a, a, atol=1e-6)
    np.testing.assert_allclose(jac_b, b, atol=1e-6)
    # One unstable pole, sqrt(64.08) rad/s: the inverted pendulum.
    assert max(np.linalg.eigvals(a).real) == pytest.approx(math.sqrt(64.08), abs=1e-2)


def test_unforced_motion_conserves_energy_and_momentum() -> None:
    p = from_values(RobotParams, {"MOT_MODEL": 0})
    rec = pack_params(p)[0]
    st = new_state(p, 0.2, 0.0, held=False)
    st["thd"] = -0.3
    st["xd"] = 0.4
    mb, lc, mw, g = p.sim_mb_kg, p.sim_l_m, p.sim_mw_kg, p.sim_g_m_s2
    m11, m22 = 4 / 3 * mb * lc**2, mb + 3 * mw

    def invariants() -> tuple[float, float]:
        th, thd, xd = float(st["th"][0]), float(st["thd"][0]), float(st["xd"][0])
        m12 = mb * lc * math.cos(th)
        kinetic = 0.5 * (m11 * thd**2 + 2 * m12 * thd * xd + m22 * xd**2)
        return kinetic + mb * g * lc * math.cos(th), m12 * thd + m22 * xd

    e0, px0 = invariants()
    for _ in range(60):  # 0.3 s of free fall from 11 deg, motors off
        advance_plant(st[0], rec)
    e1, px1 = invariants()
    assert float(st["th"][0]) > 0.5  # it did fall a long way
    assert e1 == pytest.approx(e0, rel=1e-9)
    assert px1 == pytest.approx(px0, abs=1e-9)


def test_dc_motor_limits_torque_by_current_and_back_emf() -> None:
    p = RobotParams()
    rec = pack_params(p)[0]
    per_wheel_peak = 9.17 / 2
    lo, hi = torque_window(rec, 0.0)
    assert hi == pytest.approx(per_wheel_peak, abs=0.01) and lo == pytest.approx(-hi)
    # Full torque up to 0.66 m/s, none forward at the 1.32 m/s top speed.
    assert torque_window(rec, 0.65 / p.sim_r_m)[1] == pytest.approx(per_wheel_peak, abs=0.01)
    assert torque_window(rec, 1.3195 / p.sim_r_m)[1] == pytest.approx(0.0, abs=0.01)
    assert wheel_torque(rec, 100.0, 0.0, 1.0) == pytest.approx(per_wheel_peak, abs=0.01)
    assert wheel_torque(rec, 1.0, 0.0, 1.0) == pytest.approx(1.0)
    assert wheel_torque(rec, 1.0, 0.0, 0.0) == 0.0
    ideal = pack_params(from_values(RobotParams, {"MOT_MODEL": 0}))[0]
    assert wheel_torque(ideal, 100.0, 50.0, 1.0) == 100.0


def test_dc_torque_window_is_the_current_window_times_the_torque_per_amp() -> None:
    # Second implementation: the armature current window of the motors module docstring,
    # i in [(-V - k_e G w) / R_a, (V - k_e G w) / R_a] within +-MOT_IMAX, times eff G k_t.
    p = RobotParams()
    rec = pack_params(p)[0]
    per_amp = p.mot_eff * p.mot_gear * p.mot_kt
    for w in np.linspace(-40.0, 40.0, 161):  # past the top speed (18.9 rad/s) both ways
        emf = p.mot_kt * p.mot_gear * w
        lo = max((-p.mot_vsup_v - emf) / p.mot_ra_ohm, -p.mot_imax_a)
        hi = min((p.mot_vsup_v - emf) / p.mot_ra_ohm, p.mot_imax_a)
        lo = min(lo, hi)
        assert torque_window(rec, w) == pytest.approx((lo * per_amp, hi * per_amp), abs=1e-12)
