"""STATUSTEXT: texts split into chunks of one id, and joined again (MAVLink 2 ``id``,
``chunk_seq``), and the ids a system hands out.
"""

from __future__ import annotations

import threading
import zlib
from collections import OrderedDict
from typing import Final

from protocol.messages import Message, Severity, Statustext
from protocol.services.fields import decode_name

STATUSTEXT_LEN: Final = 50


def statustext_messages(
    text: str,
    severity: int = Severity.WARNING,
    text_id: int | None = None,
    *,
    ids: StatustextIds | None = None,
) -> list[Message]:
    """STATUSTEXT messages carrying ``text``.

    With ``text_id`` None (the usual call) the function chooses: a text of at most 50
    characters is one message of id 0; a longer one is split into chunks of a new id
    from ``ids``, the system's :class:`StatustextIds` (without one, an id derived from
    the text itself, so that no state is kept between calls).

    An explicit ``text_id`` forces the form: 0 gives one message, cut to 50 characters;
    another id gives chunks of that id even for a short text (as a COMMAND_ACK that
    names its reason's id needs). Chunks are 50 characters; the last is shorter (an
    empty one is added if needed), which is how a receiver knows it is last.
    """
    raw = text.encode("ascii", errors="replace")
    if text_id is None:
        if len(raw) <= STATUSTEXT_LEN:
            text_id = 0
        else:
            text_id = ids.next() if ids is not None else 1 + zlib.crc32(raw) % 0xFFFF
    if text_id == 0:
        return [Statustext(severity, raw[:STATUSTEXT_LEN], 0, 0)]
    chunks = [raw[k : k + STATUSTEXT_LEN] for k in range(0, len(raw), STATUSTEXT_LEN)] or [b""]
    if len(chunks[-1]) == STATUSTEXT_LEN:
        chunks.append(b"")
    return [Statustext(severity, c, text_id, seq) for seq, c in enumerate(chunks[:256])]


class StatustextAssembler:
    """Joins chunked STATUSTEXTs (MAVLink 2 ``id``/``chunk_seq``) back into texts."""

    def __init__(self, max_pending: int = 32):
        self._max_pending = max_pending
        self._parts: OrderedDict[tuple[int, int, int], dict[int, str]] = OrderedDict()
        self._last: dict[tuple[int, int, int], int] = {}

    def feed(self, msg: Message) -> str | None:
        """The complete text once ``msg`` completes one, else None."""
        text = decode_name(msg.text)
        text_id = int(msg.id)
        if text_id == 0:
            return text
        key = (msg.get_srcSystem(), msg.get_srcComponent(), text_id)
        parts = self._parts.get(key)
        if parts is None:
            parts = self._parts[key] = {}
            while len(self._parts) > self._max_pending:
                old, _ = self._parts.popitem(last=False)
                self._last.pop(old, None)
        seq = int(msg.chunk_seq)
        parts[seq] = text
        if len(text) < STATUSTEXT_LEN:
            self._last[key] = seq
        last = self._last.get(key)
        if last is None or any(k not in parts for k in range(last + 1)):
            return None
        del self._parts[key]
        del self._last[key]
        return "".join(parts[k] for k in range(last + 1))


class StatustextIds:
    """Hands out STATUSTEXT ids (1..65535, wrapping). Services of one system share one,
    so that a client never takes one service's text for another's."""

    def __init__(self) -> None:
        self._last = 0
        self._lock = threading.Lock()  # the robot's loop and a logger may share one

    def next(self) -> int:
        with self._lock:
            self._last = self._last % 0xFFFF + 1
            return self._last
