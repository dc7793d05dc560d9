"""The robot's parameters as every robot implements them: the contract's declaration.

Every field of :class:`ContractParams` is a MAVLink parameter made with
:func:`protocol.params.param`: its name (ArduPilot style, at most 16 characters), default,
unit, range and description feed the parameter protocol, ``sim params``, ``--set``, the
ground station's listings and checks, and the log's metadata. Every field is validated
against its declaration on construction, however the table is built
(:func:`protocol.params.from_values`, the constructor, ``dataclasses.replace``), so an
invalid table cannot exist; so are the relations between parameters.

A real robot's firmware implements this table alone. The simulator's table
(:class:`sim_robot.params.RobotParams`) is a declared extension of it: a subclass that
adds what only a simulator has (the ``SIM_`` plant and sensors, ``MOT_MODEL``'s ideal
actuators, ``TEL_TRUTH_HZ`` for BALANCE_TRUTH).

Groups:

- ``BAL_`` backstepping balance law, eqs. (20)-(31), Table IV gains.
- ``POS_`` PD position loop (cascade onto the pitch reference, or the paper's additive
  torque form); ``ROT_`` PI rotation loop (plus the damping a frictionless model needs).
- ``KF_`` the tilt Kalman filter, in the paper's units (degrees), and its start-up hold
  and acceleration compensation (:mod:`protocol.robot.filter`: its defaults, its boot state).
- ``MDL_`` the model the controller believes; ``MOT_`` the motors, the driver and the
  supply.
- ``DRV_``/``TRN_`` reference shaping, ``FS_`` failsafes, ``LOOP_RATE``, ``TEL_`` rates.
- ``SID_`` the SYSID mode's chirp (ArduPilot's SystemId names): the defaults of
  MAV_CMD_BALANCE_SYSID's parameters, and its abort margin.
- ``MIS_`` missions: the start point's latitude, longitude and altitude (the origin of
  items planned in a global frame, :mod:`protocol.robot.mission`) and the default
  acceptance radius; ``FENCE_`` what the robot does at the fence's edge, and how far
  inside the fence that edge is (the fence itself comes by the mission protocol).

Parameters that only take effect when the robot restarts (:data:`CONTRACT_RESTART_PARAMS`):
``LOOP_RATE``, which sizes the loop, ``KF_P0``, the filter's start, and the scales that
turn wheel angle into position and yaw (``MDL_R``, ``MDL_D``). A live change of one of
those would leave state measured on the old scale (the position and yaw references)
against new readings: a one-tick jump of the speed, position or yaw estimate, and a
torque spike. Every other one can change while the robot runs.
"""

from __future__ import annotations

import dataclasses
import numbers
from dataclasses import dataclass
from typing import Final

from protocol.errors import ParamError
from protocol.params import ParamSpec, param, specs_of

#: The contract's parameters read only when the robot starts; a live change waits for a
#: restart.
CONTRACT_RESTART_PARAMS: Final[frozenset[str]] = frozenset(
    {
        "LOOP_RATE",
        "KF_P0",
        # Odometry scales: the state holds positions and yaw on them.
        "MDL_R",
        "MDL_D",
    }
)


@dataclass(frozen=True)
class ContractParams:
    """The parameters every robot implements (controller, filter, motors, modes,
    failsafes, telemetry rates).

    Field names carry the unit; the MAVLink name, range and meaning are in each field's
    declaration (:data:`CONTRACT_SPECS`).
    """

    # --- Backstepping balance controller (eqs. 20-31, Table IV) ---
    bal_k1: float = param(
        "BAL_K1", 110.5, "1/s", 0.01, 1000.0, "Backstepping gain k1 on the pitch error e1"
    )
    bal_k2: float = param(
        "BAL_K2", 21.4, "1/s", 0.0, 1000.0, "Backstepping gain k2 on the rate error e2"
    )
    bal_c1: float = param(
        "BAL_C1", 3.0, "1/s^2", 0.0, 1000.0, "Backstepping gain c1 on the pitch error integral z1"
    )

    # --- Position loop ---
    pos_kp: float = param(
        "POS_KP",
        60.0,
        "deg/m",
        0.0,
        1000.0,
        "Position P gain (POS_MODE 0, 1): deg of pitch reference per m (cascade), N.m per m"
        " (additive)",
    )
    pos_kd: float = param(
        "POS_KD",
        7.5,
        "deg.s/m",
        0.0,
        1000.0,
        "Position D gain (POS_MODE 0, 1): deg per m/s (cascade), N.m per m/s (additive)",
    )
    pos_mode: int = param(
        "POS_MODE",
        2,
        "enum",
        0,
        2,
        "Position loop form: 0 additive torque (paper), 1 cascade onto the pitch reference,"
        " 2 speed-aware cascade",
        kind="int",
    )
    pos_max_pitch_deg: float = param(
        "POS_MAX_PITCH",
        10.0,
        "deg",
        0.5,
        30.0,
        "Cascades: clip of the pitch reference the position loop may ask for",
    )
    pos_spd_frac: float = param(
        "POS_SPD_FRAC",
        0.65,
        "fraction",
        0.1,
        0.95,
        "Speed-aware: speed limit, share of the motors' no-load speed at MOT_VSUP (0.86 m/s)",
    )
    pos_spd_kp: float = param(
        "POS_SPD_KP",
        0.0,
        "deg.s/m",
        0.0,
        1000.0,
        "Speed-aware: pitch reference per m/s of speed error; 0: POS_MAX_PITCH per speed"
        " limit (11.7)",
    )
    pos_x_kp: float = param(
        "POS_X_KP",
        0.0,
        "1/s",
        0.0,
        100.0,
        "Speed-aware: speed reference per m of position error; 0: half the speed loop's"
        " bandwidth (0.78)",
    )
    pos_brake_m_s2: float = param(
        "POS_BRAKE",
        0.0,
        "m/s^2",
        0.0,
        20.0,
        "Speed-aware: deceleration planned to a position target; 0: half what POS_MAX_PITCH"
        " gives (0.67)",
    )
    pos_lim_thr: float = param(
        "POS_LIM_THR",
        0.6,
        "fraction",
        0.0,
        0.99,
        "Speed-aware: share of the speed limit beyond which the lean towards more speed"
        " shrinks, to 0 at the limit",
    )
    pos_ref_tc_s: float = param(
        "POS_REF_TC",
        0.0,
        "s",
        0.0,
        5.0,
        "Speed-aware: smoothing of a shaped reference; 0: 1.5 / the wheels' reverse-motion"
        " zero (0.33)",
    )

    # --- Rotation loop ---
    rot_kp: float = param(
        "ROT_KP", 47.5, "N.m/rad", 0.0, 1000.0, "Rotation P gain on the yaw error"
    )
    rot_ki: float = param(
        "ROT_KI", 5.0, "N.m/rad/s", 0.0, 1000.0, "Rotation I gain on the yaw error integral"
    )
    rot_kd: float = param(
        "ROT_KD",
        2.0,
        "N.m.s/rad",
        0.0,
        100.0,
        "Rotation damping on the yaw rate error (the model has no tyre scrub to damp yaw)",
    )

    # --- Kalman filter (the paper's units: degrees) ---
    kf_q_angle: float = param(
        "KF_Q_ANGLE", 0.001, "deg^2/s", 1e-9, 10.0, "Filter process noise of the angle"
    )
    kf_q_bias: float = param(
        "KF_Q_BIAS", 0.004, "deg^2/s^3", 1e-9, 10.0, "Filter process noise of the gyro bias"
    )
    kf_r: float = param(
        "KF_R", 0.15, "deg^2", 1e-9, 100.0, "Filter measurement noise of the accelerometer angle"
    )
    kf_p0: float = param(
        "KF_P0", 1.0, "deg^2", 0.0, 1000.0, "Initial filter covariance (times the identity)"
    )
    kf_comp: int = param(
        "KF_COMP",
        1,
        "bool",
        0,
        1,
        "Remove the robot's own acceleration (encoders, gyro lever arm) from the accelerometer",
        kind="int",
    )
    kf_comp_tc_s: float = param(
        "KF_COMP_TC",
        0.01,
        "s",
        0.0,
        0.1,
        "Low-pass time constant on the compensated specific force (encoder quantisation)",
    )
    kf_hold_s: float = param(
        "KF_HOLD",
        1.0,
        "s",
        0.0,
        10.0,
        "Start-up hold: motors off while the filter converges and the gyro bias is averaged",
    )

    # --- The controller's model of the robot (Table III) ---
    mdl_mw_kg: float = param("MDL_MW", 0.5, "kg", 0.01, 50.0, "Model: mass of one wheel")
    mdl_mb_kg: float = param("MDL_MB", 7.0, "kg", 0.1, 500.0, "Model: mass of the body")
    mdl_r_m: float = param("MDL_R", 0.07, "m", 0.01, 1.0, "Model: wheel radius")
    mdl_l_m: float = param("MDL_L", 0.3, "m", 0.01, 3.0, "Model: axle to body centre of mass")
    mdl_d_m: float = param("MDL_D", 0.41, "m", 0.05, 3.0, "Model: distance between the wheels")
    mdl_g_m_s2: float = param("MDL_G", 9.8, "m/s^2", 1.0, 30.0, "Model: gravity")
    mdl_imu_h_m: float = param(
        "MDL_IMU_H", 0.15, "m", -1.0, 1.0, "Model: IMU height above the axle"
    )
    mdl_jb_kgm2: float = param(
        "MDL_JB",
        0.0,
        "kg.m^2",
        0.0,
        100.0,
        "Model: body pitch inertia about its centre of mass; 0: MDL_MB MDL_L^2 / 3",
    )
    mdl_imu_pitch_deg: float = param(
        "MDL_IMU_PITCH",
        0.0,
        "deg",
        -30.0,
        30.0,
        "Model: IMU mounting pitch (forward +), rotated out of the accelerometer",
    )
    mdl_fric_v: float = param(
        "MDL_FRIC_V",
        0.0,
        "N.m.s/rad",
        0.0,
        10.0,
        "Model: viscous drivetrain friction per wheel, added to the torque demand",
    )
    mdl_fric_c_nm: float = param(
        "MDL_FRIC_C",
        0.0,
        "N.m",
        0.0,
        10.0,
        "Model: Coulomb drivetrain friction per wheel, added to the torque demand",
    )
    mdl_mot_db_nm: float = param(
        "MDL_MOT_DB",
        0.0,
        "N.m",
        0.0,
        10.0,
        "Model: motor deadband per wheel, added to a non-zero torque demand",
    )
    mdl_printed: int = param(
        "MDL_PRINTED",
        0,
        "bool",
        0,
        1,
        "Controller uses the paper's printed f1, f2, g1 (1) or the correct model (0)",
        kind="int",
    )

    # --- Motors and driver ---
    mot_kt: float = param(
        "MOT_KT",
        0.0637,
        "N.m/A",
        0.001,
        10.0,
        "Motor torque constant (= back-EMF constant, V.s/rad)",
    )
    mot_ra_ohm: float = param("MOT_RA", 2.67, "ohm", 0.01, 100.0, "Motor armature resistance")
    mot_imax_a: float = param("MOT_IMAX", 4.5, "A", 0.1, 100.0, "Driver current limit per motor")
    mot_gear: float = param("MOT_GEAR", 20.0, "ratio", 1.0, 1000.0, "Gear ratio, motor to wheel")
    mot_eff: float = param("MOT_EFF", 0.8, "fraction", 0.1, 1.0, "Gear efficiency")
    mot_vsup_v: float = param("MOT_VSUP", 24.0, "V", 1.0, 100.0, "Supply voltage")

    # --- Reference shaping ---
    drv_speed_m_s: float = param(
        "DRV_SPEED", 0.3, "m/s", 0.01, 3.0, "Default drive/goto speed (and manual full stick)"
    )
    drv_speed_max_m_s: float = param(
        "DRV_SPEED_MAX",
        0.8,
        "m/s",
        0.05,
        3.0,
        "Largest speed a command may ask for; pitch-mode speed guard",
    )
    drv_accel_m_s2: float = param(
        "DRV_ACCEL", 0.5, "m/s^2", 0.01, 10.0, "Acceleration limit of the position reference"
    )
    trn_rate_deg_s: float = param(
        "TRN_RATE", 45.0, "deg/s", 1.0, 720.0, "Default turn rate (and manual full stick)"
    )

    # --- Failsafes ---
    fs_tilt_deg: float = param(
        "FS_TILT", 45.0, "deg", 5.0, 89.0, "Tilt beyond which the motors are cut (fallen)"
    )
    fs_gcs_timeout_s: float = param(
        "FS_GCS_TIMEOUT",
        3.0,
        "s",
        # Heartbeats come at 1 Hz: a shorter timeout would trip between two of them.
        1.5,
        60.0,
        "Ground-station silence after which driving stops and balance holds",
    )
    fs_man_timeout_s: float = param(
        "FS_MAN_TIMEOUT",
        1.0,
        "s",
        # A remote streams MANUAL_CONTROL at 10-50 Hz: a few frames lost must not trip it.
        0.2,
        60.0,
        "MANUAL mode: remote silence (no MANUAL_CONTROL) after which the robot stops and holds",
    )
    fs_upright_deg: float = param(
        "FS_UPRIGHT",
        10.0,
        "deg",
        1.0,
        45.0,
        "How upright a fallen robot must be before balance is accepted",
    )

    # --- System identification (SYSID mode; ArduPilot's SystemId names) ---
    sid_axis: int = param(
        "SID_AXIS",
        1,
        "enum",
        1,
        3,
        "SYSID: reference the chirp is added to: 1 pitch, 2 position, 3 yaw",
        kind="int",
    )
    sid_magnitude: float = param(
        "SID_MAGNITUDE",
        2.0,
        "deg or m",
        0.0,
        45.0,
        "SYSID: chirp amplitude, deg of pitch or yaw, m of position",
    )
    sid_f_start_hz: float = param(
        "SID_F_START_HZ", 0.2, "Hz", 0.01, 50.0, "SYSID: frequency at the sweep's start"
    )
    sid_f_stop_hz: float = param(
        "SID_F_STOP_HZ", 8.0, "Hz", 0.01, 50.0, "SYSID: frequency at the sweep's end"
    )
    sid_t_fade_in_s: float = param(
        "SID_T_FADE_IN",
        2.0,
        "s",
        0.0,
        60.0,
        "SYSID: time to full amplitude, at the start frequency",
    )
    sid_t_rec_s: float = param(
        "SID_T_REC", 40.0, "s", 0.1, 600.0, "SYSID: duration of the logarithmic sweep"
    )
    sid_t_fade_out_s: float = param(
        "SID_T_FADE_OUT", 2.0, "s", 0.0, 60.0, "SYSID: time back to zero, at the stop frequency"
    )
    sid_tilt_max_deg: float = param(
        "SID_TILT_MAX",
        15.0,
        "deg",
        1.0,
        89.0,
        "SYSID: tilt of the estimate beyond which the chirp is aborted and balance holds",
    )

    # --- Loop and telemetry ---
    loop_rate_hz: int = param(
        "LOOP_RATE",
        200,
        "Hz",
        100,
        1000,
        "Control loop rate: sensors, filter, controller",
        kind="int",
    )
    tel_state_hz: float = param(
        "TEL_STATE_HZ", 0.0, "Hz", 0.0, 1000.0, "BALANCE_STATE rate (0: the loop rate)"
    )
    tel_sens_hz: float = param(
        "TEL_SENS_HZ", 0.0, "Hz", 0.0, 1000.0, "BALANCE_SENSORS rate (0: off)"
    )
    tel_att_hz: float = param(
        "TEL_ATT_HZ",
        10.0,
        "Hz",
        0.0,
        100.0,
        "ATTITUDE, LOCAL_POSITION_NED and SYS_STATUS rate (0: off)",
    )
    tel_line_rate_bps: float = param(
        "TEL_LINE_RATE",
        0.0,
        "B/s",
        0.0,
        1e7,
        "The line's bytes/s each way where the robot cannot know it (a radio bridge on"
        " UDP); streams are slowed to fit. 0: none. A serial baud/10 also gives it; the"
        " lower wins",
    )

    # --- Missions ---
    mis_origin_lat_deg: float = param(
        "MIS_ORIGIN_LAT",
        0.0,
        "deg",
        -90.0,
        90.0,
        "Latitude of the start point, about which missions in latitude and longitude are"
        " placed (flat earth)",
    )
    mis_origin_lon_deg: float = param(
        "MIS_ORIGIN_LON",
        0.0,
        "deg",
        -180.0,
        180.0,
        "Longitude of the start point (HOME_POSITION, GPS_GLOBAL_ORIGIN)",
    )
    mis_origin_alt_m: float = param(
        "MIS_ORIGIN_ALT", 0.0, "m", -1000.0, 10000.0, "Altitude of the start point (AMSL)"
    )
    mis_accept_m: float = param(
        "MIS_ACCEPT",
        0.05,
        "m",
        0.01,
        5.0,
        "Acceptance radius of a waypoint whose item gives none (NAV_WAYPOINT param2 0)",
    )

    # --- Fence (the zones of mission_type 1, kept while the robot moves) ---
    fence_action: int = param(
        "FENCE_ACTION",
        1,
        "enum",
        1,
        2,
        "What the robot does when the fence stops it at its edge or finds it outside:"
        " 1 hold balance there, 2 return to the start",
        kind="int",
    )
    fence_margin_m: float = param(
        "FENCE_MARGIN",
        0.3,
        "m",
        0.0,
        10.0,
        "How far inside the fence the robot stops: the edge its speed is limited by,"
        " covering its overshoot and the dead reckoning's error",
    )

    def __post_init__(self) -> None:
        # Each field against its declaration, whoever built the table, an extension's
        # fields too: the robot's code trusts these values (a NaN gain would turn the
        # simulator's whole state NaN).
        for f in dataclasses.fields(self):
            if "param" not in f.metadata:
                continue
            spec: ParamSpec = f.metadata["param"]
            raw = getattr(self, f.name)
            if not isinstance(raw, numbers.Real):
                raise ParamError(f"{spec.name}: {raw!r} is not a number")
            value = spec.check(float(raw))
            object.__setattr__(self, f.name, int(value) if spec.kind == "int" else value)
        # Ranges are per parameter; these relations span two of them.
        if self.fs_upright_deg > self.fs_tilt_deg:
            raise ParamError(
                f"FS_UPRIGHT {self.fs_upright_deg:g} deg must not exceed"
                f" FS_TILT {self.fs_tilt_deg:g} deg"
            )
        if self.drv_speed_m_s > self.drv_speed_max_m_s:
            raise ParamError(
                f"DRV_SPEED {self.drv_speed_m_s:g} m/s must not exceed DRV_SPEED_MAX"
                f" {self.drv_speed_max_m_s:g} m/s"
            )


#: The contract's declarations, in the order a robot lists them.
CONTRACT_SPECS: Final[list[ParamSpec]] = specs_of(ContractParams)
