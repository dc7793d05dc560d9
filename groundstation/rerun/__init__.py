"""Rerun views of the robot, live and from logs: one mapping, one blueprint, bounded sinks.

One file per concept:

- :mod:`~groundstation.rerun.mode`: the ``--rerun MODE`` value (``spawn``,
  ``connect[=URL]``, ``save=FILE.rrd``, ``serve[=PORT]``) and its Typer option.
- :mod:`~groundstation.rerun.entities`: the entity paths, series names, colours and units.
- :mod:`~groundstation.rerun.timebase`: the ``robot_time`` timeline (the robot's own
  clock) and the ``receive_time`` timeline (when the ground station received a row)
  that the rows of a :class:`protocol.log.Table` are shown on.
- :mod:`~groundstation.rerun.robot3d`: the robot's body and wheels and their poses.
- :mod:`~groundstation.rerun.mapping`: decoded messages to entities; the live feed and the
  log viewer both go through it, so they cannot show different things.
- :mod:`~groundstation.rerun.blueprint`: the default layout.
- :mod:`~groundstation.rerun.sink`: opening and closing a recording stream for a mode,
  with every wait bounded.
- :mod:`~groundstation.rerun.worker`: the thread that owns the stream, behind a bounded
  queue that drops (and counts) when Rerun falls behind.
- :mod:`~groundstation.rerun.feed`: the live feed (sans-I/O: fed decoded messages,
  ticked, no socket of its own) and the loop that runs it on a subscription.
- :mod:`~groundstation.rerun.offline`: a whole log in a few ``send_columns`` calls.

Conventions: angles are shown in degrees (the paper's figures and its filter's units),
positions in metres, torques in N m; each plot's title names its unit.
"""

from __future__ import annotations

import os

# rerun-sdk's native logger reads RUST_LOG once, when rerun is first imported. Its
# warnings (a viewer that does not answer, a full buffer) would interleave with the
# command's own one-line reports, which say the same thing. A RUST_LOG the user set wins.
os.environ.setdefault("RUST_LOG", "off")
