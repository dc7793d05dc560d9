"""Loading logs: MCAP records, compiled JSON decoding, the columnar :class:`Log`."""

from analysis.load.log import ChannelInfo, Log, ParamChange, Table, Text, load_log

__all__ = ["ChannelInfo", "Log", "ParamChange", "Table", "Text", "load_log"]
