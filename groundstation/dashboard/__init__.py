"""The live terminal dashboard (``monitor``) and the keyboard RF remote (``drive``).

- :mod:`~groundstation.dashboard.history`: the last 10 s of the robot's state for the
  plots (sans-I/O, beside the telemetry model);
- :mod:`~groundstation.dashboard.remote`: the remote's key logic and its dead-man
  (sans-I/O: keys and times in, sticks out);
- :mod:`~groundstation.dashboard.transmitter`: the sticks streamed as MANUAL_CONTROL
  from a thread of its own;
- :mod:`~groundstation.dashboard.braille`: line plots in Braille characters (pure);
- :mod:`~groundstation.dashboard.plane`: the robot's pose and trail, its mission and
  fence, for the view from above (sans-I/O); :mod:`~groundstation.dashboard.topview`:
  that view drawn in Braille (pure) and its widget;
- :mod:`~groundstation.dashboard.widgets`, :mod:`~groundstation.dashboard.app`: the
  Textual app that shows them.
"""
