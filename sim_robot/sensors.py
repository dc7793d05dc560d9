"""Simulated sensors: accelerometer, gyro and quantised wheel encoders.

- Accelerometer: the true specific force at the IMU, SIM_IMU_H above the axle, in body
  axes (forward, up), so the robot's own acceleration corrupts the angle it gives:
  ``f_fwd = x'' cos(th) + h th'' - g sin(th)``, ``f_up = x'' sin(th) - h th'^2 + g cos(th)``.
  The acceleration is the one at the sampling instant, under the torque of the period
  that just ended. An IMU mounted pitched forward by SIM_IMU_PITCH reads that force in
  its own axes (:func:`to_imu_axes`), so its angle is the body's plus the offset.
- Gyro: pitch rate plus a bias (SIM_GYR_BIAS0 at power-on, random walk SIM_GYR_RW) plus
  white noise; yaw rate plus white noise.
- Encoders: the wheel's angle relative to the body (the encoder sits in the motor),
  quantised to SIM_ENC_CPR counts per revolution.

Noise samples come in from the caller (``nz``, standard normal, shape (N_NOISE,), in the
order of the ``NZ_*`` indices), drawn from a generator the caller owns; SIM_NOISE 0 turns
them off.
"""

from __future__ import annotations

import math
from typing import Any, Final

from sim_robot._jit import njit
from sim_robot.model import derivative

NZ_ACC_X: Final = 0
NZ_ACC_Z: Final = 1
NZ_GYRO_PITCH: Final = 2
NZ_GYRO_YAW: Final = 3
NZ_BIAS_WALK: Final = 4
#: Standard normal samples one control tick consumes.
N_NOISE: Final = 5

TWO_PI: Final = 2.0 * math.pi


@njit
def specific_force(
    th: float, thd: float, thdd: float, xdd: float, h: float, g: float
) -> tuple[float, float]:
    """Specific force (m/s^2) along the body's forward and up axes at height ``h`` (m)."""
    s = math.sin(th)
    c = math.cos(th)
    return xdd * c + h * thdd - g * s, xdd * s - h * thd * thd + g * c


@njit
def to_imu_axes(f_fwd: float, f_up: float, alpha: float) -> tuple[float, float]:
    """Body-axis specific force (forward, up) in the axes of an IMU pitched forward by
    ``alpha`` (rad); :func:`to_imu_axes` with ``-alpha`` turns it back."""
    ca = math.cos(alpha)
    sa = math.sin(alpha)
    return f_fwd * ca - f_up * sa, f_fwd * sa + f_up * ca


@njit
def encoder_counts(p: Any, th: float, x: float, yaw: float) -> tuple[int, int]:
    """Left and right encoder counts for pitch ``th`` (rad), position ``x`` (m), ``yaw`` (rad)."""
    phi_l = (x - 0.5 * p.d * yaw) / p.r - th
    phi_r = (x + 0.5 * p.d * yaw) / p.r - th
    scale = p.enc_cpr / TWO_PI
    return math.floor(phi_l * scale), math.floor(phi_r * scale)


@njit
def sample_sensors(s: Any, p: Any, nz: Any) -> None:
    """Read the sensors of state record ``s`` at this tick into its ``acc_*``, ``gyr_*`` and
    ``enc_*`` fields; advance the true gyro bias's random walk by one tick."""
    f_now = s.push_f if s.push_t > 0.0 else 0.0
    s.push_now = f_now
    if s.held > 0.5:
        thdd = 0.0
        xdd = 0.0
    else:
        thdd, xdd, _, _, _ = derivative(
            p, s.th, s.thd, s.xd, s.yawd, s.cmd_l, s.cmd_r, s.mot_en, f_now
        )
    fx, fz = specific_force(s.th, s.thd, thdd, xdd, p.imu_h, p.g)
    if p.imu_pitch != 0.0:
        fx, fz = to_imu_axes(fx, fz, p.imu_pitch)
    k = 1.0 if p.noise > 0.5 else 0.0
    s.acc_x = fx + k * p.acc_noise * nz[NZ_ACC_X]
    s.acc_z = fz + k * p.acc_noise * nz[NZ_ACC_Z]
    s.gbias += k * p.gyr_rw * math.sqrt(p.dt) * nz[NZ_BIAS_WALK]
    s.gyr_p = s.thd + s.gbias + k * p.gyr_noise * nz[NZ_GYRO_PITCH]
    s.gyr_y = s.yawd + k * p.gyr_noise * nz[NZ_GYRO_YAW]
    s.enc_l_prev = s.enc_l
    s.enc_r_prev = s.enc_r
    s.enc_l, s.enc_r = encoder_counts(p, s.th, s.x, s.yaw)
