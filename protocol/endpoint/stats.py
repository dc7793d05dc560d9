"""The counters of one peer of an endpoint, as the receive pipeline's steps keep them."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass


@dataclass(slots=True)
class PeerStats:
    """Counters of one peer. Bytes and frames are counts; ``last_rx`` is clock seconds."""

    frames_ok: int = 0
    """Frames decoded and passed on."""
    frames_out: int = 0
    bytes_in: int = 0
    bytes_out: int = 0
    bad_crc: int = 0
    """Corrupt regions: candidate frames with a bad checksum or an impossible header."""
    junk_bytes: int = 0
    """Bytes outside any frame (line noise, a stream joined mid-frame)."""
    unknown_ids: int = 0
    """Frames with a message id outside the dialect."""
    seq_lost: int = 0
    """Frames missing from the per-(system, component) sequence numbers, modulo 256; a
    frame that comes late, after frames sent after it, is no longer counted missing."""
    late: int = 0
    """Frames that came after frames sent after them (reordered on the way)."""
    duplicates: int = 0
    """Frames received twice within :data:`~protocol.endpoint.DUPLICATE_WINDOW` s (the
    same sequence number and checksum as one of the last 128 of their stream), dropped.
    With a key, a signed frame received twice is refused and counted as one of the
    ``replays`` instead."""
    signing_rejects: int = 0
    """Frames refused by signing: the sum of the three counts below."""
    unsigned_rejects: int = 0
    bad_signatures: int = 0
    replays: int = 0
    last_rx: float | None = None

    @property
    def loss_percent(self) -> float:
        """Share of frames lost, from sequence gaps, in percent (0 before any frame)."""
        seen = self.frames_ok + self.seq_lost
        return 100.0 * self.seq_lost / seen if seen else 0.0

    def describe(self) -> str:
        """Every count as ``name value``, comma separated, for a log line."""
        return ", ".join(
            f"{f.name} {getattr(self, f.name)}"
            for f in dataclasses.fields(self)
            if f.name != "last_rx"
        )
