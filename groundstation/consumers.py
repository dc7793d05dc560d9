"""What consumes a session's telemetry beside a display, wired once for every command
that has it (``record``; ``monitor`` and ``drive`` with ``--record`` and ``--rerun``;
the demo, which runs ``record``).

:class:`Consumers` composes them on one :class:`~groundstation.session.Session`, each
from a queue of its own on a thread of its own, so that none waits for another and the
link waits for none:

- the subscriptions are taken first (:meth:`Consumers.subscribe`), before the robot is
  first heard, the Rerun feed's first (it imports rerun, which takes a while), then the
  recorder's at once: what comes while the robot is found and its parameters listed is
  kept, and the two see the same messages;
- the recorder (:meth:`Consumers.record`, :class:`~groundstation.recorder.Recorder`):
  every message to MCAP, a chunk flushed at least every 0.5 s; a full disk stops it, and
  the error is raised once, by :meth:`Consumers.close`;
- a robot restart (its boot clock goes back) starts a new segment of the recording, and
  the new robot's parameters are listed again into it, on a thread of its own (a
  listing takes seconds; the recorder's pump must not wait); the command is told with
  a :class:`~groundstation.notice.Notice` (the listing failed: a warning, and the
  recording goes on);
- the Rerun feed (:meth:`Consumers.stream`, :mod:`groundstation.rerun.stream`): batched,
  dropping and counting what Rerun cannot take;
- the robot's mission and fence, downloaded when recording starts and whenever what
  MISSION_CURRENT says the robot holds changes (its item count and plan ids,
  :class:`~groundstation.plan_ids.PlanIds`: a changed fence, or another mission of the
  same count, is downloaded too), on a thread of its own: the
  robot's MISSION_ITEM_INT answers come through the session like any message, so the
  recording holds the lists its mission legs are measured against (``log summary``)
  and the Rerun feed draws them; a robot that does not answer is told once, and the
  recording goes on;
- any other consumer with :meth:`Consumers.attach`.

A link that comes back (TCP and serial reconnect, a UDP robot hears the heartbeat again)
is the session's to pick up; its consumers' subscriptions go on through it.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

from groundstation.errors import GroundstationError
from groundstation.notice import Notice
from protocol.errors import LinkError

if TYPE_CHECKING:
    from groundstation.recorder import Recorder
    from groundstation.rerun.mode import RerunMode
    from groundstation.rerun.stream import RerunStream
    from groundstation.session import Consumer, Pump, Session
    from protocol.client import Subscription

#: How long a parameter listing after a restart may take (s), and so how long closing
#: waits for one under way: the new segment's parameters belong in the recording.
RELIST_S: Final = 30.0
#: How long closing waits for a download of the robot's lists under way (s).
MISSION_LIST_S: Final = 15.0


class Consumers:
    """The consumers of ``session`` (see the module docstring); ``notify`` is told what
    happens while they run (a robot restart, a listing that failed), from their threads.
    """

    def __init__(self, session: Session, *, notify: Callable[[Notice], None] | None = None):
        self.session = session
        self.notify = notify
        self.pumps: list[tuple[str, Pump]] = []
        self.recorder: Recorder | None = None
        self.record_path: Path | None = None
        self.rerun: RerunStream | None = None
        self._record_sub: Subscription | None = None
        self._rerun_sub: Subscription | None = None
        self._restarted = threading.Event()
        self._closing = False
        self._relister: threading.Thread | None = None
        self._mission_lister: threading.Thread | None = None
        self._mission_sub: Subscription | None = None

    def subscribe(self, *, record: bool, rerun: bool) -> None:
        """Take the recorder's (with ``record``) and the Rerun feed's (with ``rerun``)
        subscriptions now, before ``wait_robot``, so that they miss nothing from here;
        both begin at the same message, so the feed is fed what is recorded."""
        kinds: list[tuple[type[Any], ...]] = []
        if rerun:
            from groundstation.rerun import stream  # imports rerun: most of a second

            kinds.append(stream.shown_types())
        if record:
            kinds.append(())
        subs = self.session.subscribe_together(kinds)
        if rerun:
            self._rerun_sub = subs.pop(0)
        if record:
            self._record_sub = subs.pop(0)

    def attach(self, consumer: Consumer, name: str, sub: Subscription | None = None) -> Pump:
        """Run ``consumer`` on its own thread, fed every message (from ``sub`` if given)."""
        pump = self.session.attach(consumer, name, sub=sub)
        self.pumps.append((name, pump))
        return pump

    def record(self, path: Path, *, source: str, params: Mapping[str, float]) -> None:
        """Record to ``path`` from the subscription :meth:`subscribe` took (else from
        now); ``source`` names the command in the file, ``params``: the robot's, as listed
        at the start. RecordingError if the file cannot be created."""
        from groundstation.recorder import Recorder, open_recording

        session = self.session
        writer = open_recording(
            path, source=source, params=dict(params), metadata={"url": session.describe()}
        )
        self.recorder = Recorder(
            writer, robot_system=session.target, on_segment=self._on_segment, path=path
        )
        self.record_path = path
        self._relister = threading.Thread(target=self._relist, name="relist", daemon=True)
        self._relister.start()
        self.attach(self.recorder, "recorder", sub=self._record_sub)
        self._follow_mission()

    def _follow_mission(self) -> None:
        """Start the thread that downloads the robot's lists (see the module docstring)."""
        if self._mission_lister is not None:
            return
        from protocol import messages as m

        sub = self.session.subscribe(m.MissionCurrent, maxsize=64)
        self._mission_sub = sub
        self._mission_lister = threading.Thread(
            target=self._list_missions, args=(sub,), name="mission lists", daemon=True
        )
        self._mission_lister.start()

    def _list_missions(self, sub: Subscription) -> None:
        from groundstation.plan_ids import PlanIds
        from protocol.services.mission_items import MAV_MISSION_TYPE_FENCE

        # None: not listed yet; after a failed listing, what MISSION_CURRENT said then.
        listed: PlanIds | None = None
        told = False
        while not self._closing:
            holds = listed
            try:
                item = sub.get(0.2)
                holds = PlanIds.of_current(item.msg)
            except queue.Empty:
                if listed is not None:
                    continue  # listed (or failed): the next change lists again
            except LinkError:
                return  # the session closed
            if holds == listed and listed is not None:
                continue
            try:
                mission = self.session.mission_list()
                fence = self.session.mission_list(MAV_MISSION_TYPE_FENCE)
                listed = PlanIds(len(mission.items), mission.opaque_id, fence.opaque_id)
            except GroundstationError as exc:
                if not told:
                    self._tell(Notice(f"warning: the mission is not recorded: {exc}", err=True))
                    told = True
                listed = holds if holds is not None else PlanIds(-1)

    def stream(
        self, mode: RerunMode, *, fallback: Path, name: str, params: Mapping[str, float]
    ) -> list[Notice]:
        """Stream to Rerun from the subscription :meth:`subscribe` took (else from now);
        ``fallback``: the .rrd file spawn saves without a display, ``name``: the
        recording's. What its opening says (where the data goes, or why not)."""
        from groundstation.rerun import stream

        sub = self._rerun_sub or stream.subscribe(self.session)
        self.rerun = stream.start(
            self.session, mode, sub, fallback=fallback, recording_name=name, params=params
        )
        return self.rerun.notices

    @property
    def alive(self) -> bool:
        """Every attached consumer is still fed (False once one failed: see :meth:`close`)."""
        return all(pump.alive for _, pump in self.pumps)

    # -- a robot restart --------------------------------------------------------------------

    def _on_segment(self, _index: int) -> None:
        # On the recorder's pump: the listing is the relister's.
        self._restarted.set()

    def _relist(self) -> None:
        """Each restart: the robot's parameters may have changed, and listing them again
        records them as PARAM_VALUE messages of the new segment. Restarts that come while
        a listing is under way are answered by the next one."""
        while True:
            self._restarted.wait()
            self._restarted.clear()
            if self._closing:
                return
            self._tell(Notice("the robot restarted: new segment, listing its parameters"))
            try:
                self.session.param_list(RELIST_S)
            except GroundstationError as exc:  # the robot gone again: the recording goes on
                self._tell(Notice(f"warning: {exc}", err=True))

    def _tell(self, notice: Notice) -> None:
        if self.notify is not None and not self._closing:
            self.notify(notice)

    # -- the end ----------------------------------------------------------------------------

    def close(self) -> list[str]:
        """Stop every consumer: a parameter listing under way finishes (bounded), each
        is fed what is queued, then closed (the recorder finishes its file); lines for the
        user. A consumer that failed raises its error once all are stopped."""
        self._closing = True
        self._restarted.set()  # an idle relister ends; one listing ends after it
        if self._relister is not None:
            self._relister.join(RELIST_S)
            self._relister = None
        if self._mission_lister is not None:
            self._mission_lister.join(MISSION_LIST_S)
            self._mission_lister = None
        if self._mission_sub is not None:
            self.session.unsubscribe(self._mission_sub)
            self._mission_sub = None
        lines: list[str] = []
        error: BaseException | None = None
        # Every feed ends at the same message (each then drains what it was given): the
        # link goes on receiving while they close one after the other, and a feed closed
        # later must not show what the recording, closed first, does not hold.
        cut = [pump.sub for _, pump in self.pumps]
        if self.rerun is not None:
            cut.append(self.rerun.sub)
        self.session.unsubscribe_together(cut)
        for name, pump in self.pumps:
            pump.stop()
            if pump.consumer is self.recorder and self.recorder is not None:
                self.recorder.close(dropped=pump.dropped)
                if pump.error is None:
                    summary = self.recorder.summary(pump.dropped)
                    lines.append(f"recorded {summary} -> {self.record_path}")
            else:
                pump.consumer.close()
                if pump.dropped:
                    lines.append(f"{name}: {pump.dropped} messages dropped behind it")
            error = error or pump.error
        self.pumps.clear()
        if self.rerun is not None:
            lines.append(self.rerun.close())
            self.rerun = None
        if error is not None:
            raise error
        return lines
