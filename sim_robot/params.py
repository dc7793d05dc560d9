"""The simulated robot's parameters: the contract, and what only a simulator has.

:class:`RobotParams` extends the contract (:class:`protocol.robot.params.ContractParams`,
every parameter a real robot's firmware implements too) with the simulator's own: the
``SIM_`` plant (masses, lengths, inertia, the floor, where a push acts, the physics
rate) and its sensors (noise, gyro bias, encoder resolution), ``MOT_MODEL`` (the choice
of ideal actuators instead of the DC motors) and ``TEL_TRUTH_HZ`` (the rate of
BALANCE_TRUTH, the plant's true state). Each is declared with
:func:`protocol.params.param` like the contract's and validated by the same
``__post_init__``, so the whole table is still declared once and checked once.

The simulated robot lists its parameters (``sim params``, the README table, the indices
of the parameter protocol) in the contract's order with its own in their places:
each run of them after the contract parameter :data:`_LISTED_AFTER` names (the plant
beside the controller's model of it, the truth's rate beside the state's).

Parameters that only take effect when a robot is built (:data:`RESTART_PARAMS`): the
contract's (:data:`protocol.robot.params.CONTRACT_RESTART_PARAMS`), and those of the
simulator that size the physics or set the initial state (``SIM_PHYS_HZ``,
``SIM_GYR_BIAS0``) or the scales that turn wheel angle into encoder counts and counts
into position and yaw (``SIM_ENC_CPR``, ``SIM_R``, ``SIM_D``). A live change of one of
those would leave state measured on the old scale (the previous encoder counts, the
position and yaw references) against new readings. Every other one can change while
the robot runs (:meth:`sim_robot.lockstep.Robot.set_params`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

from protocol.params import ParamSpec, param, specs_of
from protocol.robot.params import CONTRACT_RESTART_PARAMS, CONTRACT_SPECS, ContractParams

#: Parameters read only when a robot is built; a live change waits for a restart.
RESTART_PARAMS: Final[frozenset[str]] = CONTRACT_RESTART_PARAMS | {
    "SIM_PHYS_HZ",
    "SIM_GYR_BIAS0",
    # Encoder and plant scales: the state holds counts, positions and yaw on them.
    "SIM_ENC_CPR",
    "SIM_R",
    "SIM_D",
}


@dataclass(frozen=True)
class RobotParams(ContractParams):
    """The simulated robot's parameters: the contract's and the simulator's own.

    Field names carry the unit; the MAVLink name, range and meaning are in each field's
    declaration (``PARAM_SPECS``).
    """

    # --- Simulated plant ---
    sim_mw_kg: float = param("SIM_MW", 0.5, "kg", 0.01, 50.0, "Plant: mass of one wheel")
    sim_mb_kg: float = param("SIM_MB", 7.0, "kg", 0.1, 500.0, "Plant: mass of the body")
    sim_r_m: float = param("SIM_R", 0.07, "m", 0.01, 1.0, "Plant: wheel radius")
    sim_l_m: float = param("SIM_L", 0.3, "m", 0.01, 3.0, "Plant: axle to body centre of mass")
    sim_d_m: float = param("SIM_D", 0.41, "m", 0.05, 3.0, "Plant: distance between the wheels")
    sim_g_m_s2: float = param("SIM_G", 9.8, "m/s^2", 1.0, 30.0, "Plant: gravity")
    sim_jyaw_kgm2: float = param(
        "SIM_JYAW", 0.0846, "kg.m^2", 0.001, 100.0, "Plant: body yaw inertia (0.35 x 0.15 m box)"
    )
    sim_jb_kgm2: float = param(
        "SIM_JB",
        0.0,
        "kg.m^2",
        0.0,
        100.0,
        "Plant: body pitch inertia about its centre of mass; 0: SIM_MB SIM_L^2 / 3 (a rod)",
    )
    sim_floor_deg: float = param(
        "SIM_FLOOR_TILT",
        75.0,
        "deg",
        10.0,
        90.0,
        "Plant: tilt at which the fallen body rests on the floor",
    )
    sim_push_h_m: float = param(
        "SIM_PUSH_H",
        0.3,
        "m",
        0.0,
        2.0,
        "Plant: height above the axle at which a push acts (0.3: the body's centre of mass)",
    )
    sim_fric_v: float = param(
        "SIM_FRIC_V",
        0.0,
        "N.m.s/rad",
        0.0,
        10.0,
        "Plant: viscous drivetrain friction per wheel, on the wheel's speed to the body",
    )
    sim_fric_c_nm: float = param(
        "SIM_FRIC_C",
        0.0,
        "N.m",
        0.0,
        10.0,
        "Plant: Coulomb drivetrain friction per wheel (linear below 0.01 rad/s)",
    )
    sim_mot_db_nm: float = param(
        "SIM_MOT_DB",
        0.0,
        "N.m",
        0.0,
        10.0,
        "Plant: motor deadband per wheel: the torque demand less this, none below it",
    )
    sim_phys_hz: int = param(
        "SIM_PHYS_HZ", 1000, "Hz", 1000, 20000, "Physics rate (RK4 substeps)", kind="int"
    )

    # --- Simulated sensors ---
    sim_imu_h_m: float = param(
        "SIM_IMU_H", 0.15, "m", -1.0, 1.0, "Plant: IMU height above the axle"
    )
    sim_imu_pitch_deg: float = param(
        "SIM_IMU_PITCH",
        0.0,
        "deg",
        -30.0,
        30.0,
        "Plant: IMU mounting pitch on the body (forward +): the accelerometer reads it",
    )
    sim_noise: int = param(
        "SIM_NOISE", 1, "bool", 0, 1, "Sensor noise on (1) or off (0)", kind="int"
    )
    sim_acc_noise: float = param(
        "SIM_ACC_NOISE",
        0.066,
        "m/s^2",
        0.0,
        10.0,
        "Accelerometer white noise, std per sample and axis",
    )
    sim_gyr_noise: float = param(
        "SIM_GYR_NOISE", 0.003, "rad/s", 0.0, 1.0, "Gyro white noise, std per sample"
    )
    sim_gyr_bias0: float = param(
        "SIM_GYR_BIAS0", 0.01, "rad/s", -1.0, 1.0, "Gyro pitch bias at power-on"
    )
    sim_gyr_rw: float = param(
        "SIM_GYR_RW",
        0.0002,
        "rad/s/sqrt(s)",
        0.0,
        1.0,
        "Gyro bias random walk (applied with SIM_NOISE)",
    )
    sim_enc_cpr: int = param(
        "SIM_ENC_CPR",
        40000,
        "counts/rev",
        16,
        10_000_000,
        "Encoder counts per wheel revolution (2000 per motor revolution, 20:1 gear)",
        kind="int",
    )

    # --- Actuators ---
    mot_model: int = param(
        "MOT_MODEL",
        1,
        "enum",
        0,
        1,
        "Actuators: 0 ideal torque, 1 DC motor with driver limits",
        kind="int",
    )
    # --- Telemetry ---
    tel_truth_hz: float = param(
        "TEL_TRUTH_HZ", 50.0, "Hz", 0.0, 1000.0, "BALANCE_TRUTH rate (0: off)"
    )


#: The simulator's own declarations (not in the contract), in declaration order.
SIM_SPECS: Final[list[ParamSpec]] = specs_of(RobotParams)[len(CONTRACT_SPECS) :]

#: Where the simulator's parameters stand in a listing: each run of them, from the one
#: named on the left up to the next run, right after the contract parameter on the right.
_LISTED_AFTER: Final[dict[str, str]] = {"SIM_MW": "MDL_PRINTED", "TEL_TRUTH_HZ": "TEL_STATE_HZ"}


def listing(contract: Sequence[ParamSpec], own: Sequence[ParamSpec]) -> list[ParamSpec]:
    """``contract``'s declarations in their order, with the simulator's ``own`` in their
    places (:data:`_LISTED_AFTER`): the order a simulated robot lists its parameters in."""
    runs: dict[str, list[ParamSpec]] = {}
    run: list[ParamSpec] | None = None
    for spec in own:
        if spec.name in _LISTED_AFTER:
            run = runs.setdefault(_LISTED_AFTER[spec.name], [])
        if run is None:
            raise ValueError(f"{spec.name}: no place in the listing")
        run.append(spec)
    out: list[ParamSpec] = []
    for spec in contract:
        out.append(spec)
        out.extend(runs.pop(spec.name, []))
    if runs:
        raise ValueError(f"no contract parameter {', '.join(runs)} to list after")
    return out


#: The simulated robot's declarations, in the order it lists them.
PARAM_SPECS: Final[list[ParamSpec]] = listing(CONTRACT_SPECS, SIM_SPECS)
