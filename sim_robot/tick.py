"""One control tick: the one function that owns the robot's behaviour.

A tick at time t_k = k / LOOP_RATE:

1. sensors read the plant at t_k (the accelerometer under the torque of the period
   that just ended);
2. the estimator (encoders, compensated accelerometer angle, Kalman step);
3. the mode machine (GCS watchdog, tilt failsafe, start-up hold, reference shaping);
4. the controller sets the wheel torque demands;
5. the telemetry row of t_k is written (truth, sensors, estimate, references);
6. the plant is integrated to t_{k+1} under those demands (n_sub RK4 steps), and the
   mean torque applied is added to the row.

The lockstep simulator calls it in a compiled loop, the real-time robot through
``Robot.run(1)`` from its timer, and tests directly.
"""

from __future__ import annotations

from typing import Any

from sim_robot._jit import njit
from sim_robot.controller import control
from sim_robot.estimator import estimate
from sim_robot.layout import (
    F_ACCEL_COMP,
    F_GCS_LOST,
    F_MOTORS_ON,
    F_SATURATED,
    F_TURNING,
)
from sim_robot.model import advance_plant
from sim_robot.modes import update_modes
from sim_robot.sensors import sample_sensors


@njit
def _flags(s: Any, p: Any) -> int:
    f = 0
    if s.mot_en > 0.5:
        f |= F_MOTORS_ON
    if s.sat > 0.5:
        f |= F_SATURATED
    if p.comp > 0.5:
        f |= F_ACCEL_COMP
    if s.yaw_v != 0.0:
        f |= F_TURNING
    if s.gcs_lost > 0.5:
        f |= F_GCS_LOST
    return f


@njit
def write_row(r: Any, s: Any, p: Any) -> None:
    """Copy this tick's state into telemetry record ``r`` (dialect fields, SI units)."""
    r.time_usec = (s.tick * 1_000_000) // int(p.loop_rate)
    r.s_accel_pitch = s.z_acc
    r.s_gyro_rate = s.u_gyr
    r.s_pitch = s.kf_th
    r.s_pitch_rate = s.rate_h
    r.s_gyro_bias = s.kf_b
    r.s_cov_angle = s.p00
    r.s_cov_angle_bias = s.p01
    r.s_cov_bias = s.p11
    r.s_innovation = s.innov
    r.s_innovation_var = s.innov_s
    r.s_pitch_ref = s.th_ref
    r.s_x = s.x_h
    r.s_x_ref = s.x_ref
    r.s_velocity = s.v_h
    r.s_yaw = s.yaw_h
    r.s_yaw_ref = s.yaw_ref
    r.s_north = s.pn_h
    r.s_east = s.pe_h
    r.s_mode = s.mode
    r.s_flags = s.status
    r.s_torque_demand_left = s.dem_l
    r.s_torque_demand_right = s.dem_r
    r.t_theta = s.th
    r.t_theta_dot = s.thd
    r.t_x = s.x
    r.t_x_dot = s.xd
    r.t_yaw = s.yaw
    r.t_yaw_rate = s.yawd
    r.t_gyro_bias = s.gbias
    r.t_push_force = s.push_now
    r.t_north = s.pn
    r.t_east = s.pe
    r.n_accel_x = s.acc_x
    r.n_accel_z = s.acc_z
    r.n_gyro_pitch = s.gyr_p
    r.n_gyro_yaw = s.gyr_y
    r.n_enc_left = s.enc_l
    r.n_enc_right = s.enc_r
    r.x_elapsed = s.sid_el
    r.x_frequency = s.sid_freq
    r.x_envelope = s.sid_env
    r.x_injected = s.sid_val
    r.x_axis = s.sid_axis


@njit
def tick_control(s: Any, p: Any, nz: Any, ev: Any) -> None:
    """Steps 1-4 of a tick on state record ``s``: sensors, estimate, modes, control.

    ``nz``: standard normal samples, shape (N_NOISE,) (ignored with SIM_NOISE 0);
    ``ev``: event rows, shape (cap, 4). The state is then what the tick's telemetry row
    shows (:func:`write_row`), until :func:`tick_plant` ends the tick.
    """
    sample_sensors(s, p, nz)
    estimate(s, p)
    update_modes(s, p, ev)
    control(s, p)
    s.status = _flags(s, p)


@njit
def tick_plant(s: Any, p: Any) -> None:
    """Step 6 of a tick: the plant to the next tick, the worst tilt, the tick count."""
    advance_plant(s, p)
    if s.release_tick >= 0:
        a = abs(s.th)
        if a > s.max_abs_th:
            s.max_abs_th = a
    s.tick += 1


@njit
def tick(s: Any, p: Any, nz: Any, ev: Any, tel: Any, k: int) -> None:
    """Run one control tick on state record ``s`` with parameter record ``p``.

    ``nz``: standard normal samples, shape (N_NOISE,) (ignored with SIM_NOISE 0);
    ``ev``: event rows, shape (cap, 4); ``tel``: telemetry records, written at row ``k``
    when 0 <= k < len(tel).
    """
    tick_control(s, p, nz, ev)
    record = 0 <= k < tel.shape[0]
    if record:
        write_row(tel[k], s, p)
    tick_plant(s, p)
    if record:
        r = tel[k]
        r.s_torque_left = s.tq_l
        r.s_torque_right = s.tq_r
