"""Simulation over short windows (multiple shooting) with the simulator's own plant.

Each window starts from its own state (pitch, pitch rate, position, speed) and its own
gyro bias, free in the fit, and runs the plant of :mod:`sim_robot.model` tick by tick
(:func:`sim_robot.model.advance_plant`, the robot's integrator, RK4 at SIM_PHYS_HZ) under
the logged wheel torques, held over each period as the robot holds them. A window is
short (a quarter of a second by default): an inverted pendulum simulated open loop
diverges within a second, but over a window it follows the log, and the windows together
see the whole excitation.

The predicted sensors at each tick are what :mod:`sim_robot.sensors` reads: the gyro's
pitch rate plus the window's bias, the wheel angle relative to the body ``x / R - th``,
and the accelerometer's specific force (:func:`sim_robot.sensors.specific_force`, in the
IMU's axes: :func:`sim_robot.sensors.to_imu_axes`) under the torque of the period that
just ended.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from analysis._jit import njit
from sim_robot.model import advance_plant, derivative
from sim_robot.sensors import specific_force, to_imu_axes

#: Free values of a window: pitch (rad), pitch rate (rad/s), position (m), speed (m/s),
#: gyro bias (rad/s).
N_WINDOW_STATE = 5
#: Predicted channels per tick: gyro, wheel angle, accelerometer forward, up.
N_CHANNELS = 4


@njit
def _predict_window(
    prm: Any,
    st: Any,
    w: int,
    k0: int,
    length: int,
    x0: NDArray[np.float64],
    tq_l: NDArray[np.float64],
    tq_r: NDArray[np.float64],
    out: NDArray[np.float64],
) -> None:
    p = prm[0]
    s = st[w]
    s.th = x0[w, 0]
    s.thd = x0[w, 1]
    s.x = x0[w, 2]
    s.xd = x0[w, 3]
    bias = x0[w, 4]
    s.yaw = 0.0
    s.yawd = 0.0
    s.held = 0.0
    s.mot_en = 1.0
    s.push_t = 0.0
    s.push_f = 0.0
    prev = k0 - 1 if k0 > 0 else k0
    cl = tq_l[prev]
    cr = tq_r[prev]
    for j in range(length):
        k = k0 + j
        thdd, xdd, _, _, _ = derivative(p, s.th, s.thd, s.xd, 0.0, cl, cr, 1.0, 0.0)
        fx, fz = specific_force(s.th, s.thd, thdd, xdd, p.imu_h, p.g)
        if p.imu_pitch != 0.0:
            fx, fz = to_imu_axes(fx, fz, p.imu_pitch)
        out[w, j, 0] = s.thd + bias
        out[w, j, 1] = s.x / p.r - s.th
        out[w, j, 2] = fx
        out[w, j, 3] = fz
        cl = tq_l[k]
        cr = tq_r[k]
        s.cmd_l = cl
        s.cmd_r = cr
        advance_plant(s, p)


@njit
def predict(
    prm: Any,
    st: Any,
    starts: NDArray[np.int64],
    length: int,
    x0: NDArray[np.float64],
    tq_l: NDArray[np.float64],
    tq_r: NDArray[np.float64],
    out: NDArray[np.float64],
) -> None:
    """Predicted sensors of every window into ``out`` (n_windows, length, N_CHANNELS).

    ``prm``: a parameter record (ideal actuators: the torques are the applied ones);
    ``st``: scratch state records, one per window; ``starts``: each window's first row;
    ``x0``: each window's free values, shape (n_windows, N_WINDOW_STATE); ``tq_l``,
    ``tq_r``: the torque applied over the period from each row (N m).
    """
    # One thread: the fit's other work is numpy's, and a machine shared by many
    # processes runs a parallel loop slower than a plain one.
    for w in range(starts.shape[0]):
        _predict_window(prm, st, w, starts[w], length, x0, tq_l, tq_r, out)
