"""The two timelines a table of rows is shown on in Rerun.

- ``robot_time`` (a duration): time since the robot booted, the table's ``robot_ns``
  (:mod:`protocol.log.robot_time`: the message's own ``time_usec`` or ``time_boot_ms``,
  else estimated from the timed messages received before it). Plots read in robot
  time, so a late or bunched packet still lands where the robot measured it.
- ``receive_time`` (a timestamp): when the ground station received the message (a live
  feed, or the log time of a ground-station recording), the table's ``receive_ns``. An
  on-board log has none.

The rows themselves are a :class:`protocol.log.Table`, the one shape of a message type's
columns, whether read from a log or batched from the live link.
"""

from __future__ import annotations

from typing import Final

ROBOT_TIME: Final = "robot_time"
RECEIVE_TIME: Final = "receive_time"
