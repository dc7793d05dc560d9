"""The controllers: backstepping balance, PD position, PI rotation, mixing and limits.

- Balance: the backstepping law (31) with e1 = theta_ref - theta, z1 = int e1,
  alpha = k1 e1 + c1 z1 + theta_ref', e2 = alpha - theta'::

      C = ((1 + c1 - k1^2) e1 + (k1 + k2) e2 - k1 c1 z1 + theta_ref'' - f1 - f2) / g1

  on the controller's model (MDL_, or the paper's printed f1, f2, g1 with MDL_PRINTED).
  The reference's derivatives are taken as zero: the reference is piecewise constant
  from the controller's point of view, and differencing it would feed noise through 1/dt^2.
- Position (POS_MODE): 1, cascade: theta_ref = Kp (x_ref - x) + Kd (v_ref - v) in
  degrees, clipped to POS_MAX_PITCH (leaning forward accelerates forward); 0, the paper's
  additive torque with the stable sign, C_pd = Kp (x - x_ref) + Kd (v - v_ref) (drive away
  from the target first). v_ref is the shaped reference's own speed, so a moving
  reference is followed without lag; it is zero for a held position (the paper's form).
- Rotation: PI on the yaw error plus damping on the yaw rate error (ROT_KD: a PI loop
  alone on the frictionless yaw double integrator has no damping and is unstable).
- Mixing (the paper's Figure 10): C_L = (C - C_rot) / 2, C_R = (C + C_rot) / 2, where C is
  the balance (+ additive position) torque and C_rot = C_R - C_L. Limits come from the
  motor model at the wheels' measured speeds; balance has priority over rotation.
  Integrators stop while their output is clipped (conditional-integration anti-windup).

The controller reads only the estimator's fields of the state record (``kf_th``,
``rate_h``, ``x_h``, ``v_h``, ``yaw_h``, ``yawd_h``, encoder counts), never the plant's.
"""

from __future__ import annotations

import math
from typing import Any

from sim_robot._jit import njit
from sim_robot.layout import DEG, M_BALANCE, M_DRIVE, M_GOTO, M_MANUAL, M_PITCH
from sim_robot.model import model_terms, printed_terms
from sim_robot.motors import torque_window


@njit
def backstepping(
    th: float,
    thd: float,
    th_ref: float,
    z1: float,
    k1: float,
    k2: float,
    c1: float,
    f1: float,
    f2: float,
    g1: float,
) -> tuple[float, float, float]:
    """Law (31) with zero reference derivatives: returns (C (N m), e1 (rad), e2 (rad/s))."""
    e1 = th_ref - th
    alpha = k1 * e1 + c1 * z1
    e2 = alpha - thd
    c = ((1.0 + c1 - k1 * k1) * e1 + (k1 + k2) * e2 - k1 * c1 * z1 - f1 - f2) / g1
    return c, e1, e2


@njit
def is_motor_mode(mode: int) -> bool:
    """Modes in which the motors are driven."""
    return mode in (M_BALANCE, M_DRIVE, M_GOTO, M_PITCH, M_MANUAL)


@njit
def _clip(v: float, lo: float, hi: float) -> float:
    return min(max(v, lo), hi)


@njit
def control(s: Any, p: Any) -> None:
    """Compute the wheel torque demands ``s.cmd_l``, ``s.cmd_r`` (N m) for this tick."""
    dt = p.dt
    if not is_motor_mode(s.mode):
        s.mot_en = 0.0
        s.cmd_l = 0.0
        s.cmd_r = 0.0
        s.z1 = 0.0
        s.rot_i = 0.0
        s.sat = 0.0
        s.th_ref = 0.0
        return
    s.mot_en = 1.0
    th = s.kf_th
    thd = s.rate_h
    c_pos = 0.0
    if s.mode == M_PITCH:
        th_ref = s.pitch_cmd
    elif p.pos_mode > 0.5:
        th_ref = DEG * (p.pos_kp * (s.x_ref - s.x_h) + p.pos_kd * (s.v_ref - s.v_h))
        th_ref = _clip(th_ref, -p.pos_max_pitch, p.pos_max_pitch)
    else:
        th_ref = 0.0
        c_pos = p.pos_kp * (s.x_h - s.x_ref) + p.pos_kd * (s.v_h - s.v_ref)
    s.th_ref = th_ref
    if p.printed > 0.5:
        f1, f2, g1, _, _, _ = printed_terms(th, thd, p.m_mw, p.m_mb, p.m_r, p.m_l, p.m_g)
    else:
        f1, f2, g1, _, _, _ = model_terms(th, thd, p.m_mw, p.m_mb, p.m_r, p.m_l, p.m_g)
    c_bal, e1, _ = backstepping(th, thd, th_ref, s.z1, p.k1, p.k2, p.c1, f1, f2, g1)
    c_sum = c_bal + c_pos
    ey = s.yaw_ref - s.yaw_h
    c_rot = p.rot_kp * ey + p.rot_ki * s.rot_i + p.rot_kd * (s.yaw_v - s.yawd_h)

    # What each motor can deliver at its measured speed (relative to the body).
    w_per_count = 2.0 * math.pi / (p.enc_cpr * dt)
    lo_l, hi_l = torque_window(p, (s.enc_l - s.enc_l_prev) * w_per_count)
    lo_r, hi_r = torque_window(p, (s.enc_r - s.enc_r_prev) * w_per_count)
    c_sum_lim = _clip(c_sum, lo_l + lo_r, hi_l + hi_r)
    rot_lo = max(c_sum_lim - 2.0 * hi_l, 2.0 * lo_r - c_sum_lim)
    rot_hi = min(c_sum_lim - 2.0 * lo_l, 2.0 * hi_r - c_sum_lim)
    c_rot_lim = 0.0 if rot_lo > rot_hi else _clip(c_rot, rot_lo, rot_hi)
    sat_sum = c_sum_lim != c_sum
    sat_rot = c_rot_lim != c_rot
    s.cmd_l = _clip(0.5 * (c_sum_lim - c_rot_lim), lo_l, hi_l)
    s.cmd_r = _clip(0.5 * (c_sum_lim + c_rot_lim), lo_r, hi_r)
    s.sat = 1.0 if (sat_sum or sat_rot) else 0.0
    if not sat_sum:
        s.z1 += e1 * dt
    if not sat_rot:
        s.rot_i += ey * dt
