"""The default layout: the run readable at a glance, as a PlotJuggler or Foxglove user expects.

    +--------------------------------------+---------------------------+
    | Pitch [deg]                          | Robot (3D)  | From above  |
    +--------------------------------------+ (3D, with   | (2D: path,  |
    | Position [m]                         | the plane)  | fence, track)|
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
rolls on a floor that slides under it, the mission's path, the fence and the robot's
track on it. Beside it, the plane from above (north up): the same path, fence and track,
and the robot's position and heading. Both spatial views show the whole track up to the
time cursor.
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
PLANE_VIEW: Final = "From above [m]"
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
    PLANE_VIEW,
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
    PLANE_VIEW,
    MODE_VIEW,
    EVENTS_VIEW,
)
#: What the spatial views show of the time line: everything up to the time cursor, so
#: that the robot's track is drawn whole (a transform, the robot's pose, is always shown
#: as of the cursor whatever the range).
HISTORY: Final = rrb.VisibleTimeRange(
    ROBOT_TIME, start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.cursor_relative()
)


#: The plane from above before anything is known of where the robot goes (m, about the
#: start each way): a room. A log's view is framed on what it holds (:func:`plane_bounds`).
PLANE_HALF_M: Final = 2.5
#: The least span of a framed plane (m), and the margin about what it holds (a share).
PLANE_MIN_SPAN_M: Final = 1.0
PLANE_MARGIN: Final = 0.15

#: (north min, north max, east min, east max) in metres from the start.
PlaneExtent = tuple[float, float, float, float]


def plane_bounds(extent: PlaneExtent | None) -> rrb.VisualBounds2D:
    """The view from above framed on ``extent`` with a margin (None: a room about the
    start). Rerun frames a 2D view on what it first shows, which for the plane is the
    robot's marker alone: the track and the fence fell outside it."""
    if extent is None:
        n0, n1, e0, e1 = -PLANE_HALF_M, PLANE_HALF_M, -PLANE_HALF_M, PLANE_HALF_M
    else:
        n0, n1, e0, e1 = extent
    span = max(n1 - n0, e1 - e0, PLANE_MIN_SPAN_M) * (1.0 + 2.0 * PLANE_MARGIN)
    cn, ce = (n0 + n1) / 2.0, (e0 + e1) / 2.0
    # The view's x is east, its y south (north up): a square about the centre.
    return rrb.VisualBounds2D(
        x_range=(ce - span / 2.0, ce + span / 2.0), y_range=(-cn - span / 2.0, -cn + span / 2.0)
    )


def default_blueprint(*, live: bool = False, plane: PlaneExtent | None = None) -> rrb.Blueprint:
    """The project's layout (see the module docstring); ``live`` slides the plots' window;
    ``plane`` is what the view from above frames (a log's track, path and fence)."""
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
        time_ranges=HISTORY,
    )
    # North up, east to the right (the 2D entities are drawn so), the whole plane.
    above = rrb.Spatial2DView(
        name=PLANE_VIEW,
        origin=e.PLANE,
        contents=["$origin/**"],
        time_ranges=HISTORY,
        visual_bounds=plane_bounds(plane),
    )
    side = rrb.Vertical(
        rrb.Horizontal(robot, above),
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
