"""The robot's on-board logs, reached over MAVLink's log protocol.

- :mod:`~groundstation.onboard_logs.partial`: a download's partial file, which a second
  run resumes after checking that it is still the same log;
- :mod:`~groundstation.onboard_logs.transfer`: list, download (resumable, gaps asked for
  again, checked complete and opened as a log before it is called done) and erase, over
  a :class:`groundstation.session.Session`.
"""

from groundstation.onboard_logs.partial import PartialFile, partial_paths
from groundstation.onboard_logs.transfer import (
    Downloaded,
    DownloadError,
    Listing,
    default_name,
    download,
    erase,
    list_logs,
)

__all__ = [
    "DownloadError",
    "Downloaded",
    "Listing",
    "PartialFile",
    "default_name",
    "download",
    "erase",
    "list_logs",
    "partial_paths",
]
