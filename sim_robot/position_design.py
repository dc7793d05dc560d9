"""The speed-aware position loop's design: what it derives from the robot's own numbers.

The loop (POS_MODE 2, :func:`sim_robot.controller.speed_aware_pitch_ref`) is built on one
property of the planar model (design notes section 1). Adding R times the wheel equation
to the body equation removes the motor torque C::

    (4/3 M_b L^2 + R M_b L cos th) th'' + (M_b L cos th + R M_b') x'' = M_b g L sin th + ...

(M_b' = M_b + 3 M_w), so near upright the point of the body at height

    c = (4/3 M_b L^2 + R M_b L) / (M_b L + R M_b')           (0.366 m on Table III)

above the axle, y = x + c th, accelerates as y'' = k_g th with k_g = M_b g L / (M_b L +
R M_b') (7.64 m/s^2 per rad): the lean alone moves it, the torque does not. The wheel
position itself is x = y - (c / k_g) y'': a non-minimum-phase response with zeros at
+-omega_z = +-sqrt(k_g / c) (4.57 rad/s), the wheels rolling back under a body that
starts to lean; well above omega_z a lean moves the axle by -c theta at once. A position
loop on the axle feeds that back: the loop gain of its speed term rises with frequency
until the pitch loop's bandwidth cuts it off, which is why the plain cascade (POS_MODE 1)
has a gain margin of 1.15 on POS_KD and cycles at 3-5 Hz on a body 20 % taller. Fed
back the point y instead, the outer loops see a double integrator behind the pitch
loop, with no reverse motion.

Every default of the loop follows from the model (MDL_), the motors (MOT_) and the
balance gains (BAL_); a parameter left at 0 takes the derived value:

- speed limit: POS_SPD_FRAC of the motors' no-load speed at the supply (0.65 x 1.32 =
  0.86 m/s, where 70 % of their peak torque remains for balancing);
- speed gain (POS_SPD_KP): POS_MAX_PITCH per speed limit, so a speed error of the whole
  speed range asks for the whole lean, and the lean tapers linearly to zero as the speed
  reaches the limit (11.7 deg per m/s: a speed loop of time constant 0.64 s);
- position gain (POS_X_KP): half the speed loop's bandwidth, a damping ratio of 0.71
  (0.78 1/s);
- braking deceleration towards a target (POS_BRAKE): half the acceleration the largest
  lean gives (0.67 m/s^2), the other half left for balancing;
- smoothing of a shaped reference (POS_REF_TC): 1.5 / omega_z (0.33 s). The axle leads
  the point by (c / k_g) |y''| while braking; it stays short of the target only if the
  reference's final approach is no faster than exp(-omega_z t) (a 20 % taller body moves
  omega_z down to 4.2 rad/s: the margin);
- the point's speed is measured (encoders and gyro) and predicted with y'' = k_g th; the
  measurement is trusted below omega_z (time constant 1 / omega_z, 0.22 s). Above it is
  where a body taller than the model puts its own reverse motion into the measured speed
  (c is the model's), and where the gyro's rate would reach the pitch reference at the
  loop rate. A body 2.7 times as tall as the model still holds with it; with the pitch
  loop's time constant instead (0.047 s) the limit was 1.8 times.

The pitch loop's bandwidth omega_p (the slower root of s^2 + (k1 + k2) s + (1 + c1 +
k1 k2), 21.4 rad/s with Table IV gains) stays well above the speed loop's (k_g Kv,
1.6 rad/s): the two loops are separated by more than a decade.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sim_robot.params import RobotParams

DEG = math.pi / 180.0


@dataclass(frozen=True)
class PositionDesign:
    """The speed-aware loop's derived quantities for one parameter table (SI units)."""

    point_height_m: float
    """c: height above the axle of the body point whose acceleration is k_g th."""
    lean_accel_m_s2: float
    """k_g: that point's acceleration per radian of lean."""
    zero_rad_s: float
    """omega_z = sqrt(k_g / c): the wheel position's non-minimum-phase zero."""
    pitch_rate_rad_s: float
    """omega_p: the slower pole of the pitch loop (BAL_ gains)."""
    top_speed_m_s: float
    """The motors' no-load speed at MOT_VSUP, at the wheel (model radius)."""
    speed_limit_m_s: float
    max_pitch_rad: float
    speed_kp_rad_s_m: float
    """Pitch reference per speed error, rad per m/s."""
    position_kp_1_s: float
    brake_m_s2: float
    shrink_from_m_s: float
    """Wheel speed above which the lean towards more speed shrinks (to 0 at the limit)."""
    reference_tc_s: float
    observer_tc_s: float


def position_design(p: RobotParams) -> PositionDesign:
    """The speed-aware loop's design for ``p`` (the derived values where a parameter is 0)."""
    mb, mw, r, lc, g = p.mdl_mb_kg, p.mdl_mw_kg, p.mdl_r_m, p.mdl_l_m, p.mdl_g_m_s2
    m3 = mb + 3.0 * mw
    c = (4.0 / 3.0 * mb * lc * lc + r * mb * lc) / (mb * lc + r * m3)
    k_g = mb * g * lc / (mb * lc + r * m3)
    k1, k2, c1 = p.bal_k1, p.bal_k2, p.bal_c1
    b, q = k1 + k2, 1.0 + c1 + k1 * k2
    disc = b * b - 4.0 * q
    # The slower real root, or a complex pair's real part.
    omega_p = 0.5 * (b - math.sqrt(disc)) if disc >= 0.0 else 0.5 * b
    top = p.mot_vsup_v / (p.mot_kt * p.mot_gear) * r
    v_max = p.pos_spd_frac * top
    th_max = p.pos_max_pitch_deg * DEG
    kv = p.pos_spd_kp * DEG if p.pos_spd_kp > 0.0 else th_max / v_max
    kx = p.pos_x_kp if p.pos_x_kp > 0.0 else 0.5 * k_g * kv
    brake = p.pos_brake_m_s2 if p.pos_brake_m_s2 > 0.0 else 0.5 * k_g * th_max
    omega_z = math.sqrt(k_g / c)
    tc = p.pos_ref_tc_s if p.pos_ref_tc_s > 0.0 else 1.5 / omega_z
    return PositionDesign(
        point_height_m=c,
        lean_accel_m_s2=k_g,
        zero_rad_s=omega_z,
        pitch_rate_rad_s=omega_p,
        top_speed_m_s=top,
        speed_limit_m_s=v_max,
        max_pitch_rad=th_max,
        speed_kp_rad_s_m=kv,
        position_kp_1_s=kx,
        brake_m_s2=brake,
        shrink_from_m_s=p.pos_lim_thr * v_max,
        reference_tc_s=tc,
        observer_tc_s=1.0 / omega_z,
    )
