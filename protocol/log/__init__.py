"""The log layout, its one writer and its one reader.

- :mod:`~protocol.log.layout`: how MAVLink telemetry is stored in MCAP (topics, schemas,
  metadata, clocks) and MCAP's own constants;
- :mod:`~protocol.log.writer`: :class:`LogWriter`, the recorder's, the on-board log's
  and the simulator's writer; :mod:`~protocol.log.chunks`: whole chunks copied as
  stored, for re-filtered and recovered files;
- :mod:`~protocol.log.records`: the record-level walk that survives damage, under
  :mod:`~protocol.log.reader` (:func:`read_log`, a :class:`Log` of :class:`Table` s;
  :func:`stream_log`, the same chunk by chunk, in the memory of one chunk) and
  its compiled fast path :mod:`~protocol.log.jsoncols` (numba, imported on first use);
- :mod:`~protocol.log.table`: :class:`Table`, the columns of one message type;
  :mod:`~protocol.log.robot_time` and :mod:`~protocol.log.segments`: what robot time
  is, and where it runs on without a break.
"""

from protocol.log.layout import RAW_TOPIC, TOPIC_PREFIX, Clock, json_schema, topic_of
from protocol.log.reader import (
    ChannelInfo,
    Log,
    LogStream,
    ParamChange,
    Record,
    Text,
    log_records,
    read_log,
    stream_log,
)
from protocol.log.table import Columns, Table, Telemetry, timed_table
from protocol.log.writer import LogWriter

__all__ = [
    "RAW_TOPIC",
    "TOPIC_PREFIX",
    "ChannelInfo",
    "Clock",
    "Columns",
    "Log",
    "LogStream",
    "LogWriter",
    "ParamChange",
    "Record",
    "Table",
    "Telemetry",
    "Text",
    "json_schema",
    "log_records",
    "read_log",
    "stream_log",
    "timed_table",
    "topic_of",
]
