"""The Rerun feed as one consumer of a live session (``--rerun MODE`` on ``record``,
``monitor``, ``drive``, and so the demo): started, summarised, never waited on.

The feed (:class:`~groundstation.rerun.feed.LiveRerun`) has its own subscription (of the
message types it shows), taken before the robot is first heard as the recorder's is
(:func:`subscribe`), drained on its own thread once per batch
(:meth:`~groundstation.rerun.feed.LiveRerun.follow`). Nothing waits on it: the
subscription drops its oldest messages if the thread falls behind, the feed's worker
drops its oldest batches if Rerun does, and both are counted. A viewer that cannot be
reached is said once (a :class:`~groundstation.notice.Notice`) and the command goes on
without it (its messages are then counted as dropped); the recording and the dashboard
are untouched.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

from groundstation.notice import Notice
from groundstation.rerun.mode import RerunMode, SinkKind

if TYPE_CHECKING:
    from groundstation.rerun.feed import LiveRerun
    from groundstation.session import Session
    from protocol.client import Subscription

#: How long a sink may take to open before the command goes on and says so (s): a
#: served web viewer may take up to its start-up limit (15 s), a spawned viewer a few;
#: a file opens at once, and a viewer that answers connects within a second.
OPEN_WAIT_S: Final = {SinkKind.SERVE: 20.0, SinkKind.SPAWN: 20.0}
OPEN_WAIT_OTHER_S: Final = 2.0
#: How long closing may take to hand over the last batch and close the sink (s).
CLOSE_TIMEOUT_S: Final = 3.0


@dataclass
class RerunStream:
    """A started Rerun feed: the session, the feed and its subscription, where it goes,
    and what its opening had to say (``notices``, in order)."""

    session: Session
    live: LiveRerun
    sub: Subscription
    where: str = ""
    notices: list[Notice] = field(default_factory=list)

    def close(self) -> str:
        """Stop following, hand over what is batched, close the sink (bounded); the
        summary line for the user (messages sent and dropped, and where)."""
        self.session.unsubscribe(self.sub)
        self.live.close(CLOSE_TIMEOUT_S)
        return self.summary()

    def summary(self) -> str:
        stats = self.live.stats()
        dropped = stats.dropped + self.sub.dropped
        line = f"rerun: {stats.sent:,} messages sent, {dropped:,} dropped"
        if self.where:
            line += f" -> {self.where}"
        if stats.error is not None:
            line += f" ({stats.error})"
        elif stats.delivered is False and stats.sent:
            line += " (the viewer did not take them all)"
        return line


def shown_types() -> tuple[type[Any], ...]:
    """The message types the feed shows: its subscription's (taken before
    ``wait_robot``, together with the recorder's, :meth:`Session.subscribe_together`)."""
    from groundstation.rerun.mapping import MAPPED_TYPES
    from protocol.messages import message_classes

    classes = message_classes()
    return tuple(classes[name] for name in MAPPED_TYPES)


def subscribe(session: Session) -> Subscription:
    """The feed's own subscription, of the message types it shows (:func:`shown_types`)."""
    return session.subscribe(*shown_types())


def start(
    session: Session,
    mode: RerunMode,
    sub: Subscription,
    *,
    fallback: Path,
    recording_name: str,
    params: Mapping[str, float] | None = None,
) -> RerunStream:
    """Attach a Rerun feed to ``session`` fed from ``sub``, and wait (bounded) for its
    sink to open.

    ``fallback`` is the .rrd file ``spawn`` writes without a display; ``params`` the
    robot's parameters (its dimensions for the 3D view; changes after them are events).
    Its notices: the sink's note (spawn saving for want of a display), then where the
    data goes on stdout, or why the sink could not be opened (the command goes on
    without it).
    """
    from groundstation.rerun.feed import LiveRerun

    live = LiveRerun(mode, fallback=fallback, recording_name=recording_name, params=params)
    live.follow(sub)
    stream = RerunStream(session, live, sub)
    wait_s = OPEN_WAIT_S.get(mode.kind, OPEN_WAIT_OTHER_S)
    sink = live.wait_open(wait_s)
    if sink is not None:
        stream.where = sink.where
        if sink.note:
            stream.notices.append(Notice(sink.note, err=True))
        stream.notices.append(Notice(f"rerun: {_describe(sink.kind, sink.where)}"))
        return stream
    error = live.stats().error
    if error is None:
        stream.notices.append(
            Notice(
                f"warning: rerun: {mode} did not open within {wait_s:g} s (a viewer that"
                " accepts connections but does not answer?); going on, and what it cannot"
                " take is dropped and counted",
                err=True,
            )
        )
    else:
        stream.notices.append(
            Notice(
                f"warning: rerun: {error}; going on without it (its messages are counted"
                " as dropped)",
                err=True,
            )
        )
        return stream  # the summary gives the reason again, not a place
    stream.where = str(mode)
    return stream


def _describe(kind: SinkKind, where: str) -> str:
    if kind is SinkKind.SAVE:
        return f"saving to {where}"
    if kind is SinkKind.SERVE:
        return f"web viewer at {where} (open it in a browser)"
    if kind is SinkKind.SPAWN:
        return f"streaming to the viewer started at {where}"
    return f"streaming to the viewer at {where}"
