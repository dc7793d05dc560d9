"""Entity paths, series names, colours and units: what a Rerun user sees in the tree.

Plots group by quantity, one entity per series, so that a view shows a whole subtree
(``/pitch/**`` is the pitch plot) and a user can drag any series into a view of their own:

    /pitch/{accelerometer, filtered, reference, true}         deg
    /position/{encoders, reference, true}                     m
    /yaw/{encoders, reference, true}                          deg
    /torque/{left, right}                                     N m
    /filter/innovation, /filter/innovation_bound (+-2 sigma)  deg
    /filter/covariance/{angle, angle_bias, bias}              deg^2, deg^2/s, deg^2/s^2
    /filter/gyro_bias/{estimate, true}                        deg/s
    /loop/{period_err_p99, period_err_max} (us), /loop/load (%)
    /mode                                                     state lane (BALANCE_MODE)
    /events/{mode, statustext, commands, params}              text log
    /world/robot/...                                          the 3D robot (see robot3d)
    /world/{mission/path, mission/points, fence, track}       the plane in 3D (see plane)
    /plane/{mission/path, mission/points, fence, track}       the plane from above, 2D
    /plane/robot, /plane/robot/marker                         the robot from above

Angles are in degrees, as in the paper's figures and its filter's units (Q, R and P0 are
in degrees there), although the wire carries radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

RAD_TO_DEG: Final = 180.0 / math.pi
Color = tuple[int, int, int]


@dataclass(frozen=True)
class Series:
    """One plotted line: its entity, legend name and style."""

    path: str
    name: str
    color: Color
    width: float = 1.5


# A palette that reads on Rerun's dark background: measured values muted, the estimate
# bold, references orange, the simulator's truth green.
_GREY: Final = (150, 150, 160)
_BLUE: Final = (80, 160, 255)
_ORANGE: Final = (255, 165, 40)
_GREEN: Final = (90, 210, 110)
_RED: Final = (240, 90, 90)
_PURPLE: Final = (190, 130, 255)

PITCH_ACCEL: Final = Series("/pitch/accelerometer", "accelerometer", _GREY, 1.0)
PITCH: Final = Series("/pitch/filtered", "filtered (Kalman)", _BLUE, 2.5)
PITCH_REF: Final = Series("/pitch/reference", "reference", _ORANGE, 2.0)
PITCH_TRUE: Final = Series("/pitch/true", "true (simulator)", _GREEN, 1.5)

POSITION: Final = Series("/position/encoders", "encoders", _BLUE, 2.5)
POSITION_REF: Final = Series("/position/reference", "reference", _ORANGE, 2.0)
POSITION_TRUE: Final = Series("/position/true", "true (simulator)", _GREEN, 1.5)

YAW: Final = Series("/yaw/encoders", "encoders", _BLUE, 2.5)
YAW_REF: Final = Series("/yaw/reference", "reference", _ORANGE, 2.0)
YAW_TRUE: Final = Series("/yaw/true", "true (simulator)", _GREEN, 1.5)

TORQUE_LEFT: Final = Series("/torque/left", "left wheel", _BLUE, 1.5)
TORQUE_RIGHT: Final = Series("/torque/right", "right wheel", _RED, 1.5)

INNOVATION: Final = Series("/filter/innovation", "innovation z - Hx", _BLUE, 1.0)
INNOVATION_BOUND: Final = "/filter/innovation_bound"
INNOVATION_BOUND_NAMES: Final = ("+2 sigma (2 sqrt S)", "-2 sigma")
COV_ANGLE: Final = Series("/filter/covariance/angle", "P angle (deg^2)", _BLUE, 2.0)
COV_ANGLE_BIAS: Final = Series("/filter/covariance/angle_bias", "P angle-bias (deg^2/s)", _PURPLE)
COV_BIAS: Final = Series("/filter/covariance/bias", "P bias (deg^2/s^2)", _ORANGE)
GYRO_BIAS: Final = Series("/filter/gyro_bias/estimate", "estimate", _BLUE, 2.0)
GYRO_BIAS_TRUE: Final = Series("/filter/gyro_bias/true", "true (simulator)", _GREEN)

LOOP_P99: Final = Series("/loop/period_err_p99", "period error p99 (us)", _BLUE)
LOOP_MAX: Final = Series("/loop/period_err_max", "period error max (us)", _RED, 1.0)
LOOP_LOAD: Final = Series("/loop/load", "load (%)", _GREEN)

SERIES: Final = (
    PITCH_ACCEL,
    PITCH,
    PITCH_REF,
    PITCH_TRUE,
    POSITION,
    POSITION_REF,
    POSITION_TRUE,
    YAW,
    YAW_REF,
    YAW_TRUE,
    TORQUE_LEFT,
    TORQUE_RIGHT,
    INNOVATION,
    COV_ANGLE,
    COV_ANGLE_BIAS,
    COV_BIAS,
    GYRO_BIAS,
    GYRO_BIAS_TRUE,
    LOOP_P99,
    LOOP_MAX,
    LOOP_LOAD,
)

MODE: Final = "/mode"
EVENTS: Final = "/events"
EVENTS_MODE: Final = "/events/mode"
EVENTS_STATUSTEXT: Final = "/events/statustext"
EVENTS_COMMANDS: Final = "/events/commands"
EVENTS_PARAMS: Final = "/events/params"

#: BALANCE_MODE lane colours: motors off grey, start-up yellow, the balancing modes in
#: greens and blues, manual orange, a mission and the way back pink, fallen red.
MODE_COLORS: Final[dict[str, Color]] = {
    "IDLE": (130, 130, 130),
    "STARTUP": (230, 200, 60),
    "BALANCE": (80, 190, 100),
    "DRIVE": (70, 150, 240),
    "GOTO": (60, 200, 210),
    "PITCH": (180, 120, 240),
    "MANUAL": (250, 150, 50),
    "MISSION": (230, 120, 200),
    "RTL": (200, 100, 170),
    "FALLEN": (235, 70, 70),
}

WORLD: Final = "/world"

#: The plane, from above (2D: x east, y south, so that north is up) and in the world (3D).
PLANE: Final = "/plane"
WORLD_PATH: Final = f"{WORLD}/mission/path"
WORLD_POINTS: Final = f"{WORLD}/mission/points"
WORLD_FENCE: Final = f"{WORLD}/fence"
WORLD_TRACK: Final = f"{WORLD}/track"
PLANE_PATH: Final = f"{PLANE}/mission/path"
PLANE_POINTS: Final = f"{PLANE}/mission/points"
PLANE_FENCE: Final = f"{PLANE}/fence"
PLANE_TRACK: Final = f"{PLANE}/track"
PLANE_ROBOT: Final = f"{PLANE}/robot"
PATH_COLOR: Final = _ORANGE
FENCE_COLOR: Final = _RED
TRACK_COLOR: Final = _BLUE
