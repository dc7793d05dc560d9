"""The 3D robot: a body and two wheels that tilt, roll and turn with the telemetry.

World frame: right-handed, z up; the robot starts at the origin facing +x, with +y to
its left. The transform tree (static parts logged once, poses every BALANCE_STATE):

    /world/floor                   a 0.25 m grid on the floor, 20 m across        (static)
    /world/robot                   the axle's centre: translation (X, Y, R)    (every row)
    /world/robot/base              yaw about z                                 (every row)
    /world/robot/base/body         pitch about the axle (y): + leans forward   (every row)
        box from the axle to 2 L, the body's centre of mass at L; its front plate (static)
    /world/robot/base/wheel_{left,right}        at y = +-D/2 on the axle        (static)
    /world/robot/base/wheel_{left,right}/spin   wheel angle about y            (every row)
        tyre (a cylinder of radius R) and a spoke, so that rolling shows (static)
    /world/target                  the position reference, ahead along the heading:
                                   its translation (every row), a flag on a pole (static)

A view whose origin is ``/world/robot`` follows the robot without turning with it: the
floor slides under the wheels while the robot turns, tilts and rolls in place.

The ground path (X, Y) integrates the encoder distance ``x`` along the heading ``yaw``
(both from BALANCE_STATE); a wheel turns by its own distance over R, the left one
``x - yaw D/2``, the right one ``x + yaw D/2`` (yaw is positive to the left).
Dimensions come from the robot's model parameters (MDL_R, MDL_D, MDL_L).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
import rerun as rr

from groundstation.rerun.entities import WORLD

ROBOT: Final = f"{WORLD}/robot"
BASE: Final = f"{ROBOT}/base"
BODY: Final = f"{BASE}/body"
WHEELS: Final = {"left": f"{BASE}/wheel_left", "right": f"{BASE}/wheel_right"}
TARGET: Final = f"{WORLD}/target"
FLOOR: Final = f"{WORLD}/floor"
FLOOR_HALF_SIZE_M: Final = 10.0
FLOOR_SPACING_M: Final = 0.25

_BODY_COLOR: Final = (70, 130, 220)
_FACE_COLOR: Final = (250, 190, 60)
_TYRE_COLOR: Final = (45, 45, 50)
_SPOKE_COLOR: Final = (235, 235, 235)
_TARGET_COLOR: Final = (255, 165, 40)
_FLOOR_COLOR: Final = (70, 70, 78)
_FLOOR_METRE_COLOR: Final = (120, 120, 132)


@dataclass(frozen=True)
class RobotGeometry:
    """What the 3D robot is drawn with (m). Defaults: the paper's Table III robot and the
    0.35 m x 0.15 m body of design-notes section 1."""

    wheel_radius_m: float = 0.07
    wheel_separation_m: float = 0.41
    com_height_m: float = 0.3
    body_width_m: float = 0.35
    body_depth_m: float = 0.15
    wheel_width_m: float = 0.04

    @classmethod
    def from_params(cls, values: Mapping[str, float]) -> RobotGeometry:
        """The geometry of a robot with these MAVLink parameters (model values, MDL_*)."""
        base = cls()
        return cls(
            wheel_radius_m=float(values.get("MDL_R", base.wheel_radius_m)),
            wheel_separation_m=float(values.get("MDL_D", base.wheel_separation_m)),
            com_height_m=float(values.get("MDL_L", base.com_height_m)),
        )


def quaternions(axis: tuple[float, float, float], angle_rad: np.ndarray) -> np.ndarray:
    """Rotations by ``angle_rad`` (shape (n,)) about a unit ``axis``, as xyzw, shape (n, 4)."""
    half = np.asarray(angle_rad, dtype=np.float64) / 2.0
    s = np.sin(half)
    return np.stack([axis[0] * s, axis[1] * s, axis[2] * s, np.cos(half)], axis=1)


@dataclass
class Odometry:
    """Where the ground path stands after the rows seen so far (carried across batches)."""

    x_m: float | None = None
    X_m: float = 0.0
    Y_m: float = 0.0

    def path(self, x_m: np.ndarray, yaw_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World (X, Y) of each row (m, shape (n,)): each step of ``x`` along its heading.

        A gap (rows lost on the link) becomes one straight step at the heading after it.
        """
        x = np.asarray(x_m, dtype=np.float64)
        start = x[0] if self.x_m is None else self.x_m
        step = np.diff(x, prepend=start)
        step = np.where(np.isfinite(step), step, 0.0)
        yaw = np.where(np.isfinite(yaw_rad), yaw_rad, 0.0)
        X = self.X_m + np.cumsum(step * np.cos(yaw))
        Y = self.Y_m + np.cumsum(step * np.sin(yaw))
        finite = np.isfinite(x)
        if finite.any():
            self.x_m = float(x[finite][-1])
        self.X_m, self.Y_m = float(X[-1]), float(Y[-1])
        return X, Y


def static_parts(g: RobotGeometry) -> list[tuple[str, Any]]:
    """(entity, archetype) pairs logged once, statically: frame, body, wheels."""
    height = 2.0 * g.com_height_m
    body = rr.Boxes3D(
        centers=[[0.0, 0.0, height / 2.0], [g.body_depth_m / 2.0, 0.0, height * 0.8]],
        half_sizes=[
            [g.body_depth_m / 2.0, g.body_width_m / 2.0, height / 2.0],
            [0.01, g.body_width_m * 0.35, height * 0.12],
        ],
        colors=[_BODY_COLOR, _FACE_COLOR],
        fill_mode="solid",
        labels=["body", "front"],
        show_labels=False,
    )
    parts: list[tuple[str, Any]] = [
        (WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP),
        (FLOOR, floor()),
        (BODY, body),
        (TARGET, target_flag(height)),
    ]
    for side, path in WHEELS.items():
        y = g.wheel_separation_m / 2.0 * (1.0 if side == "left" else -1.0)
        parts.append((path, rr.Transform3D(translation=[0.0, y, 0.0])))
        parts.append(
            (
                f"{path}/spin",
                rr.Cylinders3D(
                    lengths=[g.wheel_width_m],
                    radii=[g.wheel_radius_m],
                    rotation_axis_angles=[rr.RotationAxisAngle(axis=[1, 0, 0], degrees=90.0)],
                    colors=[_TYRE_COLOR],
                    fill_mode="solid",
                ),
            )
        )
        parts.append(
            (
                f"{path}/spin",
                rr.Boxes3D(
                    half_sizes=[[g.wheel_radius_m * 0.9, g.wheel_width_m * 0.6, 0.008]],
                    colors=[_SPOKE_COLOR],
                    fill_mode="solid",
                ),
            )
        )
    return parts


def target_flag(height_m: float) -> Any:
    """The position reference's marker: a pole as tall as the body and a flag atop it."""
    return rr.Boxes3D(
        centers=[[0.0, 0.0, height_m / 2.0], [0.06, 0.0, height_m - 0.04]],
        half_sizes=[[0.006, 0.006, height_m / 2.0], [0.06, 0.004, 0.04]],
        colors=[(200, 200, 200), _TARGET_COLOR],
        fill_mode="solid",
    )


def floor() -> Any:
    """The floor's grid lines in the world frame; every metre's line brighter."""
    h = FLOOR_HALF_SIZE_M
    ticks = np.arange(-h, h + FLOOR_SPACING_M / 2, FLOOR_SPACING_M)
    strips, colors, radii = [], [], []
    for t in ticks:
        metre = abs(t - round(t)) < 1e-9
        for strip in ([[t, -h, 0.0], [t, h, 0.0]], [[-h, t, 0.0], [h, t, 0.0]]):
            strips.append(strip)
            colors.append(_FLOOR_METRE_COLOR if metre else _FLOOR_COLOR)
            radii.append(0.003 if metre else 0.0015)
    return rr.LineStrips3D(strips, colors=colors, radii=radii)


@dataclass(frozen=True)
class Poses:
    """Per-row poses of the tree above, each shape (n, 3) or (n, 4) (xyzw)."""

    robot_translation: np.ndarray
    robot_rotation: np.ndarray
    body_rotation: np.ndarray
    wheel_rotation: dict[str, np.ndarray]
    target: np.ndarray


def poses(
    g: RobotGeometry,
    odometry: Odometry,
    *,
    pitch_rad: np.ndarray,
    x_m: np.ndarray,
    x_ref_m: np.ndarray,
    yaw_rad: np.ndarray,
) -> Poses:
    """The robot's poses for BALANCE_STATE rows (all inputs shape (n,)); advances ``odometry``."""
    X, Y = odometry.path(x_m, yaw_rad)
    yaw = np.where(np.isfinite(yaw_rad), yaw_rad, 0.0)
    n = len(X)
    half_track = g.wheel_separation_m / 2.0
    ahead = np.where(np.isfinite(x_ref_m - x_m), x_ref_m - x_m, 0.0)
    return Poses(
        robot_translation=np.stack([X, Y, np.full(n, g.wheel_radius_m)], axis=1),
        robot_rotation=quaternions((0.0, 0.0, 1.0), yaw),
        body_rotation=quaternions((0.0, 1.0, 0.0), np.nan_to_num(pitch_rad)),
        wheel_rotation={
            "left": quaternions(
                (0.0, 1.0, 0.0), np.nan_to_num(x_m - half_track * yaw) / g.wheel_radius_m
            ),
            "right": quaternions(
                (0.0, 1.0, 0.0), np.nan_to_num(x_m + half_track * yaw) / g.wheel_radius_m
            ),
        },
        target=np.stack([X + ahead * np.cos(yaw), Y + ahead * np.sin(yaw), np.zeros(n)], axis=1),
    )
