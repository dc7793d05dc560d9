"""The controllers: backstepping balance, position loops, PI rotation, mixing and limits.

- Balance: the backstepping law (31) with e1 = theta_ref - theta, z1 = int e1,
  alpha = k1 e1 + c1 z1 + theta_ref', e2 = alpha - theta'::

      C = ((1 + c1 - k1^2) e1 + (k1 + k2) e2 - k1 c1 z1 + theta_ref'' - f1 - f2) / g1

  on the controller's model (MDL_, with the body's inertia MDL_JB; or the paper's printed
  f1, f2, g1 with MDL_PRINTED).
  The reference's derivatives are taken as zero: the reference is piecewise constant
  from the controller's point of view, and differencing it would feed noise through 1/dt^2.
- Position (POS_MODE):

  - 2, speed-aware cascade (the default; design and derived gains in
    :mod:`sim_robot.position_design`). It holds the body point y = x + c theta whose
    acceleration is k_g theta whatever the torque (c from the model). Position error ->
    speed reference (linear near the target, then the speed that brakes at POS_BRAKE,
    clipped to the speed limit) -> pitch reference (speed error times POS_SPD_KP, plus the
    lean the reference's own acceleration needs, clipped to POS_MAX_PITCH; the lean
    towards more speed shrinks to zero as the wheel speed nears the limit). The point's
    speed is estimated from the encoders and the gyro, predicted between ticks with
    y'' = k_g theta; a shaped reference is smoothed (POS_REF_TC) so the lean it needs
    changes no faster than the pitch loop and the wheels' reverse motion allow; a step
    of the reference is not smoothed (the speed limit and the braking shape it).
  - 1, cascade on the axle: theta_ref = Kp (x_ref - x) + Kd (v_ref - v) in degrees,
    clipped to POS_MAX_PITCH (leaning forward accelerates forward).
  - 0, the paper's additive torque with the stable sign, C_pd = Kp (x - x_ref) +
    Kd (v - v_ref) (drive away from the target first).

  v_ref is the shaped reference's own speed, so a moving reference is followed without
  lag; it is zero for a held position (the paper's form).
- Rotation: PI on the yaw error plus damping on the yaw rate error (ROT_KD: a PI loop
  alone on the frictionless yaw double integrator has no damping and is unstable).
- Mixing (the paper's Figure 10): C_L = (C - C_rot) / 2, C_R = (C + C_rot) / 2, where C is
  the balance (+ additive position) torque and C_rot = C_R - C_L. Limits come from the
  motor model at the wheels' measured speeds; balance has priority over rotation.
  Integrators stop while their output is clipped (conditional-integration anti-windup).
- What the model knows of the drivetrain is added to each wheel's demand before the
  limits: its friction at the measured wheel speed (MDL_FRIC_V, MDL_FRIC_C) and, to a
  non-zero demand, the motor's deadband (MDL_MOT_DB). The demand before the limits is
  kept (``dem_l``, ``dem_r``: BALANCE_STATE's torque_demand_*), beside the torque
  applied, so a log shows where the motors clipped it.

The controller reads only the estimator's fields of the state record (``kf_th``,
``rate_h``, ``x_h``, ``v_h``, ``yaw_h``, ``yawd_h``, encoder counts), never the plant's.
"""

from __future__ import annotations

import math
from typing import Any

from protocol.robot.modes import MOTOR_MODE_VALUES
from sim_robot._jit import njit
from sim_robot.layout import DEG, M_PITCH, M_SYSID, SID_PITCH
from sim_robot.model import drivetrain_friction, inertia_terms, printed_terms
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
    """Modes in which the motors are driven (:data:`protocol.robot.modes.MOTOR_MODES`)."""
    return mode in MOTOR_MODE_VALUES


@njit
def _clip(v: float, lo: float, hi: float) -> float:
    return min(max(v, lo), hi)


@njit
def _undo_deadband(demand: float, db: float) -> float:
    """The demand (N m) that a deadband of ``db`` turns into ``demand``."""
    if demand > 0.0:
        return demand + db
    if demand < 0.0:
        return demand - db
    return 0.0


@njit
def braking_speed(e: float, k: float, a: float) -> float:
    """Speed (m/s) towards a target ``e`` m away: ``k e`` near it, beyond the speed from
    which a deceleration ``a`` (m/s^2) stops there, joined where both agree in slope
    (ArduPilot's square-root controller)."""
    if a <= 0.0:
        return k * e
    lin = a / (k * k) if k > 0.0 else 0.0
    if e > lin:
        return math.sqrt(2.0 * a * (e - 0.5 * lin))
    if e < -lin:
        return -math.sqrt(2.0 * a * (-e - 0.5 * lin))
    return k * e


@njit
def _smooth_reference(s: Any, p: Any) -> float:
    """Advance the smoothed reference ``rf_x``, ``rf_v``, ``rf_a`` by one tick (a
    first-order lag of the shaped reference, so its acceleration is continuous); returns
    its jerk (m/s^3). A reference that jumps (a step goto, a release) is taken as is."""
    dt = p.dt
    moved = abs(s.x_ref - s.rf_src_x)
    # A shaped reference moves by v_ref dt a tick (its last step by less).
    shaped = moved <= (abs(s.v_ref) + abs(s.rf_src_v) + p.drv_accel * dt) * dt + 1e-9
    s.rf_src_x = s.x_ref
    s.rf_src_v = s.v_ref
    if not shaped:
        s.rf_x = s.x_ref
        s.rf_v = s.v_ref
        s.rf_a = 0.0
        return 0.0
    v = (s.x_ref - s.rf_x) / p.pos_ref_tc
    a = (v - s.rf_v) / dt
    jerk: float = (a - s.rf_a) / dt
    s.rf_x += v * dt
    s.rf_v = v
    s.rf_a = a
    return jerk


@njit
def _lean_limit(v: float, v_from: float, v_max: float, th_max: float) -> float:
    """The lean that adds speed allowed at wheel speed ``v`` (signed along that lean)."""
    if v <= v_from:
        return th_max
    return th_max * _clip((v_max - v) / (v_max - v_from), 0.0, 1.0)


@njit
def speed_aware_pitch_ref(s: Any, p: Any) -> float:
    """POS_MODE 2: the pitch reference (rad) for this tick (the module docstring)."""
    c = p.pos_c
    jerk = _smooth_reference(s, p)
    th_ff = s.rf_a / p.pos_kg
    # Where the point must be for the axle to be on the reference at the lean it needs.
    y_ref = s.rf_x + c * th_ff
    v_pt_ref = s.rf_v + c * jerk / p.pos_kg
    y = s.x_h + c * s.kf_th
    v_sp = v_pt_ref + braking_speed(y_ref - y, p.pos_xkp, p.pos_brake)
    v_sp = _clip(v_sp, -p.pos_vmax, p.pos_vmax)
    th_ref = th_ff + p.pos_vkp * (v_sp - s.pt_v_h)
    th_max = p.pos_max_pitch
    fwd = _lean_limit(s.v_h, p.pos_vshrink, p.pos_vmax, th_max)
    back = _lean_limit(-s.v_h, p.pos_vshrink, p.pos_vmax, th_max)
    return _clip(th_ref, -back, fwd)


@njit
def _point_speed(s: Any, p: Any) -> None:
    """Update ``pt_v_h``, the speed (m/s) of the torque-free point y = x + c theta.

    Measured as v + c theta' (encoders, gyro) and predicted between ticks with
    y'' = k_g theta; the measurement is trusted below the wheels' reverse-motion zero
    (time constant 1 / omega_z). Above it, a body taller than the model puts its own
    reverse motion into the measured speed (c is the model's), and the gyro's rate would
    reach the pitch reference at the loop rate, which a light, short body amplifies. The
    prediction keeps the estimate free of lag where the speed loop works."""
    meas = s.v_h + p.pos_c * s.rate_h
    if s.mot_en < 0.5:
        s.pt_v_h = meas
        return
    pred = s.pt_v_h + p.dt * p.pos_kg * s.kf_th
    s.pt_v_h = pred + p.pos_obs_beta * (meas - pred)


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
        s.dem_l = 0.0
        s.dem_r = 0.0
        return
    th = s.kf_th
    thd = s.rate_h
    # Kept up to date in every motor mode, so a switch from PITCH starts from it.
    _point_speed(s, p)
    c_pos = 0.0
    if s.mode == M_PITCH:
        th_ref = s.pitch_cmd
    elif p.pos_mode > 1.5:
        th_ref = speed_aware_pitch_ref(s, p)
    elif p.pos_mode > 0.5:
        th_ref = DEG * (p.pos_kp * (s.x_ref - s.x_h) + p.pos_kd * (s.v_ref - s.v_h))
        th_ref = _clip(th_ref, -p.pos_max_pitch, p.pos_max_pitch)
    else:
        th_ref = 0.0
        c_pos = p.pos_kp * (s.x_h - s.x_ref) + p.pos_kd * (s.v_h - s.v_ref)
    if s.mode == M_SYSID and s.sid_axis == SID_PITCH:
        th_ref += s.sid_val  # the SYSID chirp on the pitch reference
    s.th_ref = th_ref
    s.mot_en = 1.0
    if p.printed > 0.5:
        f1, f2, g1, _, _, _ = printed_terms(th, thd, p.m_mw, p.m_mb, p.m_r, p.m_l, p.m_g)
    else:
        f1, f2, g1, _, _, _ = inertia_terms(
            th, thd, p.m_mw, p.m_mb, p.m_r, p.m_l, p.m_g, p.m_jb
        )
    c_bal, e1, _ = backstepping(th, thd, th_ref, s.z1, p.k1, p.k2, p.c1, f1, f2, g1)
    c_sum = c_bal + c_pos
    ey = s.yaw_ref - s.yaw_h
    c_rot = p.rot_kp * ey + p.rot_ki * s.rot_i + p.rot_kd * (s.yaw_v - s.yawd_h)

    # What each motor can deliver at its measured speed (relative to the body).
    w_per_count = 2.0 * math.pi / (p.enc_cpr * dt)
    w_l = (s.enc_l - s.enc_l_prev) * w_per_count
    w_r = (s.enc_r - s.enc_r_prev) * w_per_count
    lo_l, hi_l = torque_window(p, w_l)
    lo_r, hi_r = torque_window(p, w_r)
    if p.m_fric_v > 0.0 or p.m_fric_c > 0.0:
        fr_l = drivetrain_friction(w_l, p.m_fric_v, p.m_fric_c)
        fr_r = drivetrain_friction(w_r, p.m_fric_v, p.m_fric_c)
        c_sum += fr_l + fr_r
        c_rot += fr_r - fr_l
    s.dem_l = 0.5 * (c_sum - c_rot)
    s.dem_r = 0.5 * (c_sum + c_rot)
    c_sum_lim = _clip(c_sum, lo_l + lo_r, hi_l + hi_r)
    rot_lo = max(c_sum_lim - 2.0 * hi_l, 2.0 * lo_r - c_sum_lim)
    rot_hi = min(c_sum_lim - 2.0 * lo_l, 2.0 * hi_r - c_sum_lim)
    c_rot_lim = 0.0 if rot_lo > rot_hi else _clip(c_rot, rot_lo, rot_hi)
    sat_sum = c_sum_lim != c_sum
    sat_rot = c_rot_lim != c_rot
    s.cmd_l = _clip(0.5 * (c_sum_lim - c_rot_lim), lo_l, hi_l)
    s.cmd_r = _clip(0.5 * (c_sum_lim + c_rot_lim), lo_r, hi_r)
    if p.m_mot_db > 0.0:
        s.cmd_l = _undo_deadband(s.cmd_l, p.m_mot_db)
        s.cmd_r = _undo_deadband(s.cmd_r, p.m_mot_db)
    s.sat = 1.0 if (sat_sum or sat_rot) else 0.0
    if not sat_sum:
        s.z1 += e1 * dt
    if not sat_rot:
        s.rot_i += ey * dt
