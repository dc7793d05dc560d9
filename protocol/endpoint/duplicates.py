"""De-duplication: a frame received twice within a short window is dropped.

A frame is known by its (system, component) stream, its sequence number and its
checksum. A network duplicates frames (netem, a radio's retransmissions); dropping the
copy means no command runs twice because a radio sent it twice.
"""

from __future__ import annotations

from typing import Final

from protocol.messages import Message

#: How long (s) after a frame the same frame again counts as a duplicate. Long enough for
#: a network's duplicates (netem's, a radio's retransmissions); short enough that a
#: sender that never increments its sequence number is heard at 1 Hz.
DUPLICATE_WINDOW: Final = 0.5


class _Seen:
    """What one stream showed: its newest sequence number; for each number, the checksum
    (plus one; 0 unknown) of the frame last seen with it, and when it came."""

    __slots__ = ("last", "marks", "stamps")

    def __init__(self, seq: int, mark: int, now: float):
        self.last = seq
        self.marks = [0] * 256
        self.stamps = [0.0] * 256
        self.marks[seq] = mark
        self.stamps[seq] = now


class Duplicates:
    """Drops frames seen already from one peer within ``window`` s, and counts them.

    A frame ahead of its stream's newest (by 1 to 127) is new; one at or behind it is a
    duplicate if it carries the checksum of the frame last seen with its number within
    the window. Numbers skipped over are forgotten, so that a late frame passes.
    """

    __slots__ = ("count", "streams", "window")

    def __init__(self, window: float = DUPLICATE_WINDOW):
        self.window = window
        self.streams: dict[int, _Seen] = {}
        self.count = 0

    def drop(self, msgs: list[Message], now: float) -> list[Message]:
        """The messages of ``msgs`` (decoded frames, in order) that are not duplicates."""
        out: list[Message] = []
        streams = self.streams
        window = self.window
        for msg in msgs:
            header = msg._header
            seq = header.seq
            key = header.srcSystem << 8 | header.srcComponent
            mark = msg._crc + 1
            seen = streams.get(key)
            if seen is None:
                streams[key] = _Seen(seq, mark, now)
                out.append(msg)
                continue
            marks = seen.marks
            ahead = (seq - seen.last) & 0xFF
            if 0 < ahead < 128:
                if ahead > 1:
                    for skipped in range(seen.last + 1, seen.last + ahead):
                        marks[skipped & 0xFF] = 0
                seen.last = seq
            elif marks[seq] == mark and now - seen.stamps[seq] <= window:
                self.count += 1
                continue
            marks[seq] = mark
            seen.stamps[seq] = now
            out.append(msg)
        return out
