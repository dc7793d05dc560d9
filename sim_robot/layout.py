"""Memory layout of the compiled core: parameter, state and telemetry records.

The core (``model``, ``motors``, ``sensors``, ``estimator``, ``controller``, ``modes``,
``tick``) is compiled with numba and works on numpy structured records:

- a *parameter record* (:data:`PARAM_DTYPE`, SI units, derived constants included),
  built once from :class:`~sim_robot.params.RobotParams` by :func:`pack_params`;
- a *state record* (:data:`STATE_DTYPE`) per robot: plant, sensors, filter, controller,
  mode machine and references;
- a *telemetry record* (:data:`TEL_DTYPE`) per control tick, whose columns are the
  dialect's BALANCE_STATE, BALANCE_TRUTH and BALANCE_SENSORS fields (:data:`TEL_FIELDS`).

numba's on-disk cache only notices edits to the file of the function it compiled, not
to the functions it calls in other files. The parameter record therefore carries a
field named after a hash of the core's sources (and of the contract's modules it compiles
in): any edit gives the compiled entry points a new signature, so stale machine code is
never loaded.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

import protocol.robot
from protocol.log.table import Telemetry
from protocol.messages import BalanceMode, StateFlags, SysidAxis
from protocol.robot.filter import DEG2, boot_state
from sim_robot.estimator import kf_noise_si
from sim_robot.params import RobotParams
from sim_robot.position_design import position_design

_CORE_MODULES: Final = (
    "_jit",
    "layout",
    "model",
    "motors",
    "sensors",
    "estimator",
    "controller",
    "modes",
    "tick",
    "lockstep",
    "chirp",
    "fence",
)

#: The contract's modules whose constants and functions the core compiles in.
_CONTRACT_MODULES: Final = ("modes", "filter")

#: The fence the state record holds (:mod:`sim_robot.fence`): circles and polygon edges.
FENCE_CIRCLES: Final = 8
FENCE_EDGES: Final = 128


def _source_tag() -> str:
    digest = hashlib.sha1()
    here = Path(__file__).parent
    contract = Path(protocol.robot.__file__).parent
    files = [here / f"{n}.py" for n in _CORE_MODULES]
    files += [contract / f"{n}.py" for n in _CONTRACT_MODULES]
    for path in files:
        try:
            digest.update(path.read_bytes())
        except OSError:
            digest.update(path.name.encode())
    return digest.hexdigest()[:12]


SOURCE_TAG: Final = _source_tag()

# Modes and flags as plain ints, the form the compiled code uses.
M_IDLE: Final = int(BalanceMode.IDLE)
M_STARTUP: Final = int(BalanceMode.STARTUP)
M_BALANCE: Final = int(BalanceMode.BALANCE)
M_DRIVE: Final = int(BalanceMode.DRIVE)
M_GOTO: Final = int(BalanceMode.GOTO)
M_PITCH: Final = int(BalanceMode.PITCH)
M_MANUAL: Final = int(BalanceMode.MANUAL)
M_FALLEN: Final = int(BalanceMode.FALLEN)
M_SYSID: Final = int(BalanceMode.SYSID)

# The reference a SYSID chirp goes to (BALANCE_SYSID_AXIS).
SID_PITCH: Final = int(SysidAxis.PITCH)
SID_POSITION: Final = int(SysidAxis.POSITION)
SID_YAW: Final = int(SysidAxis.YAW)

F_MOTORS_ON: Final = int(StateFlags.MOTORS_ON)
F_SATURATED: Final = int(StateFlags.SATURATED)
F_ACCEL_COMP: Final = int(StateFlags.ACCEL_COMPENSATED)
F_TURNING: Final = int(StateFlags.TURNING)
F_GCS_LOST: Final = int(StateFlags.GCS_LOST)

# Position reference kinds: follow a velocity target, or stop at a position target.
REF_VELOCITY: Final = 0
REF_POSITION: Final = 1
# Yaw reference kinds.
YAW_HOLD: Final = 0
YAW_ANGLE: Final = 1
YAW_RATE: Final = 2

DEG: Final = math.pi / 180.0

# ---------------------------------------------------------------- parameter record
_PARAM_FIELDS: Final = (
    # loop
    "dt",
    "n_sub",
    "h",
    "loop_rate",
    # backstepping, position, rotation
    "k1",
    "k2",
    "c1",
    "pos_kp",
    "pos_kd",
    "pos_mode",
    "pos_max_pitch",
    "pos_c",
    "pos_kg",
    "pos_vmax",
    "pos_vshrink",
    "pos_vkp",
    "pos_xkp",
    "pos_brake",
    "pos_ref_tc",
    "pos_obs_beta",
    "rot_kp",
    "rot_ki",
    "rot_kd",
    # filter (rad units)
    "q_angle",
    "q_bias",
    "r_meas",
    "comp",
    "comp_beta",
    # controller's model
    "m_mw",
    "m_mb",
    "m_r",
    "m_l",
    "m_d",
    "m_g",
    "m_h",
    "m_jb",
    "m_imu_pitch",
    "m_fric_v",
    "m_fric_c",
    "m_mot_db",
    "printed",
    # plant
    "mw",
    "mb",
    "r",
    "l",
    "d",
    "g",
    "jyaw",
    "floor",
    "imu_h",
    "push_h",
    "fric_v",
    "fric_c",
    "mot_db",
    "imu_pitch",
    # sensors
    "noise",
    "acc_noise",
    "gyr_noise",
    "gyr_rw",
    "enc_cpr",
    # motors
    "mot_model",
    "kt",
    "ra",
    "imax",
    "gear",
    "eff",
    "vsup",
    # shaping, failsafes
    "drv_speed",
    "drv_speed_max",
    "drv_accel",
    "trn_rate",
    "fs_tilt",
    "fs_gcs_timeout",
    "fs_man_timeout",
    "fs_upright",
    # fence: the action, the margin, the deceleration its speed limit plans with
    "fence_action",
    "fence_margin",
    "fence_brake",
    # derived plant constants
    "m11",
    "m22",
    "mbl",
    "mbgl",
    "yaw_gain",
    "yaw_tq",
    "jyaw0",
    "kturn",
    "tq_per_amp",
    "tq_per_volt",
    "tq_max",
    "ke_gear",
)

PARAM_DTYPE: Final = np.dtype(
    [(name, np.float64) for name in _PARAM_FIELDS] + [(f"src_{SOURCE_TAG}", np.float64)],
    align=True,
)


def pitch_inertia(mb_kg: float, l_m: float, jb_kgm2: float) -> float:
    """The body's pitch inertia about the axle, J_B + M_b L^2 (kg m^2); ``jb_kgm2`` 0 is the
    uniform rod's J_B = M_b L^2 / 3 (written as before, so the default is bit for bit
    today's plant)."""
    if jb_kgm2 <= 0.0:
        return 4.0 / 3.0 * mb_kg * l_m**2
    return jb_kgm2 + mb_kg * l_m**2


def substeps(params: RobotParams) -> int:
    """Physics substeps per control tick: the physics runs at SIM_PHYS_HZ or faster."""
    return max(1, math.ceil(params.sim_phys_hz / params.loop_rate_hz - 1e-9))


def pack_params(params: RobotParams) -> NDArray[np.void]:
    """The parameter record of ``params``: shape (1,), :data:`PARAM_DTYPE`, SI units."""
    p = params
    rec = np.zeros(1, PARAM_DTYPE)
    dt = 1.0 / p.loop_rate_hz
    n_sub = substeps(p)
    q_angle, q_bias, r_meas = kf_noise_si(p.kf_q_angle, p.kf_q_bias, p.kf_r)
    design = position_design(p)
    values: dict[str, float] = {
        "dt": dt,
        "n_sub": n_sub,
        "h": dt / n_sub,
        "loop_rate": p.loop_rate_hz,
        "k1": p.bal_k1,
        "k2": p.bal_k2,
        "c1": p.bal_c1,
        "pos_kp": p.pos_kp,
        "pos_kd": p.pos_kd,
        "pos_mode": p.pos_mode,
        "pos_max_pitch": p.pos_max_pitch_deg * DEG,
        # The speed-aware loop (POS_MODE 2): its derived design.
        "pos_c": design.point_height_m,
        "pos_kg": design.lean_accel_m_s2,
        "pos_vmax": design.speed_limit_m_s,
        "pos_vshrink": design.shrink_from_m_s,
        "pos_vkp": design.speed_kp_rad_s_m,
        "pos_xkp": design.position_kp_1_s,
        "pos_brake": design.brake_m_s2,
        "pos_ref_tc": design.reference_tc_s,
        "pos_obs_beta": dt / (design.observer_tc_s + dt),
        "rot_kp": p.rot_kp,
        "rot_ki": p.rot_ki,
        "rot_kd": p.rot_kd,
        "q_angle": q_angle,
        "q_bias": q_bias,
        "r_meas": r_meas,
        "comp": p.kf_comp,
        "comp_beta": dt / (p.kf_comp_tc_s + dt),
        "m_mw": p.mdl_mw_kg,
        "m_mb": p.mdl_mb_kg,
        "m_r": p.mdl_r_m,
        "m_l": p.mdl_l_m,
        "m_d": p.mdl_d_m,
        "m_g": p.mdl_g_m_s2,
        "m_h": p.mdl_imu_h_m,
        "m_jb": p.mdl_jb_kgm2,
        "m_imu_pitch": p.mdl_imu_pitch_deg * DEG,
        "m_fric_v": p.mdl_fric_v,
        "m_fric_c": p.mdl_fric_c_nm,
        "m_mot_db": p.mdl_mot_db_nm,
        "printed": p.mdl_printed,
        "mw": p.sim_mw_kg,
        "mb": p.sim_mb_kg,
        "r": p.sim_r_m,
        "l": p.sim_l_m,
        "d": p.sim_d_m,
        "g": p.sim_g_m_s2,
        "jyaw": p.sim_jyaw_kgm2,
        "floor": p.sim_floor_deg * DEG,
        "imu_h": p.sim_imu_h_m,
        "push_h": p.sim_push_h_m,
        "fric_v": p.sim_fric_v,
        "fric_c": p.sim_fric_c_nm,
        "mot_db": p.sim_mot_db_nm,
        "imu_pitch": p.sim_imu_pitch_deg * DEG,
        "noise": p.sim_noise,
        "acc_noise": p.sim_acc_noise,
        "gyr_noise": p.sim_gyr_noise,
        "gyr_rw": p.sim_gyr_rw,
        "enc_cpr": p.sim_enc_cpr,
        "mot_model": p.mot_model,
        "kt": p.mot_kt,
        "ra": p.mot_ra_ohm,
        "imax": p.mot_imax_a,
        "gear": p.mot_gear,
        "eff": p.mot_eff,
        "vsup": p.mot_vsup_v,
        "drv_speed": p.drv_speed_m_s,
        "drv_speed_max": p.drv_speed_max_m_s,
        "drv_accel": p.drv_accel_m_s2,
        "trn_rate": p.trn_rate_deg_s * DEG,
        "fs_tilt": p.fs_tilt_deg * DEG,
        "fs_gcs_timeout": p.fs_gcs_timeout_s,
        "fs_man_timeout": p.fs_man_timeout_s,
        "fs_upright": p.fs_upright_deg * DEG,
        "fence_action": p.fence_action,
        "fence_margin": p.fence_margin_m,
        # What the reference brakes at (DRV_ACCEL), no more than the speed-aware loop
        # plans to brake at (POS_BRAKE): the fence's stopping distance (sim_robot.fence).
        "fence_brake": min(p.drv_accel_m_s2, design.brake_m_s2)
        if p.pos_mode == 2
        else p.drv_accel_m_s2,
        # Mass matrix of the planar model (design notes section 1): J_B + M_b L^2.
        "m11": pitch_inertia(p.sim_mb_kg, p.sim_l_m, p.sim_jb_kgm2),
        "m22": p.sim_mb_kg + 3.0 * p.sim_mw_kg,
        "mbl": p.sim_mb_kg * p.sim_l_m,
        "mbgl": p.sim_mb_kg * p.sim_g_m_s2 * p.sim_l_m,
        # delta'' = yaw_gain (C_R - C_L), no wheel slip.
        "yaw_gain": 2.0
        * p.sim_d_m
        / (p.sim_r_m * (4.0 * p.sim_jyaw_kgm2 + 3.0 * p.sim_d_m**2 * p.sim_mw_kg)),
        # The turn (model's docstring): yaw'' = (yaw_tq (C_R - C_L) - ...) / (jyaw0 +
        # kturn sin^2 th), kturn = M_b L^2 + I1 - I3 with I1 the pitch inertia J_B.
        "yaw_tq": 0.5 * p.sim_d_m / p.sim_r_m,
        "jyaw0": p.sim_jyaw_kgm2 + 0.75 * p.sim_d_m**2 * p.sim_mw_kg,
        "kturn": pitch_inertia(p.sim_mb_kg, p.sim_l_m, p.sim_jb_kgm2) - p.sim_jyaw_kgm2,
        "tq_per_amp": p.mot_eff * p.mot_gear * p.mot_kt,
        "tq_per_volt": p.mot_eff * p.mot_gear * p.mot_kt / p.mot_ra_ohm,
        "tq_max": p.mot_eff * p.mot_gear * p.mot_kt * p.mot_imax_a,
        "ke_gear": p.mot_kt * p.mot_gear,
    }
    for name, value in values.items():
        rec[0][name] = value
    return rec


# ---------------------------------------------------------------- state record
_STATE_FIELDS: Final[list[tuple[Any, ...]]] = [
    # plant truth: pitch, position, yaw and their rates; held on the stand; true gyro bias
    ("th", np.float64),
    ("thd", np.float64),
    ("x", np.float64),
    ("xd", np.float64),
    ("yaw", np.float64),
    ("yawd", np.float64),
    # the axle's true position in the plane: north, east of the start (yaw 0 faces north)
    ("pn", np.float64),
    ("pe", np.float64),
    ("held", np.float64),
    ("gbias", np.float64),
    ("push_f", np.float64),
    ("push_t", np.float64),
    ("push_now", np.float64),
    # actuators: torque demand held over the period, mean torque applied, enable
    ("cmd_l", np.float64),
    ("cmd_r", np.float64),
    ("tq_l", np.float64),
    ("tq_r", np.float64),
    ("mot_en", np.float64),
    # the controller's demand per wheel before the motors' limits
    ("dem_l", np.float64),
    ("dem_r", np.float64),
    # raw sensors at this tick
    ("acc_x", np.float64),
    ("acc_z", np.float64),
    ("gyr_p", np.float64),
    ("gyr_y", np.float64),
    ("enc_l", np.int64),
    ("enc_r", np.int64),
    ("enc_l_prev", np.int64),
    ("enc_r_prev", np.int64),
    # estimator: Kalman state, covariance, diagnostics, measurement and input
    ("kf_th", np.float64),
    ("kf_b", np.float64),
    ("p00", np.float64),
    ("p01", np.float64),
    ("p11", np.float64),
    ("innov", np.float64),
    ("innov_s", np.float64),
    ("z_acc", np.float64),
    ("u_gyr", np.float64),
    ("rate_h", np.float64),
    ("v_h", np.float64),
    ("x_h", np.float64),
    ("a_h", np.float64),
    ("yaw_h", np.float64),
    ("yawd_h", np.float64),
    # the plane position dead reckoned from the encoders' speed and yaw (north, east)
    ("pn_h", np.float64),
    ("pe_h", np.float64),
    # estimator memory: previous samples for the differences, and how many there are
    ("v_prev", np.float64),
    ("u_prev", np.float64),
    ("u_prev2", np.float64),
    ("acc_x_prev", np.float64),
    ("acc_z_prev", np.float64),
    ("n_prev", np.float64),
    ("fx_f", np.float64),
    ("fz_f", np.float64),
    # start-up gyro calibration
    ("cal_sum", np.float64),
    ("cal_n", np.float64),
    # controller
    ("z1", np.float64),
    ("rot_i", np.float64),
    ("th_ref", np.float64),
    ("sat", np.float64),
    # speed-aware position loop: the torque-free point's speed estimate; the smoothed
    # reference (position, speed, acceleration) and the raw one it last saw
    ("pt_v_h", np.float64),
    ("rf_x", np.float64),
    ("rf_v", np.float64),
    ("rf_a", np.float64),
    ("rf_src_x", np.float64),
    ("rf_src_v", np.float64),
    # SYSID: the chirp's settings (SI), the hold it excites around, where it is now
    ("sid_axis", np.int64),
    ("sid_a", np.float64),
    ("sid_f0", np.float64),
    ("sid_f1", np.float64),
    ("sid_tin", np.float64),
    ("sid_trec", np.float64),
    ("sid_tout", np.float64),
    ("sid_tilt", np.float64),
    ("sid_x0", np.float64),
    ("sid_yaw0", np.float64),
    ("sid_t", np.float64),
    ("sid_el", np.float64),
    ("sid_freq", np.float64),
    ("sid_env", np.float64),
    ("sid_val", np.float64),
    # mode machine
    ("mode", np.int64),
    ("hold_left", np.int64),
    # position reference and its shaper
    ("x_ref", np.float64),
    ("v_ref", np.float64),
    ("ref_kind", np.int64),
    ("ref_x_tgt", np.float64),
    ("ref_v_tgt", np.float64),
    ("ref_vmax", np.float64),
    # yaw reference
    ("yaw_ref", np.float64),
    ("yaw_v", np.float64),
    ("yaw_kind", np.int64),
    ("yaw_tgt", np.float64),
    ("yaw_rmax", np.float64),
    # pitch mode reference, RF remote sticks
    ("pitch_cmd", np.float64),
    ("man_x", np.float64),
    ("man_r", np.float64),
    ("man_age", np.float64),  # s since the last MANUAL_CONTROL
    # ground-station link: armed by a first heartbeat, continuous, age, lost
    ("gcs_armed", np.float64),
    ("gcs_cont", np.float64),
    ("gcs_age", np.float64),
    ("gcs_lost", np.float64),
    # the fence kept (sim_robot.fence): circles (north, east, radius m) and the edges of
    # its polygons (north, east of each end, m; the polygon each belongs to), in use
    # ``fc_n`` and ``fe_n`` of them, ``fp_n`` polygons
    ("fc_n", np.int64),
    ("fc", np.float64, (FENCE_CIRCLES, 3)),
    ("fe_n", np.int64),
    ("fp_n", np.int64),
    ("fe", np.float64, (FENCE_EDGES, 4)),
    ("fe_poly", np.int64, (FENCE_EDGES,)),
    # the fence this tick: room ahead and behind before the edge (m), the clearance
    # inside the edge (m, negative beyond it), whether the robot is outside the fence,
    # whether a motion presses against the edge; the latches (held at the edge, found
    # outside), the events raised and those of them asking for a return
    ("fn_ahead", np.float64),
    ("fn_behind", np.float64),
    ("fn_clear", np.float64),
    ("fn_out", np.float64),
    ("fn_press", np.float64),
    ("fn_held", np.float64),
    ("fn_breach", np.float64),
    ("fn_events", np.int64),
    ("fn_returns", np.int64),
    # bookkeeping: ticks since boot, events raised, release and fall ticks, worst tilt
    ("tick", np.int64),
    ("n_ev", np.int64),
    ("release_tick", np.int64),
    ("fell_tick", np.int64),
    ("max_abs_th", np.float64),
    ("status", np.int64),
]

STATE_DTYPE: Final = np.dtype(_STATE_FIELDS, align=True)


#: The filter's fields of the state record, in :func:`protocol.robot.filter.boot_state`'s order.
_FILTER_FIELDS: Final = ("kf_th", "kf_b", "p00", "p01", "p11")


def boot_filter(st: Any, params: RobotParams) -> None:
    """Restart the filter of state record(s) ``st`` as at boot: angle 0, bias 0,
    covariance KF_P0 I (deg^2, stored in rad^2): :func:`protocol.robot.filter.boot_state`."""
    for name, value in zip(_FILTER_FIELDS, boot_state(params.kf_p0 * DEG2), strict=True):
        st[name] = value


def new_state(
    params: RobotParams, theta0_rad: float, x0_m: float, *, held: bool = True, n: int = 1
) -> NDArray[np.void]:
    """``n`` robot states at power-on: pitch ``theta0_rad``, position ``x0_m``, at rest.

    The robot faces north (yaw 0), so its plane position starts at ``x0_m`` north; the
    dead-reckoned one starts at 0, as the encoders do.

    The Kalman filter starts from its boot state (:func:`boot_filter`); the robot is on its
    stand (``held``) until balance releases it.
    """
    st = np.zeros(n, STATE_DTYPE)
    st["th"] = theta0_rad
    st["x"] = x0_m
    st["pn"] = x0_m
    st["held"] = 1.0 if held else 0.0
    st["gbias"] = params.sim_gyr_bias0
    boot_filter(st, params)
    st["mode"] = M_IDLE
    st["release_tick"] = -1
    st["fell_tick"] = -1
    return st


# ---------------------------------------------------------------- telemetry record
#: Message name -> [(dialect field, telemetry column, dtype)], in the dialect's field order.
TEL_FIELDS: Final[dict[str, list[tuple[str, str, Any]]]] = {
    "BALANCE_STATE": [
        ("time_usec", "time_usec", np.uint64),
        ("accel_pitch", "s_accel_pitch", np.float64),
        ("gyro_rate", "s_gyro_rate", np.float64),
        ("pitch", "s_pitch", np.float64),
        ("pitch_rate", "s_pitch_rate", np.float64),
        ("gyro_bias", "s_gyro_bias", np.float64),
        ("cov_angle", "s_cov_angle", np.float64),
        ("cov_angle_bias", "s_cov_angle_bias", np.float64),
        ("cov_bias", "s_cov_bias", np.float64),
        ("innovation", "s_innovation", np.float64),
        ("innovation_var", "s_innovation_var", np.float64),
        ("pitch_ref", "s_pitch_ref", np.float64),
        ("x", "s_x", np.float64),
        ("x_ref", "s_x_ref", np.float64),
        ("velocity", "s_velocity", np.float64),
        ("yaw", "s_yaw", np.float64),
        ("yaw_ref", "s_yaw_ref", np.float64),
        ("torque_left", "s_torque_left", np.float64),
        ("torque_right", "s_torque_right", np.float64),
        ("mode", "s_mode", np.uint8),
        ("flags", "s_flags", np.uint8),
        ("torque_demand_left", "s_torque_demand_left", np.float64),
        ("torque_demand_right", "s_torque_demand_right", np.float64),
        ("north", "s_north", np.float64),
        ("east", "s_east", np.float64),
    ],
    "BALANCE_TRUTH": [
        ("time_usec", "time_usec", np.uint64),
        ("theta", "t_theta", np.float64),
        ("theta_dot", "t_theta_dot", np.float64),
        ("x", "t_x", np.float64),
        ("x_dot", "t_x_dot", np.float64),
        ("yaw", "t_yaw", np.float64),
        ("yaw_rate", "t_yaw_rate", np.float64),
        ("gyro_bias", "t_gyro_bias", np.float64),
        ("push_force", "t_push_force", np.float64),
        ("north", "t_north", np.float64),
        ("east", "t_east", np.float64),
    ],
    "BALANCE_SENSORS": [
        ("time_usec", "time_usec", np.uint64),
        ("accel_x", "n_accel_x", np.float64),
        ("accel_z", "n_accel_z", np.float64),
        ("gyro_pitch", "n_gyro_pitch", np.float64),
        ("gyro_yaw", "n_gyro_yaw", np.float64),
        ("enc_left", "n_enc_left", np.int32),
        ("enc_right", "n_enc_right", np.int32),
    ],
    "BALANCE_SYSID": [
        ("time_usec", "time_usec", np.uint64),
        ("elapsed", "x_elapsed", np.float64),
        ("frequency", "x_frequency", np.float64),
        ("envelope", "x_envelope", np.float64),
        ("injected", "x_injected", np.float64),
        ("axis", "x_axis", np.uint8),
    ],
}

#: Messages of :data:`TEL_FIELDS` that only the ticks in a mode carry (message -> mode).
TEL_ONLY_IN_MODE: Final[dict[str, int]] = {"BALANCE_SYSID": M_SYSID}


def _tel_dtype() -> np.dtype[Any]:
    columns: dict[str, Any] = {}
    for fields in TEL_FIELDS.values():
        for _, column, dtype in fields:
            columns.setdefault(column, dtype)
    return np.dtype(list(columns.items()), align=True)


TEL_DTYPE: Final = _tel_dtype()

def split_telemetry(tel: NDArray[np.void]) -> Telemetry:
    """Telemetry records (shape (n,), :data:`TEL_DTYPE`) -> per-message columns (one row
    per control tick, or per tick in its mode for :data:`TEL_ONLY_IN_MODE`'s;
    :data:`protocol.log.Telemetry`, the shape a log's tables give too).

    Floats stay float64 (the link rounds them to float32; the lockstep run keeps them
    exact, so a re-filter reproduces the estimate bit for bit).
    """
    out: Telemetry = {}
    for message, fields in TEL_FIELDS.items():
        rows = tel
        if message in TEL_ONLY_IN_MODE:
            rows = tel[tel["s_mode"] == TEL_ONLY_IN_MODE[message]]
        out[message] = {
            field: np.ascontiguousarray(rows[column], dtype=dtype)
            for field, column, dtype in fields
        }
    return out


def concat_telemetry(parts: list[Telemetry]) -> Telemetry:
    """Join telemetry chunks in time order (columns concatenated message by message)."""
    if not parts:
        return split_telemetry(np.zeros(0, TEL_DTYPE))
    return {
        message: {field: np.concatenate([p[message][field] for p in parts]) for field in columns}
        for message, columns in parts[0].items()
    }
