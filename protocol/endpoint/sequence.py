"""Loss counting from the sequence numbers of each (system, component) stream, in a way
that survives a network that reorders: a frame that comes late fills the gap it had
left (it is counted ``late``, not lost).
"""

from __future__ import annotations

from protocol.messages import Message


class _Stream:
    """The newest sequence number of a stream, and which of the numbers before it are
    missing (1) in ``missing``, indexed by sequence number."""

    __slots__ = ("last", "missing")

    def __init__(self, seq: int):
        self.last = seq
        self.missing = bytearray(256)


class SequenceCounter:
    """Counts the frames one peer's streams lost (``lost``) and reordered (``late``).

    A number ahead of the newest by 1 to 127 is new, and the numbers it skips are
    missing; one at or behind the newest fills its gap if it was missing. Numbers more
    than 128 behind the newest are taken for new ones: that is how a stream that
    restarts from 0 comes back in step.
    """

    __slots__ = ("late", "lost", "streams")

    def __init__(self) -> None:
        self.streams: dict[int, _Stream] = {}
        self.lost = 0
        self.late = 0

    def count(self, msgs: list[Message]) -> None:
        """Count the sequence numbers of ``msgs`` (decoded frames, in order)."""
        streams = self.streams
        for msg in msgs:
            header = msg._header
            seq = header.seq
            key = header.srcSystem << 8 | header.srcComponent
            stream = streams.get(key)
            if stream is None:
                streams[key] = _Stream(seq)
                continue
            missing = stream.missing
            ahead = (seq - stream.last) & 0xFF
            if 0 < ahead < 128:
                if ahead > 1:
                    for skipped in range(stream.last + 1, stream.last + ahead):
                        missing[skipped & 0xFF] = 1
                    self.lost += ahead - 1
                stream.last = seq
            elif missing[seq]:
                self.lost -= 1
                self.late += 1
            missing[seq] = 0
