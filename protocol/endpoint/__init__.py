"""MAVLink 2 endpoints: framing, signing, de-duplication and per-peer counters.

:class:`EndpointCore` (``core.py``) does the work without I/O: it is fed the bytes a
peer sent, with the time, and returns the decoded messages; it packs what is to be sent
and returns the frames. :class:`Endpoint` (``shell.py``) is the core on a
:class:`~protocol.links.Link`, read and written for it, on the clocks it is given.

Each peer has its own receive pipeline, one step per file: ``framing.py`` (frames found
in the byte stream, resync after corruption; ``decoding.py`` turns each into the message
pymavlink would make), ``signatures.py`` (with a key: signatures verified, replays
refused), ``duplicates.py`` (a frame received again within :data:`DUPLICATE_WINDOW` s is
dropped, so that no command runs twice because a radio sent it twice) and
``sequence.py`` (loss counted from the sequence numbers of each (system, component)
stream, in a way that survives a network that reorders). ``stats.py`` holds the counters
they keep, as :class:`PeerStats`.
"""

from __future__ import annotations

from protocol.endpoint.core import EndpointCore
from protocol.endpoint.duplicates import DUPLICATE_WINDOW
from protocol.endpoint.shell import Clock, Endpoint
from protocol.endpoint.signatures import (
    AcceptUnsigned,
    allow_heartbeats_and_radios,
    allow_heartbeats_from_others,
)
from protocol.endpoint.stats import PeerStats

__all__ = [
    "DUPLICATE_WINDOW",
    "AcceptUnsigned",
    "Clock",
    "Endpoint",
    "EndpointCore",
    "PeerStats",
    "allow_heartbeats_and_radios",
    "allow_heartbeats_from_others",
]
