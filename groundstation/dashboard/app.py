"""The live dashboard (``monitor``) and, with a transmitter, the keyboard remote (``drive``).

:class:`Dashboard` is a Textual app over a :class:`Feed` (a subscription of the session:
decoded messages from a bounded queue of its own, so the recorder and any other consumer
lose nothing whatever the display does). Every frame (:data:`REFRESH_HZ`) it drains the
feed into the :class:`~groundstation.telemetry.TelemetryModel` and the plots'
:class:`~groundstation.dashboard.history.History`, takes one snapshot and shows it:
the display drops frames when it falls behind, never messages, and each frame shows the
newest sample received (the top bar says how old it is).

Layouts by terminal size: the full dashboard from :data:`FULL_SIZE` up; below it the
values without the plots, with a line that says so; below :data:`COMPACT_SIZE` a
summary of a few lines. The remote works in all three.

With a :class:`~groundstation.dashboard.transmitter.Transmitter` the driving keys go to
the remote, ``b`` and ``x`` run the balance and motors-off commands on a thread, and a
hang-up or SIGTERM centres the sticks before anything else happens.
"""

from __future__ import annotations

import asyncio
import contextlib
import signal
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Final, Protocol

from textual import events
from textual.app import App, ComposeResult
from textual.containers import Horizontal, Vertical
from textual.widgets import Static

from groundstation.dashboard import widgets as w
from groundstation.dashboard.history import History
from groundstation.dashboard.plane import Plan, PlaneTrack
from groundstation.dashboard.remote import Key
from groundstation.dashboard.topview import TopView
from groundstation.dashboard.transmitter import RemoteView, Transmitter
from groundstation.errors import GroundstationError
from groundstation.session import Session
from groundstation.telemetry import Snapshot, TelemetryModel
from protocol import messages as m
from protocol.client import Received, Subscription
from protocol.endpoint import PeerStats
from protocol.shutdown import STOP_SIGNALS, on_signals

#: What ends the dashboard as ``q`` does (after stopping the robot): Ctrl-C, SIGTERM, and
#: SIGHUP, the terminal closed.
SIGNALS: Final = (signal.SIGHUP, *STOP_SIGNALS)
#: Frames a second the display aims for (the benchmark measures what it keeps up).
REFRESH_HZ: Final = 12.0
#: The smallest terminal (columns, rows) for the full dashboard, and for the values.
FULL_SIZE: Final = (80, 24)
COMPACT_SIZE: Final = (40, 12)

#: Keys of the remote (Textual's key names, and characters).
DRIVE_KEYS: Final = {
    "up": Key.FORWARD,
    "w": Key.FORWARD,
    "down": Key.BACK,
    "s": Key.BACK,
    "left": Key.LEFT,
    "a": Key.LEFT,
    "right": Key.RIGHT,
    "d": Key.RIGHT,
    "space": Key.STOP,
    "+": Key.FASTER,
    "=": Key.FASTER,
    "-": Key.SLOWER,
    "]": Key.TURN_FASTER,
    "[": Key.TURN_SLOWER,
}
#: Keys that run a robot command: the key, the command's name for the runner.
COMMAND_KEYS: Final = {"b": "balance", "x": "motors off"}
QUIT_KEYS: Final = frozenset({"q", "ctrl+c", "ctrl+q"})

MONITOR_HELP: Final = (("q", "quit"),)
# The keys that matter most first: a narrow terminal crops the end of the line.
DRIVE_HELP: Final = (
    ("↑↓←→ wasd", "drive"),
    ("space", "stop"),
    ("b", "balance"),
    ("x", "motors off"),
    ("q", "quit"),
    ("+ -", "speed"),
    ("[ ]", "turn rate"),
)


class Feed(Protocol):
    """Where the dashboard's messages come from."""

    def drain(self) -> list[Received]:
        """Every message waiting now, oldest first, without blocking."""

    def stats(self) -> PeerStats:
        """The endpoint's counters for the robot's link."""

    @property
    def closed(self) -> bool:
        """True once the link has failed (nothing more will come)."""


class SessionFeed:
    """A Feed from a session's subscription (taken before the robot was first heard,
    so that nothing since is missed)."""

    def __init__(self, session: Session, sub: Subscription):
        self.session = session
        self.sub = sub

    def drain(self) -> list[Received]:
        return self.sub.drain()

    def stats(self) -> PeerStats:
        return self.session.robot_stats()

    @property
    def closed(self) -> bool:
        return self.sub.closed


#: Runs a robot command by name ("balance", "motors off"), blocking; (accepted, text).
CommandRunner = Callable[[str], tuple[bool, str]]
#: Fetches the robot's mission and fence, placed in the plane, blocking (raises
#: GroundstationError when the robot does not answer).
PlanLoader = Callable[[], Plan]
#: The least time between two fetches of the plan (s), when what the robot holds
#: (MISSION_CURRENT's item count and plan ids) differs from the plan shown.
PLAN_RETRY_S: Final = 3.0


@dataclass
class Outcome:
    """How the dashboard ended: ``failure`` (the link failed: why) or ``signal``."""

    failure: str | None = None
    signal: str | None = None


class Dashboard(App[None]):
    """The dashboard of the robot ``robot_system`` reached at ``url``."""

    TITLE = "balancebot"
    ENABLE_COMMAND_PALETTE = False
    CSS = """
    Screen { layout: vertical; background: #0d1117; }
    #notice { height: auto; display: none; color: #0d1117; background: #d29922; padding: 0 1; }
    #body { height: 1fr; }
    #plots { width: 1fr; }
    TopView {
        background: #161b22; border: round #30363d; border-title-color: #c9d1d9;
        border-subtitle-color: #8b949e; padding: 0 1;
    }
    #side { width: 42; }
    Plot, LinesView {
        background: #161b22; border: round #30363d; border-title-color: #c9d1d9;
        padding: 0 1;
    }
    Plot { padding: 0 1 0 0; }
    #messages { height: 1fr; min-height: 3; }
    #summary { display: none; height: 1fr; border: none; }
    #top, #keys { background: #161b22; border: none; padding: 0; }
    .-compact #plots { display: none; }
    .-compact #side { width: 1fr; }
    .-compact #notice { display: block; }
    .-tiny #body { display: none; }
    .-tiny #summary { display: block; }
    .-tiny #notice { display: block; }
    .-tiny #keys { display: none; }
    """

    def __init__(
        self,
        feed: Feed,
        *,
        url: str,
        robot_system: int = m.ROBOT_SYSID,
        transmitter: Transmitter | None = None,
        commands: CommandRunner | None = None,
        plan: PlanLoader | None = None,
        refresh_hz: float = REFRESH_HZ,
        handle_signals: bool = True,
    ):
        super().__init__()
        self.feed = feed
        self.url = url
        self.transmitter = transmitter
        self.commands = commands
        self.refresh_hz = refresh_hz
        self.handle_signals = handle_signals
        self.model = TelemetryModel(robot_system)
        self.history = History()
        self.plane = PlaneTrack()
        self.plan_loader = plan
        self._plan_loading = False
        self._plan_due = 0.0
        self.outcome = Outcome()
        self.snapshot: Snapshot | None = None
        self.layout_name = "full"
        #: Frames drawn, and their times (monotonic s) within the last second.
        self.frames = 0
        self._frame_times: deque[float] = deque()
        self._signals = contextlib.ExitStack()
        self._fed_any = False

    # -- building -----------------------------------------------------------------------

    def compose(self) -> ComposeResult:
        yield w.TopBar(id="top")
        yield Static(id="notice")
        with Horizontal(id="body"):
            with Vertical(id="plots"):
                yield w.Plot(
                    "pitch",
                    "deg",
                    [
                        w.Series("raw", w.RAW, cloud=True),
                        w.Series("reference", w.REFERENCE),
                        w.Series("filtered", w.FILTERED),
                    ],
                    min_span=2.0,
                    fmt="+.1f",
                    id="pitch",
                )
                yield w.Plot(
                    "position",
                    "m",
                    [w.Series("reference", w.REFERENCE), w.Series("x", w.POSITION)],
                    min_span=0.2,
                    fmt="+.2f",
                    id="position",
                )
                yield TopView(id="plane")
            with Vertical(id="side"):
                if self.transmitter is not None:
                    yield w.RemotePanel(id="remote")
                yield w.RobotPanel(id="robot")
                yield w.Messages(id="messages")
        yield w.LinesView("summary", id="summary")
        yield w.KeysBar(DRIVE_HELP if self.transmitter is not None else MONITOR_HELP, id="keys")

    def on_mount(self) -> None:
        self.set_interval(1.0 / self.refresh_hz, self.tick)
        if self.handle_signals:
            # The handler hands the signal to the app's loop, which takes no lock.
            loop = asyncio.get_running_loop()
            self._signals.enter_context(
                on_signals(lambda sig: loop.call_soon_threadsafe(self.on_signal, sig), SIGNALS)
            )
        self._apply_layout(self.size.width, self.size.height)
        self._load_plan()
        self.tick()

    def on_unmount(self) -> None:
        self._signals.close()

    def on_signal(self, sig: int) -> None:
        """SIGHUP (the terminal closed), SIGTERM, SIGINT: stop the robot, then leave."""
        if self.transmitter is not None:
            self.transmitter.stop_now()
        self.outcome.signal = signal.Signals(sig).name
        self.exit()

    def on_resize(self, event: events.Resize) -> None:
        self._apply_layout(event.size.width, event.size.height)

    def _apply_layout(self, width: int, height: int) -> None:
        if width >= FULL_SIZE[0] and height >= FULL_SIZE[1]:
            name = "full"
        elif width >= COMPACT_SIZE[0] and height >= COMPACT_SIZE[1]:
            name = "compact"
        else:
            name = "tiny"
        self.layout_name = name
        self.screen.set_class(name == "compact", "-compact")
        self.screen.set_class(name == "tiny", "-tiny")
        notice = self.query_one("#notice", Static)
        need = f"{FULL_SIZE[0]}x{FULL_SIZE[1]}"
        if name == "compact":
            notice.update(f"terminal {width}x{height} is too small for the plots (need {need})")
        elif name == "tiny":
            notice.update(f"terminal {width}x{height} too small: the dashboard needs {need}")

    # -- every frame ----------------------------------------------------------------------

    def take_in(self) -> Snapshot:
        """Feed the model and the history with what came; the snapshot of now."""
        items = self.feed.drain()
        model, history = self.model, self.history
        plane = self.plane
        for item in items:
            model.feed(item.time, item.msg)
            history.feed(item.msg)
            plane.feed(item.msg)
        self._fed_any = bool(items)
        snap = self.snapshot = model.snapshot(time.time(), self.feed.stats())
        return snap

    def tick(self) -> None:
        """Take in what came, and show the newest of it."""
        snap = self.take_in()
        if self.feed.closed and not self._fed_any and self.outcome.failure is None:
            self.outcome.failure = "the link to the robot failed"
            self.exit()
            return
        history = self.history
        now = time.monotonic()
        self.frames += 1
        self._frame_times.append(now)
        while self._frame_times[0] < now - 1.0:
            self._frame_times.popleft()
        self.query_one("#top", w.TopBar).show(self.url, snap, self.display_hz, snap.state_age_s)
        view = None
        if self.transmitter is not None:
            view = self.transmitter.view()
            self.query_one("#remote", w.RemotePanel).show(view, snap.mode)
            if view.error is not None and self.outcome.failure is None:
                self.outcome.failure = f"the remote could not send: {view.error}"
                self.exit()
        if self.layout_name == "tiny":
            self.query_one("#summary", w.LinesView).set_lines(summary_lines(snap, view))
            return
        self.query_one("#robot", w.RobotPanel).show(snap)
        self.query_one("#messages", w.Messages).show(snap)
        if self.layout_name == "full":
            win = history.window()
            self.query_one("#pitch", w.Plot).show(
                win.t, [win.accel_pitch_deg, win.pitch_ref_deg, win.pitch_deg], win.span_s
            )
            self.query_one("#position", w.Plot).show(win.t, [win.x_ref_m, win.x_m], win.span_s)
            seen = self.plane.view()
            self.query_one("#plane", TopView).show(seen)
            if seen.robot_ids is not None and seen.robot_ids != seen.plan.ids:
                self._load_plan()

    # -- the plan ---------------------------------------------------------------------------

    def _load_plan(self) -> None:
        """Fetch the robot's mission and fence on a thread (at most one fetch at a time,
        one each PLAN_RETRY_S): the view from above shows them once they came."""
        loader = self.plan_loader
        now = time.monotonic()
        if loader is None or self._plan_loading or now < self._plan_due:
            return
        self._plan_loading = True
        self._plan_due = now + PLAN_RETRY_S

        def work() -> None:
            try:
                plan: Plan | None = loader()
            except GroundstationError:
                plan = None  # shown without, fetched again while the ids differ
            with contextlib.suppress(RuntimeError):  # the app has gone meanwhile
                self.call_from_thread(self._plan_loaded, plan)

        threading.Thread(target=work, name="plan", daemon=True).start()

    def _plan_loaded(self, plan: Plan | None) -> None:
        self._plan_loading = False
        if plan is not None:
            self.plane.set_plan(plan)

    @property
    def display_hz(self) -> float:
        """Frames drawn over the last second."""
        return float(len(self._frame_times))

    # -- keys -------------------------------------------------------------------------------

    def on_key(self, event: events.Key) -> None:
        name = event.key
        char = (event.character or "").lower()
        if name in QUIT_KEYS or char == "q":
            event.stop()
            self.exit()
            return
        if self.transmitter is None:
            return
        key = DRIVE_KEYS.get(name) or DRIVE_KEYS.get(char)
        if key is not None:
            event.stop()
            self.transmitter.press(key)
            return
        command = COMMAND_KEYS.get(char)
        if command is not None:
            event.stop()
            self.transmitter.stop_now()
            self._run_command(command)

    def _run_command(self, name: str) -> None:
        runner = self.commands
        if runner is None:
            return
        self._note(f"{name}: sent", w.LABEL)

        def work() -> None:
            ok, text = runner(name)
            with contextlib.suppress(RuntimeError):  # the app has gone meanwhile
                self.call_from_thread(self._note, text, w.GOOD if ok else w.BAD)

        threading.Thread(target=work, name=f"command {name}", daemon=True).start()

    def _note(self, text: str, colour: str) -> None:
        if self.transmitter is not None:
            self.query_one("#remote", w.RemotePanel).note = w.Line((text, w.style(colour)))


def summary_lines(s: Snapshot, view: RemoteView | None) -> list[w.Line]:
    """The tiny layout: a few lines, the most important first."""
    link = f"link {'up' if s.link.up else 'DOWN'}, loss {s.link.loss_percent:.1f} %"
    lines = [
        w.mode_line(s),
        w.Line((f"pitch {w.num(s.pitch_deg, '+.2f', '°')}", w.style(w.FILTERED, bold=True))),
        w.Line((f"x {w.num(s.x_m, '+.3f', ' m')}", w.style(w.POSITION, bold=True))),
        w.Line((link, w.TEXT_STYLE)),
    ]
    if view is not None:
        lines.insert(1, w.Line((f"remote: {view.motion}", w.style(w.MANUAL_BLUE, bold=True))))
    return lines
