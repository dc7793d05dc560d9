"""The default layout: the run readable at a glance, as a PlotJuggler or Foxglove user expects.

    +--------------------------------------+---------------------------+
    | Pitch [deg]                          | Robot (3D)                |
    +--------------------------------------+                           |
    | Position [m]                         |                           |
    +------------------+-------------------+---------------------------+
    | Yaw [deg]        | Wheel torque      | Mode (one coloured lane)  |
    +------------------+-------------------+---------------------------+
    | tabs: innovation | covariance |      | Events (text log)         |
    |       gyro bias | control loop       |                           |
    +--------------------------------------+---------------------------+

Every plot's time axis is linked (zoom or pan one, all follow) and on ``robot_time``.
Live, the plots show a sliding window of the last :data:`LIVE_WINDOW_S` seconds; from a
log, the whole run. The 3D view follows the robot from its right-hand side, slightly
above, and looks from the robot's position, not its heading: the robot turns, leans and
rolls on a floor that slides under it.
"""

from __future__ import annotations

from typing import Final

import rerun.blueprint as rrb

from groundstation.rerun import entities as e
from groundstation.rerun import robot3d
from groundstation.rerun.timebase import ROBOT_TIME

LIVE_WINDOW_S: Final = 20.0

#: The views' names, as the viewer lists them (``make look`` checks them).
PITCH_VIEW: Final = "Pitch [deg]"
POSITION_VIEW: Final = "Position [m]"
YAW_VIEW: Final = "Yaw [deg]"
TORQUE_VIEW: Final = "Wheel torque [N m]"
INNOVATION_VIEW: Final = "Filter innovation [deg]"
COVARIANCE_VIEW: Final = "Filter covariance"
GYRO_BIAS_VIEW: Final = "Gyro bias [deg/s]"
LOOP_VIEW: Final = "Control loop"
ROBOT_VIEW: Final = "Robot"
MODE_VIEW: Final = "Mode"
EVENTS_VIEW: Final = "Events"

#: Every view of the layout.
ALL_VIEWS: Final = (
    PITCH_VIEW,
    POSITION_VIEW,
    YAW_VIEW,
    TORQUE_VIEW,
    INNOVATION_VIEW,
    COVARIANCE_VIEW,
    GYRO_BIAS_VIEW,
    LOOP_VIEW,
    ROBOT_VIEW,
    MODE_VIEW,
    EVENTS_VIEW,
)
#: The views shown when the blueprint opens (the others are behind tabs).
VISIBLE_VIEWS: Final = (
    PITCH_VIEW,
    POSITION_VIEW,
    YAW_VIEW,
    TORQUE_VIEW,
    INNOVATION_VIEW,
    ROBOT_VIEW,
    MODE_VIEW,
    EVENTS_VIEW,
)


def default_blueprint(*, live: bool = False) -> rrb.Blueprint:
    """The project's layout (see the module docstring); ``live`` slides the plots' window."""
    if live:
        axis = rrb.TimeAxis(
            link="LinkToGlobal",
            view_range=rrb.TimeRange(
                start=rrb.TimeRangeBoundary.cursor_relative(seconds=-LIVE_WINDOW_S),
                end=rrb.TimeRangeBoundary.cursor_relative(),
            ),
        )
    else:
        axis = rrb.TimeAxis(link="LinkToGlobal")

    def plot(name: str, origin: str, contents: list[str] | None = None) -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(
            name=name,
            origin=origin,
            contents=contents or "$origin/**",
            axis_x=axis,
            plot_legend=rrb.PlotLegend(corner="LeftTop"),
        )

    plots = rrb.Vertical(
        plot(PITCH_VIEW, "/pitch"),
        plot(POSITION_VIEW, "/position"),
        rrb.Horizontal(plot(YAW_VIEW, "/yaw"), plot(TORQUE_VIEW, "/torque")),
        rrb.Tabs(
            plot(INNOVATION_VIEW, "/filter", [e.INNOVATION.path, e.INNOVATION_BOUND]),
            plot(COVARIANCE_VIEW, "/filter/covariance"),
            plot(GYRO_BIAS_VIEW, "/filter/gyro_bias"),
            plot(LOOP_VIEW, "/loop"),
            active_tab=0,
        ),
        row_shares=[3, 2, 2, 2],
    )
    # Seen from the robot's position (not its heading): it turns, tilts and rolls in
    # place while the floor slides under it.
    robot = rrb.Spatial3DView(
        name=ROBOT_VIEW,
        origin=robot3d.ROBOT,
        contents=[f"{e.WORLD}/**"],
        line_grid=rrb.LineGrid3D(visible=False),
        eye_controls=rrb.EyeControls3D(
            position=(0.45, -1.2, 0.5),
            look_target=(0.05, 0.0, 0.27),
            eye_up=(0.0, 0.0, 1.0),
        ),
    )
    side = rrb.Vertical(
        robot,
        rrb.StateTimelineView(name=MODE_VIEW, origin=e.MODE, time_view=axis),
        rrb.TextLogView(
            name=EVENTS_VIEW,
            origin=e.EVENTS,
            columns=rrb.TextLogColumns(text_log_columns=["LogLevel", "Body"]),
        ),
        row_shares=[5, 1, 3],
    )
    return rrb.Blueprint(
        rrb.Horizontal(plots, side, column_shares=[3, 2]),
        rrb.TimePanel(state="collapsed", timeline=ROBOT_TIME),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        auto_views=False,
    )
