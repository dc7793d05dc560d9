"""The robot's equations of motion (design notes section 1) and the plant integrator.

Conventions: theta > 0 leans forward; x is the axle position along the track, positive
forward; yaw (delta) positive left (counter-clockwise seen from above). C = C_L + C_R > 0
drives the wheels forward and the body feels -C.

Planar model (Newton's eqs. (6)-(17) without the F_C term of (14), which counts the motor
torque twice; a Lagrangian derivation agrees), wheels J_w = M_w R^2 / 2 each, body
inertia J_B about its centre of mass (SIM_JB; 0, the default, is a uniform rod's
M_b L^2 / 3), an external horizontal push F on the body at height h_p above the axle
(SIM_PUSH_H; by default L, the centre of mass)::

    (J_B + M_b L^2) th'' + M_b L cos(th) x''  = M_b g L sin(th) - C + F h_p cos(th)
    M_b L cos(th) th'' + (M_b + 3 M_w) x''    = C / R + M_b L sin(th) th'^2 + F

so that, with J_B = M_b L^2 / 3, D(th) = M_b + 12 M_w + 3 M_b sin^2(th) and F = 0,
th'' = f1 + f2 + g1 C and x'' = f3 + f4 + g2 C (:func:`model_terms`; any J_B:
:func:`inertia_terms`).

C is the torque the drivetrain passes between body and wheels: the motors' torque less
the drivetrain's friction, per wheel on its speed relative to the body w
(:func:`drivetrain_friction`: viscous SIM_FRIC_V w plus Coulomb SIM_FRIC_C sign(w),
linear within :data:`FRICTION_W0` of standstill so the integrator sees no jump). The
friction is the plant's: the torque the log reports as applied is the motors'.

Yaw (no wheel slip, x_R - x_L = D delta): delta'' = 2 D (C_R - C_L) / (R (4 J + 3 D^2 M_w))
at upright, J = SIM_JYAW the body's yaw inertia (I3, about its long axis).

A body turning while it leans (Newton-Euler about the axle's midpoint P, which moves;
the body's roll inertia I1 taken equal to its pitch inertia J_B, about the centre of
mass; K = M_b L^2 + I1 - I3)::

    pitch, right side:  + K sin(th) cos(th) yaw'^2
    track, right side:  + M_b L sin(th) yaw'^2
    yaw:  (J + 3/4 D^2 M_w + K sin^2(th)) yaw''
              = D / (2 R) (C_R - C_L) - 2 K sin(th) cos(th) th' yaw' - M_b L sin(th) x' yaw'

The centre of mass, L sin(th) ahead of the axle's vertical, swings round it: the
centrifugal force leans the body further (and the track's equation feels it pull the
wheels back). The yaw equation is dH/dt + v_P x M_b v_G: the inertia about the vertical
grows with the lean. With no yaw rate and no torque difference every term is zero, so a
straight run is the planar model bit for bit; without torques the energy
T + M_b g L cos(th) is conserved (the test that checks the signs). The lateral force of
a turn (M v yaw') would roll the body over a wheel; the model has no roll.

:func:`printed_terms` gives the paper's printed (19), which the controller may use to
study model mismatch (MDL_PRINTED); the plant always uses the correct model.
"""

from __future__ import annotations

import math
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from sim_robot._jit import njit
from sim_robot.motors import wheel_torque

#: Wheel speed relative to the body (rad/s) below which Coulomb friction grows linearly
#: from zero instead of jumping (a regularised sign: no stiction, no chatter at rest).
FRICTION_W0: Final = 0.01


@njit
def drivetrain_friction(w_rel: float, viscous: float, coulomb: float) -> float:
    """Friction torque (N m) of one wheel's drivetrain at ``w_rel`` (rad/s), opposing it
    as a positive number along w: ``viscous w + coulomb clip(w / FRICTION_W0, -1, 1)``."""
    return viscous * w_rel + coulomb * min(max(w_rel / FRICTION_W0, -1.0), 1.0)


@njit
def model_terms(
    th: float, thd: float, mw: float, mb: float, r: float, lc: float, g: float
) -> tuple[float, float, float, float, float, float]:
    """Correct f1, f2, g1, f3, f4, g2 of (19) at pitch ``th`` (rad), rate ``thd`` (rad/s).

    Units: f1, f2 rad/s^2; g1 rad/s^2 per N m; f3, f4 m/s^2; g2 m/s^2 per N m.
    """
    s = math.sin(th)
    c = math.cos(th)
    den = mb + 12.0 * mw + 3.0 * mb * s * s
    m3 = mb + 3.0 * mw
    f1 = 3.0 * g * m3 * s / (lc * den)
    f2 = -3.0 * mb * s * c * thd * thd / den
    g1 = -3.0 * (mb * lc * c + m3 * r) / (mb * lc * lc * r * den)
    f3 = -3.0 * mb * g * s * c / den
    f4 = 4.0 * mb * lc * s * thd * thd / den
    g2 = (4.0 * lc + 3.0 * r * c) / (lc * r * den)
    return f1, f2, g1, f3, f4, g2


@njit
def inertia_terms(
    th: float, thd: float, mw: float, mb: float, r: float, lc: float, g: float, jb: float
) -> tuple[float, float, float, float, float, float]:
    """f1, f2, g1, f3, f4, g2 of (19) for a body of inertia ``jb`` (kg m^2) about its centre
    of mass; ``jb`` 0 is :func:`model_terms` itself (a uniform rod, bit for bit).

    From the mass matrix [[J_B + M_b L^2, M_b L c], [M_b L c, M_b + 3 M_w]] with
    determinant det: f1 = m22 M_b g L s / det, g1 = -(m22 + M_b L c / R) / det, and so on.
    """
    if jb <= 0.0:
        return model_terms(th, thd, mw, mb, r, lc, g)
    s = math.sin(th)
    c = math.cos(th)
    m11 = jb + mb * lc * lc
    m22 = mb + 3.0 * mw
    m12 = mb * lc * c
    det = m11 * m22 - m12 * m12
    grav = mb * g * lc * s
    cent = mb * lc * s * thd * thd
    f1 = m22 * grav / det
    f2 = -m12 * cent / det
    g1 = -(m22 + m12 / r) / det
    f3 = -m12 * grav / det
    f4 = m11 * cent / det
    g2 = (m11 / r + m12) / det
    return f1, f2, g1, f3, f4, g2


@njit
def printed_terms(
    th: float, thd: float, mw: float, mb: float, r: float, lc: float, g: float
) -> tuple[float, float, float, float, float, float]:
    """The paper's printed f1, f2, g1, f3, f4, g2 of (19), typos included.

    f1, f2, g1 are 15-20 % too large; the printed f3 and g2 carry a typo that flips their
    sign. Only f1, f2, g1 are ever used (by the controller, with MDL_PRINTED 1).
    """
    s = math.sin(th)
    c = math.cos(th)
    m2 = 2.0 * mw + mb
    coup = mw * r + mb * lc * c
    den1 = 0.75 * coup * c / (m2 * lc) - 1.0
    f1 = (-0.75 * g * s / lc) / den1
    f2 = (0.75 * mb * lc * s * c / (m2 * lc) * thd * thd) / den1
    g1 = (0.75 * (1.0 + s * s) / (mb * lc * lc) + 0.75 * c / (m2 * r * lc)) / den1
    den3 = m2 / m2 - 0.75 * coup * c / lc
    f3 = (-0.75 * g * coup * s / lc) / den3
    f4 = (mb * lc * s * thd * thd / m2) / (0.75 * coup * c / lc)
    g2 = (0.75 * coup * (1.0 + s * s) / (mb * lc * lc) + 1.0 / r) / den3
    return f1, f2, g1, f3, f4, g2


@njit
def plant_accel(
    p: Any,
    th: float,
    thd: float,
    c_sum: float,
    c_diff: float,
    f_push: float,
    xd: float = 0.0,
    yawd: float = 0.0,
) -> tuple[float, float, float]:
    """Plant accelerations (th'', x'', yaw'') for wheel torques C_L + C_R = ``c_sum``,
    C_R - C_L = ``c_diff`` (N m) and a push ``f_push`` (N) at SIM_PUSH_H above the axle,
    at track speed ``xd`` (m/s) and yaw rate ``yawd`` (rad/s): the turn's terms (module
    docstring) vanish without a yaw rate, leaving the planar model bit for bit."""
    s = math.sin(th)
    c = math.cos(th)
    m12 = p.mbl * c
    inv_det = 1.0 / (p.m11 * p.m22 - m12 * m12)
    r1 = p.mbgl * s - c_sum + f_push * p.push_h * c
    r2 = c_sum / p.r + p.mbl * s * thd * thd + f_push
    turn = 0.0
    if yawd != 0.0:
        w2 = yawd * yawd
        # Centrifugal: the centre of mass, L sin(th) ahead of the axle's vertical, swings
        # round it (and the body's own inertia, I1 - I3, spins it further out).
        r1 += p.kturn * s * c * w2
        r2 += p.mbl * s * w2
        # Yaw: the inertia grows with the lean (dH/dt), and the axle's speed crosses the
        # centre of mass's momentum (v_P x M v_G).
        turn = yawd * (2.0 * p.kturn * s * c * thd + p.mbl * s * xd)
    thdd = (p.m22 * r1 - m12 * r2) * inv_det
    xdd = (p.m11 * r2 - m12 * r1) * inv_det
    yawdd = (p.yaw_tq * c_diff - turn) / (p.jyaw0 + p.kturn * s * s)
    return thdd, xdd, yawdd


@njit
def derivative(
    p: Any,
    th: float,
    thd: float,
    xd: float,
    yawd: float,
    cmd_l: float,
    cmd_r: float,
    enabled: float,
    f_push: float,
) -> tuple[float, float, float, float, float]:
    """(th'', x'', yaw'', C_L, C_R): accelerations and the wheel torques the motors deliver
    for the torque demands ``cmd_l``, ``cmd_r`` (N m) at this state (the drivetrain's
    friction acts on top of them)."""
    half = 0.5 * p.d / p.r
    w_base = xd / p.r - thd
    w_l = w_base - half * yawd
    w_r = w_base + half * yawd
    tq_l = wheel_torque(p, cmd_l, w_l, enabled)
    tq_r = wheel_torque(p, cmd_r, w_r, enabled)
    if p.fric_v > 0.0 or p.fric_c > 0.0:
        c_l = tq_l - drivetrain_friction(w_l, p.fric_v, p.fric_c)
        c_r = tq_r - drivetrain_friction(w_r, p.fric_v, p.fric_c)
    else:
        c_l = tq_l
        c_r = tq_r
    thdd, xdd, yawdd = plant_accel(p, th, thd, c_l + c_r, c_r - c_l, f_push, xd, yawd)
    return thdd, xdd, yawdd, tq_l, tq_r


@njit
def advance_plant(s: Any, p: Any) -> None:
    """Integrate the plant in state record ``s`` over one control period (RK4, n_sub steps).

    The torque demand ``s.cmd_l``/``s.cmd_r`` is held (zero-order hold); the motor model
    is evaluated at every RK4 stage. Sets ``s.tq_l``/``s.tq_r`` to the mean torque
    applied. A held robot (on its stand) does not move; a fallen body rests on the floor.
    """
    if s.held > 0.5:
        s.tq_l = 0.0
        s.tq_r = 0.0
        return
    n = int(p.n_sub)
    h = p.h
    th = s.th
    thd = s.thd
    x = s.x
    xd = s.xd
    yaw = s.yaw
    yawd = s.yawd
    pn = s.pn
    pe = s.pe
    cl = s.cmd_l
    cr = s.cmd_r
    en = s.mot_en
    sum_l = 0.0
    sum_r = 0.0
    for _ in range(n):
        f = s.push_f if s.push_t > 0.0 else 0.0
        a1, b1, c1, tl, tr = derivative(p, th, thd, xd, yawd, cl, cr, en, f)
        sum_l += tl
        sum_r += tr
        th2 = th + 0.5 * h * thd
        thd2 = thd + 0.5 * h * a1
        xd2 = xd + 0.5 * h * b1
        yawd2 = yawd + 0.5 * h * c1
        a2, b2, c2, _, _ = derivative(p, th2, thd2, xd2, yawd2, cl, cr, en, f)
        th3 = th + 0.5 * h * thd2
        thd3 = thd + 0.5 * h * a2
        xd3 = xd + 0.5 * h * b2
        yawd3 = yawd + 0.5 * h * c2
        a3, b3, c3, _, _ = derivative(p, th3, thd3, xd3, yawd3, cl, cr, en, f)
        th4 = th + h * thd3
        thd4 = thd + h * a3
        xd4 = xd + h * b3
        yawd4 = yawd + h * c3
        a4, b4, c4, _, _ = derivative(p, th4, thd4, xd4, yawd4, cl, cr, en, f)
        k6 = h / 6.0
        # The plane position rides along: north' = x' cos(yaw), east' = -x' sin(yaw),
        # at each stage's speed and heading.
        yaw2 = yaw + 0.5 * h * yawd
        yaw3 = yaw + 0.5 * h * yawd2
        yaw4 = yaw + h * yawd3
        pn += k6 * (
            xd * math.cos(yaw)
            + 2.0 * xd2 * math.cos(yaw2)
            + 2.0 * xd3 * math.cos(yaw3)
            + xd4 * math.cos(yaw4)
        )
        pe -= k6 * (
            xd * math.sin(yaw)
            + 2.0 * xd2 * math.sin(yaw2)
            + 2.0 * xd3 * math.sin(yaw3)
            + xd4 * math.sin(yaw4)
        )
        th += k6 * (thd + 2.0 * thd2 + 2.0 * thd3 + thd4)
        x += k6 * (xd + 2.0 * xd2 + 2.0 * xd3 + xd4)
        yaw += k6 * (yawd + 2.0 * yawd2 + 2.0 * yawd3 + yawd4)
        thd += k6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        xd += k6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
        yawd += k6 * (c1 + 2.0 * c2 + 2.0 * c3 + c4)
        if s.push_t > 0.0:
            s.push_t -= h
        if abs(th) >= p.floor:
            # The body lands on the floor: an inelastic stop, and friction holds it.
            th = p.floor if th > 0.0 else -p.floor
            thd = 0.0
            xd = 0.0
            yawd = 0.0
    s.th = th
    s.thd = thd
    s.x = x
    s.xd = xd
    s.yaw = yaw
    s.yawd = yawd
    s.pn = pn
    s.pe = pe
    s.tq_l = sum_l / n
    s.tq_r = sum_r / n


def linear_model(
    mw: float, mb: float, r: float, lc: float, g: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Closed-form linearisation at upright: state (th, th', x, x'), input C (N m).

    Returns (A, B), shapes (4, 4) and (4, 1):
    th'' = 3 g (M_b + 3 M_w) / (L (M_b + 12 M_w)) th + g1(0) C,
    x''  = -3 M_b g / (M_b + 12 M_w) th + g2(0) C.
    """
    den = mb + 12.0 * mw
    a = np.zeros((4, 4))
    a[0, 1] = 1.0
    a[2, 3] = 1.0
    a[1, 0] = 3.0 * g * (mb + 3.0 * mw) / (lc * den)
    a[3, 0] = -3.0 * mb * g / den
    b = np.zeros((4, 1))
    b[1, 0] = -3.0 * (mb * lc + (mb + 3.0 * mw) * r) / (mb * lc * lc * r * den)
    b[3, 0] = (4.0 * lc + 3.0 * r) / (lc * r * den)
    return a, b
