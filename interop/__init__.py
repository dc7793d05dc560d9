"""`make interop`: the robot and its logs with the tools people already have.

MAVProxy and MAVSDK drive `groundstation sim serve`; a MAVProxy tlog goes through
`groundstation log import-tlog` and is checked against pymavlink's mavlogdump; the
project's MCAP files are read by the TypeScript reference reader (@mcap/core) and by
rerun's `rerun mcap`. Each check is judged on the robot's own telemetry or on a second
reader, never on a tool's say-so alone. Run with the project's venv python:
``python -m interop [--out DIR]``; the tools live in `.venv-interop` and `interop/node`.
"""
