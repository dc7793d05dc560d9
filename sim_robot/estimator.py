"""The tilt estimator: the paper's discrete Kalman filter, eqs. (1)-(5).

State ``[angle, gyro bias]``, input ``u`` = gyro pitch rate, measurement ``z`` = the
accelerometer's angle, in the discrete form of design notes section 4 (TKJ Electronics'
KalmanFilter does the same)::

    A_d = [[1, -dt], [0, 1]],  B_d = [dt, 0]^T,  Q_d = diag(q_angle, q_bias) dt,  H = [1 0]

The paper's Q = diag(0.001, 0.004), R = 0.15 and P0 = I are in degrees (KF_ parameters);
the filter runs in radians with Q, R and P0 scaled by (pi/180)^2, which leaves the gains
unchanged (Q and R scale together). :func:`kf_step` is the one filter step (its time
update :func:`kf_predict`, its measurement update :func:`kf_update`): the robot's tick
and the replay of a log (:mod:`analysis.replay`) both call it, so a replay with the
logged inputs, start state and parameters reproduces the on-board estimate exactly.

Acceleration compensation (KF_COMP): before the angle is taken, the robot's own
acceleration is removed from the specific force: the wheel acceleration from the encoders
(rotated into body axes) and the IMU's lever-arm terms, ``h th''`` (the gyro differenced)
and ``h th'^2``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from protocol.robot.filter import DEG2 as DEG2
from protocol.robot.filter import P0 as P0_DEFAULT
from protocol.robot.filter import boot_state
from sim_robot._jit import njit
from sim_robot.sensors import to_imu_axes

#: The filter's boot state (:func:`protocol.robot.filter.boot_state`), compiled for the
#: kernels that restart the filter.
kf_boot = njit(boot_state)


def kf_noise_si(q_angle: float, q_bias: float, r: float) -> tuple[float, float, float]:
    """KF_Q_ANGLE, KF_Q_BIAS, KF_R (deg^2/s, deg^2/s^3, deg^2) -> rad^2/s, rad^2/s^3, rad^2."""
    return q_angle * DEG2, q_bias * DEG2, r * DEG2


@njit
def kf_predict(
    th: float,
    b: float,
    p00: float,
    p01: float,
    p11: float,
    u: float,
    dt: float,
    q_angle: float,
    q_bias: float,
) -> tuple[float, float, float, float, float]:
    """The time update, eqs. (1)-(2): posterior -> prior, SI units (as :func:`kf_step`).

    Returns the prior (th-, b-, p00-, p01-, p11-); the bias is carried unchanged."""
    th = th + dt * (u - b)
    p00 = p00 + dt * (dt * p11 - 2.0 * p01 + q_angle)
    p01 = p01 - dt * p11
    p11 = p11 + q_bias * dt
    return th, b, p00, p01, p11


@njit
def kf_update(
    th: float,
    b: float,
    p00: float,
    p01: float,
    p11: float,
    z: float,
    r: float,
) -> tuple[float, float, float, float, float, float, float, float, float]:
    """The measurement update, eqs. (3)-(5): prior -> posterior, SI units (as :func:`kf_step`).

    Returns the posterior (th, b, p00, p01, p11) and the diagnostics: innovation
    y = z - th- (rad), its variance S (rad^2) and the gains K0 (-), K1 (1/s)."""
    s = p00 + r
    k0 = p00 / s
    k1 = p01 / s
    y = z - th
    th = th + k0 * y
    b = b + k1 * y
    n00 = p00 - k0 * p00
    n01 = p01 - k0 * p01
    n11 = p11 - k1 * p01
    return th, b, n00, n01, n11, y, s, k0, k1


@njit
def kf_step(
    th: float,
    b: float,
    p00: float,
    p01: float,
    p11: float,
    u: float,
    z: float,
    dt: float,
    q_angle: float,
    q_bias: float,
    r: float,
) -> tuple[float, float, float, float, float, float, float, float, float]:
    """One predict + update of the tilt filter (:func:`kf_predict`, :func:`kf_update`),
    SI units throughout.

    Args: posterior angle ``th`` (rad) and bias ``b`` (rad/s); covariance ``p00`` (rad^2),
    ``p01`` (rad^2/s), ``p11`` (rad^2/s^2); gyro rate ``u`` (rad/s); accelerometer angle
    ``z`` (rad); step ``dt`` (s); ``q_angle`` (rad^2/s), ``q_bias`` (rad^2/s^3), ``r`` (rad^2).

    Returns the new (th, b, p00, p01, p11) and the diagnostics: innovation y = z - th-
    (rad), its variance S (rad^2) and the gains K0 (-), K1 (1/s).
    """
    th, b, p00, p01, p11 = kf_predict(th, b, p00, p01, p11, u, dt, q_angle, q_bias)
    return kf_update(th, b, p00, p01, p11, z, r)


@njit
def compensated_force(
    acc_fwd: float,
    acc_up: float,
    a_wheel: float,
    alpha: float,
    omega: float,
    th_prev: float,
    h: float,
) -> tuple[float, float]:
    """The specific force (m/s^2, body forward/up axes) less the robot's own acceleration:
    the wheel acceleration ``a_wheel`` (m/s^2, world horizontal, rotated into body axes
    with the previous estimate ``th_prev``) and the lever-arm terms of an IMU ``h`` (m)
    above the axle, ``h alpha`` forward and ``-h omega^2`` up (alpha rad/s^2, omega rad/s).
    What remains is gravity alone."""
    fx = acc_fwd - (a_wheel * math.cos(th_prev) + h * alpha)
    fz = acc_up - (a_wheel * math.sin(th_prev) - h * omega * omega)
    return fx, fz


@njit
def accel_angle(f_fwd: float, f_up: float) -> float:
    """Pitch (rad) of the gravity vector seen as a specific force (forward, up), m/s^2."""
    return math.atan2(-f_fwd, f_up)


@njit
def estimate(s: Any, p: Any) -> None:
    """The robot's estimator for one tick: encoders -> position, velocity, yaw; the
    accelerometer angle (compensated with KF_COMP); the Kalman step. Reads the sensor
    fields of state record ``s`` and writes its estimate fields (``kf_*``, ``p*``, ``x_h`` ...).

    Compensation compares like with like: the encoders' wheel acceleration is a second
    difference, centred one tick back, so the accelerometer is averaged over the last two
    samples and the gyro differenced over two ticks, both centred there too. (Compared
    with the latest accelerometer sample, the encoder estimate lags by a tick; that
    mismatch alone makes a torque chatter at half the loop rate grow.) The measurement
    is then one tick old, which is harmless at the filter's gain.
    """
    dt = p.dt
    if s.n_prev < 0.5:
        s.enc_l_prev = s.enc_l
        s.enc_r_prev = s.enc_r
    rad_per_count = 2.0 * math.pi / p.enc_cpr
    phi_l = s.enc_l * rad_per_count
    phi_r = s.enc_r * rad_per_count
    dphi_l = (s.enc_l - s.enc_l_prev) * rad_per_count
    dphi_r = (s.enc_r - s.enc_r_prev) * rad_per_count
    u = s.gyr_p
    rate = u - s.kf_b
    # Mean speed over the last period. The encoders see the wheel relative to the body:
    # add the body's own rotation back (gyro, trapezoidal mean over the period).
    rate_mid = 0.5 * (rate + (s.u_prev - s.kf_b)) if s.n_prev > 0.5 else rate
    v = p.m_r * (0.5 * (dphi_l + dphi_r) / dt + rate_mid)
    acc_x = s.acc_x
    acc_z = s.acc_z
    if p.m_imu_pitch != 0.0:
        # The IMU's mounting (MDL_IMU_PITCH) rotated out: the force in body axes.
        acc_x, acc_z = to_imu_axes(acc_x, acc_z, -p.m_imu_pitch)
    if p.comp > 0.5 and s.n_prev > 1.5:
        a_wheel = (v - s.v_prev) / dt
        alpha = (u - s.u_prev2) / (2.0 * dt)
        omega = s.u_prev - s.kf_b
        fx, fz = compensated_force(
            0.5 * (acc_x + s.acc_x_prev),
            0.5 * (acc_z + s.acc_z_prev),
            a_wheel,
            alpha,
            omega,
            s.kf_th,
            p.m_h,
        )
        # Encoder quantisation makes the second difference noisy (one count is
        # 11 um / dt^2); smooth before the angle is taken, not after, where the atan2
        # would turn the noise into a bias.
        s.fx_f += p.comp_beta * (fx - s.fx_f)
        s.fz_f += p.comp_beta * (fz - s.fz_f)
        z = accel_angle(s.fx_f, s.fz_f)
    else:
        a_wheel = 0.0
        s.fx_f = acc_x
        s.fz_f = acc_z
        z = accel_angle(acc_x, acc_z)
    th, b, p00, p01, p11, y, sv, _, _ = kf_step(
        s.kf_th, s.kf_b, s.p00, s.p01, s.p11, u, z, dt, p.q_angle, p.q_bias, p.r_meas
    )
    s.kf_th = th
    s.kf_b = b
    s.p00 = p00
    s.p01 = p01
    s.p11 = p11
    s.innov = y
    s.innov_s = sv
    s.z_acc = z
    s.u_gyr = u
    s.rate_h = u - b
    s.v_h = v
    s.v_prev = v
    s.a_h = a_wheel
    s.u_prev2 = s.u_prev if s.n_prev > 0.5 else u
    s.u_prev = u
    s.acc_x_prev = acc_x
    s.acc_z_prev = acc_z
    s.x_h = p.m_r * (0.5 * (phi_l + phi_r) + th)
    s.yaw_h = p.m_r * (phi_r - phi_l) / p.m_d
    s.yawd_h = p.m_r * (dphi_r - dphi_l) / (p.m_d * dt)
    # The plane position, dead reckoned on this tick's speed and yaw (yaw left
    # positive, 0 facing north, so east is to the right): LOCAL_POSITION_NED's x, y.
    s.pn_h += v * math.cos(s.yaw_h) * dt
    s.pe_h -= v * math.sin(s.yaw_h) * dt
    s.n_prev = min(s.n_prev + 1.0, 2.0)


def initial_covariance(p0_deg2: float = P0_DEFAULT) -> NDArray[np.float64]:
    """KF_P0 (deg^2) -> the filter's initial covariance, shape (2, 2), SI (rad^2 ...)."""
    _, _, p00, p01, p11 = boot_state(p0_deg2 * DEG2)
    return np.array([[p00, p01], [p01, p11]])
