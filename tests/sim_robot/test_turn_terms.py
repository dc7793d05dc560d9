"""The turn's terms of the plant: centrifugal pitch and track forces, the yaw inertia that
grows with the lean, the axle's speed crossing the body's momentum.

Checked against closed forms: without torques the energy T + M_b g L cos(th) of the
whole body (its translation, rotation about three axes, the wheels') is conserved under
the coupled equations, and breaks when the terms are left out; spinning in place, the
upright's unstable pole is the planar one with gravity's stiffness raised by the spin;
and without a yaw rate the terms vanish (the planar tests and the scenarios' golden
metrics keep them so).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_robot.layout import new_state, pack_params
from sim_robot.model import advance_plant, plant_accel
from sim_robot.params import RobotParams


def _energy(st: np.void, p: RobotParams) -> float:
    """The body's and the wheels' kinetic energy plus the body's potential (J), written
    from the geometry, not from the plant's record."""
    mb, mw, lc, r_d = p.sim_mb_kg, p.sim_mw_kg, p.sim_l_m, p.sim_d_m
    jb = mb * lc**2 / 3.0  # pitch inertia about the centre of mass (a rod), = roll I1
    i3 = p.sim_jyaw_kgm2
    th, thd, xd, wd = float(st["th"]), float(st["thd"]), float(st["xd"]), float(st["yawd"])
    s, c = math.sin(th), math.cos(th)
    # Centre of mass velocity: (x' + L c th') ahead, L s yaw' to the side, -L s th' up.
    v_g2 = (xd + lc * c * thd) ** 2 + (lc * s * wd) ** 2 + (lc * s * thd) ** 2
    # Body rates in its own axes: roll -yaw' s, pitch th', yaw yaw' c.
    rot = jb * (wd * s) ** 2 + jb * thd**2 + i3 * (wd * c) ** 2
    # Two wheels at +-D/2: translation and spin (J_w = M_w R^2 / 2).
    wheels = sum(
        mw * u**2 + 0.5 * mw * u**2 for u in (xd + 0.5 * r_d * wd, xd - 0.5 * r_d * wd)
    )
    return 0.5 * (mb * v_g2 + rot + wheels) + mb * p.sim_g_m_s2 * lc * c


def _coast(rec: np.void, params: RobotParams, ticks: int) -> list[float]:
    st = new_state(params, 0.05, 0.0, held=False)
    st["thd"] = -0.3
    st["xd"] = 0.4
    st["yawd"] = 4.0
    energy = [_energy(st[0], params)]
    for _ in range(ticks):
        advance_plant(st[0], rec)
        energy.append(_energy(st[0], params))
    return energy


def test_a_free_spinning_leaning_body_keeps_its_energy() -> None:
    params = RobotParams(sim_phys_hz=4000)
    rec = pack_params(params)[0]
    energy = _coast(rec, params, 60)  # 0.3 s, before the body reaches the floor
    assert max(energy) - min(energy) < 1e-7 * energy[0]
    # The test has teeth: without the body's swing round the vertical it is not conserved.
    rec["kturn"] = 0.0
    broken = _coast(rec, params, 60)
    assert max(broken) - min(broken) > 1e-4 * broken[0]


@pytest.mark.parametrize("spin", [0.0, 2.0, 6.0])
def test_spinning_in_place_stiffens_gravitys_pull(spin: float) -> None:
    # Linearised at upright, at rest on the track, spinning at yaw' = w, no torque:
    # th'' = (m22 (M_b g L + K w^2) - (M_b L)^2 w^2) th / det, K = M_b L^2 + I1 - I3.
    p = RobotParams()
    mb, mw, lc = p.sim_mb_kg, p.sim_mw_kg, p.sim_l_m
    m11, m22 = 4.0 / 3.0 * mb * lc**2, mb + 3.0 * mw
    k = m11 - p.sim_jyaw_kgm2
    det = m11 * m22 - (mb * lc) ** 2
    slope = (m22 * (mb * p.sim_g_m_s2 * lc + k * spin**2) - (mb * lc * spin) ** 2) / det
    rec = pack_params(p)[0]
    eps = 1e-7
    got = plant_accel(rec, eps, 0.0, 0.0, 0.0, 0.0, 0.0, spin)[0] / eps
    assert got == pytest.approx(slope, rel=1e-6)


def test_the_terms_vanish_without_a_yaw_rate() -> None:
    rec = pack_params(RobotParams())[0]
    for th, thd, c, xd in ((0.3, 1.2, 4.0, 0.8), (-0.2, -0.5, -2.0, -0.3)):
        planar = plant_accel(rec, th, thd, c, 0.0, 0.0)
        assert plant_accel(rec, th, thd, c, 0.0, 0.0, xd, 0.0) == planar
        assert planar[2] == 0.0
